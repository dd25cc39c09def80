"""Benchmark: the passes `bgc check` runs (parse, elaborate, flatten, causality, equations) on
RC ladders of 10^3, 10^4, 10^5 bonds (bench/ladder.py); prints the seconds of each pass.
Speed is reported, not tested.

    python bench/bench_check.py [--bonds 1000,10000,100000] [--profile N]

`--profile N` runs cProfile on the ladder of N bonds and prints the top functions.
"""
from __future__ import annotations

import argparse
import cProfile
import pstats
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))
from bgc.pipeline import run  # noqa: E402
from ladder import ladder_source, stages_for  # noqa: E402

PASSES = ["parse", "elaborate", "flatten", "causality", "equations"]


def check(bonds: int):
    """Run the `bgc check` passes on a ladder of about `bonds` bonds; returns the Compilation."""
    return run(source=ladder_source(stages_for(bonds)), until="equations")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--bonds", default="1000,10000,100000")
    ap.add_argument("--profile", type=int, default=0)
    args = ap.parse_args(argv)
    if args.profile:
        cProfile.runctx("check(args.profile)", globals(), {"check": check, "args": args}, "/tmp/bgc-check.prof")
        pstats.Stats("/tmp/bgc-check.prof").sort_stats("cumulative").print_stats(30)
        return
    print(f"{'bonds':>8}{'states':>8}" + "".join(f"{p:>11}" for p in PASSES) + f"{'total s':>10}")
    for bonds in (int(s) for s in args.bonds.split(",")):
        t0 = time.perf_counter()
        comp = check(bonds)
        total = time.perf_counter() - t0
        n_bonds, n_states = len(comp["flatten"].bonds), len(comp["equations"].states)
        print(f"{n_bonds:>8}{n_states:>8}" + "".join(f"{comp.timings[p]:>11.3f}" for p in PASSES)
              + f"{total:>10.2f}", flush=True)


if __name__ == "__main__":
    main()
