"""Build: CModel -> a compiled, cached library directory (cffi + system SUNDIALS CVODE).

The cache key hashes the flattened model's canonical text and the compiler's
own sources, so a second compile of the same model is a hit and any change to
bgc invalidates old entries.  A build goes to a private temporary folder and is
renamed into place, under a file lock: two processes compiling one model at
once neither corrupt the cache nor build twice.
"""
from __future__ import annotations

import fcntl
import hashlib
import importlib.util
import json
import os
import re
import shutil
import sys
import tempfile
from functools import lru_cache
from pathlib import Path

from ..frontend.diagnostics import BgcError
from ..resources import grammar_path

HERE = Path(__file__).resolve().parent
PACKAGE = HERE.parent
LIBRARIES = ["sundials_cvode", "sundials_nvecserial", "sundials_sunlinsoldense", "sundials_sunmatrixdense",
             "sundials_sunlinsolband", "sundials_sunmatrixband", "m"]

def _cdef() -> str:
    """The cffi declarations: the model/driver header without comments and preprocessor lines."""
    text = re.sub(r"/\*.*?\*/", "", (HERE / "bgc_model.h").read_text(), flags=re.S)
    decls = [line for line in text.splitlines() if not line.lstrip().startswith("#")]
    return "\n".join(decls) + "\nchar *CVodeGetReturnFlagName(long flag);\nvoid free(void *);\n"


def cache_root() -> Path:
    root = os.environ.get("BGC_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "bgc")
    return Path(root)


@lru_cache(maxsize=1)
def compiler_fingerprint() -> str:
    """Hash of bgc's own sources: the 'compiler version' part of the cache key."""
    h = hashlib.sha256()
    for path in sorted(PACKAGE.rglob("*")):
        if path.suffix in (".py", ".c", ".h", ".lark") and "__pycache__" not in path.parts:
            h.update(path.name.encode())
            h.update(path.read_bytes())
    h.update(grammar_path().read_bytes())
    return h.hexdigest()[:16]


def cache_key(flat_text: str) -> str:
    return hashlib.sha256((compiler_fingerprint() + "\n" + flat_text).encode()).hexdigest()[:24]


def cached(key: str) -> Path | None:
    path = cache_root() / key
    return path if (path / "meta.json").exists() else None


def build_library(cmodel, key: str, meta: dict, out_dir: Path | None = None) -> Path:
    """Compile the C model with the driver into a Python extension; return its folder."""
    final = Path(out_dir) if out_dir else cache_root() / key
    if out_dir is None and (final / "meta.json").exists():
        return final
    final.parent.mkdir(parents=True, exist_ok=True)
    lock_path = final.parent / f".{final.name}.lock"
    with open(lock_path, "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            if out_dir is None and (final / "meta.json").exists():
                return final      # another process built it while we waited
            tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.tmp", dir=final.parent))
            try:
                _compile(cmodel, key, meta, tmp)
                if final.exists():
                    shutil.rmtree(final)
                os.rename(tmp, final)
            finally:
                if tmp.exists():
                    shutil.rmtree(tmp, ignore_errors=True)
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
    return final


def _compile(cmodel, key: str, meta: dict, folder: Path) -> None:
    import cffi

    (folder / "model.c").write_text(cmodel.source)
    shutil.copy(HERE / "driver.c", folder / "driver.c")
    shutil.copy(HERE / "bgc_model.h", folder / "bgc_model.h")
    module = f"_bgc_{key}"
    ffi = cffi.FFI()
    ffi.cdef(_cdef())
    big = len(cmodel.source) > 2_000_000
    ffi.set_source(module, '#include "bgc_model.h"\n#include <cvode/cvode.h>\n#include <stdlib.h>',
                   sources=[str(folder / "model.c"), str(folder / "driver.c")],
                   include_dirs=[str(folder)], libraries=LIBRARIES,
                   extra_compile_args=["-O1" if big else "-O2", "-g0", "-w"])
    try:
        lib_path = ffi.compile(tmpdir=str(folder), verbose=False)
    except Exception as exc:  # compiler errors: a missing SUNDIALS is the usual cause
        raise BgcError(f"building the C model failed: {exc}", None,
                       hint="is libsundials-dev installed? (apt-get install libsundials-dev)") from None
    meta = dict(meta, module=module, library=Path(lib_path).name, key=key)
    for junk in folder.rglob("*.o"):
        junk.unlink()
    (folder / "meta.json").write_text(json.dumps(meta, indent=1))


def load_module(folder: Path):
    meta = json.loads((folder / "meta.json").read_text())
    name = meta["module"]
    if name in sys.modules:
        return sys.modules[name], meta
    spec = importlib.util.spec_from_file_location(name, folder / meta["library"])
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    sys.modules[name] = mod
    return mod, meta
