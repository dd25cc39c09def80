"""Benchmark: mechanics3d's zero-power signal bonds against the plain expressions (issue 10, item 6).

mechanics3d computes each rotation entry, point offset and joint-basis component once as a
*signal*, `Se s_X(e = E); Sf z_X(f = 0); bond s_X -> z_X;`, and its laws read `s_X.e`.  The variant
built here (by tree edits of the library, bgc/frontend/edit.py) removes every signal and writes E
where `s_X.e` was: the same equations.  Each model is compiled cold (a fresh cache) with the library
as it is and with the variant, in the same run; printed: model.c size, compile wall time, simulate
CPU time, the steps, and the ratios variant / library.  No thresholds.

    python bench/bench_mechanics3d_signals.py [--only telehandler,four_bar,free_body]

Measured on the shared 2-core machine (docs/mechanics3d.md, *The signal bonds*): the telehandler's
model.c 2.09x, its compile 3.6x and its simulation 1.4x as large without the signals.
"""
from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import bgc  # noqa: E402
from bgc.frontend import ast, edit  # noqa: E402
from bgc.frontend.parser import parse_file  # noqa: E402
from bgc.frontend.printer import format_source  # noqa: E402

LIBRARY = ROOT / "libraries" / "mechanics3d"
#: name -> (model file, model name or None, simulated seconds)
MODELS = {
    "telehandler": (ROOT / "machines" / "telehandler_t164.bg", "TelehandlerT164", 2.0),
    "four_bar": (ROOT / "tests" / "libraries" / "mechanics3d_fixtures" / "four_bar.bg", None, 2.0),
    "free_body": (ROOT / "tests" / "libraries" / "mechanics3d_fixtures" / "free_body.bg", None, 20.0),
}


def signals(m: ast.ModelDef) -> list[tuple[str, object]]:
    """(name, expression) of the model's signals: an Se `s_X` bonded to an Sf `z_X` of zero flow."""
    by_name = {e.name: e for e in m.elements}
    found = []
    for b in m.bonds:
        src, dst = ast.end_text(b.src), ast.end_text(b.dst)
        se, sf = by_name.get(src), by_name.get(dst)
        if se and sf and se.type_name == "Se" and sf.type_name == "Sf" and src.startswith("s_") \
                and dst == "z_" + src[2:]:
            found.append((src, next(a.expr for a in se.args if a.name == "e")))
    return found


def without_signals(sf: ast.SourceFile) -> int:
    """Remove every signal of every model, its expression written where its `.e` was read."""
    count = 0
    for m in sf.models:
        for name, expr in signals(m):
            edit.replace_uses(m, f"{name}.e", expr)
            edit.remove_bond(m, name, "z_" + name[2:])
            m.elements = [e for e in m.elements if e.name not in (name, "z_" + name[2:])]
            count += 1
    return count


def plain_library(folder: Path) -> int:
    """The variant of the library in folder/mechanics3d; returns the number of signals removed."""
    out = folder / "mechanics3d"
    out.mkdir()
    count = 0
    for path in sorted(LIBRARY.glob("*.bg")):
        sf = parse_file(path)
        count += without_signals(sf)
        (out / path.name).write_text(format_source(sf))
    return count


def measure(path: Path, model: str | None, t_end: float) -> dict:
    """One cold compile and one simulation."""
    os.environ["BGC_CACHE_DIR"] = tempfile.mkdtemp(prefix="bgc-bench-m3d-")
    try:
        t0 = time.perf_counter()
        m = bgc.compile(str(path), **({"model": model} if model else {}))
        compile_s = time.perf_counter() - t0
        c_bytes = sum(f.stat().st_size for f in m.folder.glob("*.c"))
        c0 = time.process_time()
        r = m.simulate(t_end=t_end)
        sim_s = time.process_time() - c0
        return {"c_kB": c_bytes / 1e3, "compile_s": compile_s, "sim_s": sim_s, "steps": r.stats.get("steps")}
    finally:
        shutil.rmtree(os.environ.pop("BGC_CACHE_DIR"), ignore_errors=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default=",".join(MODELS), help="comma-separated: " + ", ".join(MODELS))
    args = ap.parse_args(argv)
    work = Path(tempfile.mkdtemp(prefix="bgc-bench-m3d-lib-"))
    try:
        print(f"signals removed from the library copy: {plain_library(work)}")
        print(f"{'model':<12} {'variant':<9} {'model.c kB':>10} {'compile s':>10} {'sim CPU s':>10} {'steps':>7}")
        for name in args.only.split(","):
            path, model, t_end = MODELS[name]
            original = path
            # a copy beside the variant library: an import looks in the importing file's folder first
            copy = work / f"{name}_plain.bg"
            copy.write_text(original.read_text())
            runs = {"signals": measure(original, model, t_end),
                    "plain": measure(copy, model, t_end)}
            for variant, r in runs.items():
                print(f"{name:<12} {variant:<9} {r['c_kB']:>10.0f} {r['compile_s']:>10.1f} {r['sim_s']:>10.3f} "
                      f"{r['steps']!s:>7}")
            a, b = runs["signals"], runs["plain"]
            print(f"{name:<12} {'ratio':<9} {b['c_kB'] / a['c_kB']:>10.2f} {b['compile_s'] / a['compile_s']:>10.2f} "
                  f"{b['sim_s'] / max(a['sim_s'], 1e-9):>10.2f}")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
