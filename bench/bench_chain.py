"""Benchmark: bgc against scipy solve_ivp(method="BDF") at the same tolerances, with a
sympy-lambdified rhs and with a hand-written numpy rhs, on the examples and on a chain of N
I-C stages with R losses.  Prints compile time, simulation time and the ratios measured in
this run (no thresholds: speed is reported, not tested).

    python bench/bench_chain.py [--sizes 10,100,1000] [--t-end 2] [--skip-lambdify-above 300]
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import sympy as sp
from scipy.integrate import solve_ivp

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import bgc  # noqa: E402
from bgc.pipeline import run  # noqa: E402

M, K, R, E = 1.0, 100.0, 0.5, 1.0
RTOL, ATOL = 1e-6, 1e-9


def chain_source(n: int) -> str:
    lines = [f"model Chain{n}", f"  parameter m = {M};", f"  parameter c = {1 / K};",
             f"  parameter r = {R};", f"  Se src(e = {E});"]
    prev = "src"
    for k in range(n):
        lines += [f"  1 j{k};", f"  I i{k}(m = m);", f"  R r{k}(r = r);", f"  0 n{k};", f"  C c{k}(c = c);",
                  f"  bond {prev} -> j{k};", f"  bond j{k} -> i{k};", f"  bond j{k} -> r{k};",
                  f"  bond j{k} -> n{k};", f"  bond n{k} -> c{k};"]
        prev = f"n{k}"
    lines += [f"  output v_last = i{n - 1}.f;", f"end Chain{n};"]
    return "\n".join(lines) + "\n"


def chain_numpy(n: int):
    """Hand-written rhs; state order [p0, q0, p1, q1, ...] as bgc orders them."""
    def rhs(t, y):
        p, q = y[0::2], y[1::2]
        v = p / M
        e_in = np.concatenate(([E], q[:-1] * K))
        dp = e_in - R * v - q * K
        dq = v - np.concatenate((v[1:], [0.0]))
        out = np.empty_like(y)
        out[0::2], out[1::2] = dp, dq
        return out
    return rhs


def lambdified(model_path: str):
    """The bgc equations inlined to one expression per state, lambdified with numpy."""
    eq = run(model_path, until="equations")["equations"]
    rows = eq.explicit(max_ops=10**9)
    xs = eq.state_symbols()
    model = bgc.compile(model_path)
    params = {sp.Symbol(n, real=True): v for n, v in {**model.parameters, **model.inputs}.items()}
    exprs = [e.xreplace(params) for name, e in rows if name.startswith("der(")]
    t = sp.Symbol("t", real=True)
    f = sp.lambdify((t, xs), exprs, "numpy")
    return lambda tt, y: np.asarray(f(tt, y), dtype=float)


def timeit(fn, repeat=1):
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def bench_model(label, path, t_end=None, numpy_rhs=None, do_lambdify=True, inputs=None):
    t0 = time.perf_counter()
    model = bgc.compile(path)
    compile_s = time.perf_counter() - t0
    t_end = t_end or model.experiment.get("t_end", 1.0)
    y0 = np.array(list(model.states.values()))
    t_sim, res = timeit(lambda: model.simulate(t_end=t_end, dt=t_end / 100, rtol=RTOL, atol=ATOL,
                                               inputs=inputs or {}), repeat=3)
    row = {"model": label, "states": len(y0), "compile_s": compile_s, "bgc_s": t_sim}
    row["steps"] = res.stats["steps"]
    if do_lambdify:
        f = lambdified(path)
        row["lambdify_s"], sol = timeit(lambda: solve_ivp(f, (0, t_end), y0, method="BDF", rtol=RTOL, atol=ATOL),
                                        repeat=3)
        assert sol.success, sol.message
    if numpy_rhs is not None:
        row["numpy_s"], sol = timeit(lambda: solve_ivp(numpy_rhs, (0, t_end), y0, method="BDF", rtol=RTOL, atol=ATOL),
                                     repeat=3 if len(y0) <= 200 else 1)
        assert sol.success, sol.message
    return row


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="10,100,1000")
    ap.add_argument("--t-end", type=float, default=2.0)
    ap.add_argument("--skip-lambdify-above", type=int, default=300)
    args = ap.parse_args(argv)
    os.environ.setdefault("BGC_CACHE_DIR", tempfile.mkdtemp(prefix="bgc-bench-"))  # cold compiles
    rows = []
    for name in ("mass_spring_damper", "quarter_car", "orifice_tank", "two_tanks_hierarchical"):
        path = str(ROOT / "examples" / f"{name}.bg")
        rows.append(bench_model(name, path))
    tmp = Path(tempfile.mkdtemp(prefix="bgc-chain-"))
    for n in (int(s) for s in args.sizes.split(",")):
        path = tmp / f"chain{n}.bg"
        path.write_text(chain_source(n))
        rows.append(bench_model(f"chain N={n}", str(path), args.t_end, chain_numpy(n),
                                do_lambdify=n <= args.skip_lambdify_above))
    print(f"{'model':<24}{'states':>7}{'compile s':>11}{'bgc s':>10}{'BDF+lambdify s':>16}"
          f"{'ratio':>8}{'BDF+numpy s':>13}{'ratio':>8}")
    for r in rows:
        lam = r.get("lambdify_s")
        npy = r.get("numpy_s")
        print(f"{r['model']:<24}{r['states']:>7}{r['compile_s']:>11.2f}{r['bgc_s']:>10.4f}"
              + (f"{lam:>16.3f}{lam / r['bgc_s']:>8.0f}" if lam else f"{'-':>16}{'-':>8}")
              + (f"{npy:>13.3f}{npy / r['bgc_s']:>8.0f}" if npy else f"{'-':>13}{'-':>8}"))
    print("ratio = scipy time / bgc time (same rtol, atol; compile time excluded from bgc s)")


if __name__ == "__main__":
    main()
