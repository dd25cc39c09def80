"""Benchmark: bgc against CasADi + CVODES (issue 13.4), the fast choice of a Python user, in the same
run, on the chain of N I-C-R stages (bench_chain.py) at N = 10, 100, 1000: the same equations, state
order, tolerances (rtol 1e-6, atol 1e-9), output grid (100 intervals over t_end) and solver (CVODE's
BDF).  CasADi builds its ODE as an SX expression graph (its virtual machine) and, with --jit, also as C
compiled by gcc.  Prints build and simulation times, CVODE's step counts, the ratio CasADi / bgc and
the largest difference of the trajectories.  No thresholds: speed is reported, not tested.

    pip install '.[bench]'      # casadi
    python bench/bench_casadi.py [--sizes 10,100,1000] [--t-end 2] [--jit] [--repeat 5]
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
from bench_chain import ATOL, E, K, M, R, RTOL, chain_source  # noqa: E402


def casadi_chain(n: int, grid: np.ndarray, jit: bool):
    """The chain as a CasADi CVODES integrator over `grid` (states [p0, q0, p1, q1, ...])."""
    import casadi as ca

    x = ca.SX.sym("x", 2 * n)
    p, q = [x[2 * k] for k in range(n)], [x[2 * k + 1] for k in range(n)]
    v = [pk / M for pk in p]
    rhs = []
    for k in range(n):
        e_in = E if k == 0 else q[k - 1] * K
        rhs.append(e_in - R * v[k] - q[k] * K)                      # d p_k / dt
        rhs.append(v[k] - (v[k + 1] if k + 1 < n else 0.0))          # d q_k / dt
    opts = {"abstol": ATOL, "reltol": RTOL, "max_num_steps": 1_000_000}
    if jit:
        opts.update({"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O2"], "verbose": False}})
    return ca.integrator("F", "cvodes", {"x": x, "ode": ca.vertcat(*rhs)}, float(grid[0]), list(grid[1:]), opts)


CPU = {}   # label -> the least CPU time of a repeat (time.process_time): on a shared machine the wall
           # time also holds the waits for a core; both run on one thread


def best_of(fn, repeat: int, label: str | None = None):
    best, cpu, out = float("inf"), float("inf"), None
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        best = min(best, time.perf_counter() - t0)
        cpu = min(cpu, time.process_time() - c0)
    if label:
        CPU[label] = cpu
    return best, out


def bench(n: int, t_end: float, jit: bool, repeat: int) -> dict:
    grid = np.linspace(0.0, t_end, 101)
    t0 = time.perf_counter()
    model = bgc.compile(source=chain_source(n))
    row = {"n": n, "bgc_build": time.perf_counter() - t0}
    row["bgc"], res = best_of(lambda: model.simulate(times=grid, rtol=RTOL, atol=ATOL), repeat, (n, "bgc"))
    row["bgc_cpu"] = CPU[(n, "bgc")]
    row["bgc_steps"] = res.stats["steps"]
    row["bgc_solver"] = res.stats["linear_solver"]
    bgc_x = np.column_stack([res[s] for s in model.states])[1:]
    for label, use_jit in (("casadi", False),) + ((("casadi_jit", True),) if jit else ()):
        t0 = time.perf_counter()
        F = casadi_chain(n, grid, use_jit)
        row[f"{label}_build"] = time.perf_counter() - t0
        row[label], out = best_of(lambda: F(x0=np.zeros(2 * n)), repeat, (n, label))
        row[f"{label}_cpu"] = CPU[(n, label)]
        stats = F.stats()
        row[f"{label}_steps"] = int(np.sum(stats.get("nsteps", 0)) if np.ndim(stats.get("nsteps", 0))
                                    else stats.get("nsteps", 0))
        xs = np.array(out["xf"]).T
        scale = np.abs(bgc_x).max() or 1.0
        row[f"{label}_diff"] = float(np.abs(xs - bgc_x).max() / scale)
    return row


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="10,100,1000")
    ap.add_argument("--t-end", type=float, default=2.0)
    ap.add_argument("--jit", action="store_true", help="also CasADi with its ODE compiled by gcc (jit)")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    try:
        import casadi
    except ImportError:
        sys.exit("bench_casadi.py needs casadi: pip install '.[bench]'")
    os.environ.setdefault("BGC_CACHE_DIR", tempfile.mkdtemp(prefix="bgc-bench-casadi-"))
    rows = [bench(int(n), args.t_end, args.jit, args.repeat) for n in args.sizes.split(",")]
    peers = ["casadi"] + (["casadi_jit"] if args.jit else [])
    print(f"CasADi {casadi.__version__} (CVODES of CasADi, its own sparse LU) vs bgc; rtol {RTOL:g}, "
          f"atol {ATOL:g}, 101 output times over {args.t_end:g} s; best of {args.repeat}")
    print(f"{'N':>6}{'states':>8}{'bgc s':>10}{'steps':>7}{'solver':>7}"
          + "".join(f"{p + ' s':>14}{'steps':>7}{'ratio':>7}{'diff':>10}" for p in peers)
          + f"{'bgc build s':>13}" + "".join(f"{p + ' build s':>18}" for p in peers))
    for r in rows:
        print(f"{r['n']:>6}{2 * r['n']:>8}{r['bgc']:>10.5f}{r['bgc_steps']:>7}{r['bgc_solver']:>7}"
              + "".join(f"{r[p]:>14.5f}{r[p + '_steps']:>7}{r[p] / r['bgc']:>7.2f}{r[p + '_diff']:>10.1e}"
                        for p in peers)
              + f"{r['bgc_build']:>13.2f}" + "".join(f"{r[p + '_build']:>18.2f}" for p in peers))
    print("CPU time (the least of the repeats, time.process_time), and its ratio CasADi / bgc:")
    for r in rows:
        print(f"{r['n']:>6}  bgc {r['bgc_cpu']:.5f} s" + "".join(
            f"   {p} {r[p + '_cpu']:.5f} s, ratio {r[p + '_cpu'] / r['bgc_cpu']:.2f}" for p in peers))
    print("ratio = CasADi time / bgc time in this run (> 1: bgc is faster); diff = largest state difference "
          "relative to the largest state; build: bgc's whole compile (cached after the first) vs CasADi's "
          "integrator construction")


if __name__ == "__main__":
    main()
