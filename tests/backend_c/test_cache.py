"""The build cache: hits on a second compile, and is safe under concurrent compiles."""
import os
import subprocess
import sys

import bgc

from ..conftest import EXAMPLES, ROOT

TEXT = (EXAMPLES / "mass_spring_damper.bg").read_text()


def test_second_compile_is_a_cache_hit(tmp_path, monkeypatch):
    monkeypatch.setenv("BGC_CACHE_DIR", str(tmp_path / "cache"))
    first = bgc.compile(source=TEXT.replace("k = 200.0", "k = 201.0"))
    assert not first.cache_hit and "build" in first.timings
    second = bgc.compile(source=TEXT.replace("k = 200.0", "k = 201.0"))
    assert second.cache_hit and second.folder == first.folder
    assert "causality" not in second.timings      # nothing after flattening ran again
    assert len([p for p in (tmp_path / "cache").iterdir() if not p.name.startswith(".")]) == 1
    other = bgc.compile(source=TEXT.replace("k = 200.0", "k = 202.0"))
    assert not other.cache_hit and other.folder != first.folder


def test_concurrent_compiles_do_not_corrupt_the_cache(tmp_path):
    src = tmp_path / "m.bg"
    src.write_text(TEXT.replace("b = 3.0", "b = 3.5"))
    env = dict(os.environ, BGC_CACHE_DIR=str(tmp_path / "cache"), PYTHONPATH=str(ROOT))
    code = ("import bgc, sys; m = bgc.compile(sys.argv[1]); "
            "r = m.simulate(t_end=1); print(m.folder, r['x'][-1])")
    procs = [subprocess.Popen([sys.executable, "-c", code, str(src)], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, env=env) for _ in range(3)]
    outs = [p.communicate(timeout=300) for p in procs]
    assert all(p.returncode == 0 for p in procs), [o[1] for o in outs]
    folders = {o[0].split()[0] for o in outs}
    values = {o[0].split()[1] for o in outs}
    assert len(folders) == 1 and len(values) == 1
    entries = [p for p in (tmp_path / "cache").iterdir() if not p.name.startswith(".")]
    assert len(entries) == 1 and (entries[0] / "meta.json").exists()
