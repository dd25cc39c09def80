"""Benchmark: CVODE's linear solver (issue 13.2): dense vs band vs KLU (sparse LU) on the 2-D grid of
n x n tanks (bench/grid.py; 50 x 50 = 2 500 states, half-bandwidth 50, 5 non-zeros a row) and on the
chain of N stages (bench_chain.py; N = 10 000: 20 000 states, tridiagonal), same run, same
tolerances; prints the compiler's choice, simulation seconds, steps and the largest difference to
the first solver's trajectory.  A dense n x n matrix above --dense-max states is not tried (20 000
states: 3.2 GB).

    python bench/bench_sparse.py [--grid 50] [--chain 10000] [--dense-max 5000]
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))
import bgc  # noqa: E402
from bench_chain import chain_source  # noqa: E402
from grid import grid_source  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--grid", type=int, default=50)
    ap.add_argument("--chain", type=int, default=10000)
    ap.add_argument("--dense-max", type=int, default=5000)
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args(argv)
    os.environ.setdefault("BGC_CACHE_DIR", tempfile.mkdtemp(prefix="bgc-bench-sparse-"))
    cases = [(f"grid {args.grid}x{args.grid}", grid_source(args.grid), 200.0),
             (f"chain N={args.chain}", chain_source(args.chain), 2.0)]
    print(f"{'model':<18}{'states':>8}{'choice':>8}{'solver':>8}{'sim s':>10}{'steps':>7}{'lin setups':>12}"
          f"{'diff':>10}{'compile s':>11}")
    for label, source, t_end in cases:
        t0 = time.perf_counter()
        model = bgc.compile(source=source)
        compile_s = time.perf_counter() - t0
        n = len(model.states)
        ref, times = None, {}
        for solver in ("klu", "band", "dense"):
            if solver == "dense" and n > args.dense_max:
                print(f"{label:<18}{n:>8}{model.linear_solver:>8}{solver:>8}{'(not tried: n x n doubles = ' + format(8 * n * n / 2**30, '.1f') + ' GiB)':>40}")
                continue
            best = float("inf")
            for _ in range(args.repeat):
                t1 = time.perf_counter()
                r = model.simulate(t_end=t_end, dt=t_end / 100, rtol=1e-6, atol=1e-12, linear_solver=solver)
                best = min(best, time.perf_counter() - t1)
            x = np.column_stack([r[s] for s in model.states])
            ref = x if ref is None else ref
            diff = float(np.abs(x - ref).max() / (np.abs(ref).max() or 1.0))
            times[solver] = best
            print(f"{label:<18}{n:>8}{model.linear_solver:>8}{solver:>8}{best:>10.4f}{r.stats['steps']:>7}"
                  f"{r.stats['lin_setups']:>12}{diff:>10.1e}{compile_s:>11.2f}")
        base = times.get("klu")
        print("   " + ", ".join(f"{s}: {t / base:.1f}x KLU's time" for s, t in times.items() if s != "klu"))


if __name__ == "__main__":
    main()
