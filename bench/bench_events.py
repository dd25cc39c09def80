"""Benchmark: CVODE's root finding on the switching functions (issue 13.3) on the HX60W-2 excavator.

A 10 s working cycle (boom up, arm in, bucket curl, then back; the cylinders reach their end stops)
is run with events off (the integrator crosses the valve and stop kinks by cutting its steps) and
"restart" (root finding: a step ends on each switch, and CVODE restarts there), at the model's
tolerances; each against a reference at rtol = 1e-10 (events restart, agreeing with the
reference of events off).  "restart" runs twice: with the root function of before (the whole
right-hand side, then the switching functions: `emit.SLICED_ROOTS = False`, built into a cache of
its own) and with the one of now (only the blocks the switching functions depend on).  Prints
steps, error-test and convergence failures, the events, the switching-function evaluations, the
real-time factor and the largest error of the outputs, all measured in this run; the times are the
best of --repeat (the machine is shared: the minimum is the least disturbed).

    python bench/bench_events.py [--t-end 10] [--repeat 3] [--settings]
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
import bgc  # noqa: E402
from bgc.backend_c import emit  # noqa: E402

MODES = ("off", "restart")


def cycle(t_end: float) -> dict:
    """The valve commands of the working cycle (piecewise linear, 50 ms ramps), scaled to t_end."""
    def series(points):
        t = np.array([p[0] for p in points]) * t_end / 10.0
        return t, np.array([p[1] for p in points])
    return {
        "u_boom": series([(0, 0), (0.5, 0), (0.55, 1), (4.0, 1), (4.05, -1), (7.0, -1), (7.05, 0), (10, 0)]),
        "u_arm": series([(0, 0), (1.0, 0), (1.05, 0.8), (5.0, 0.8), (5.05, -0.8), (8.5, -0.8), (8.55, 0), (10, 0)]),
        "u_bucket": series([(0, 0), (2.0, 0), (2.05, 1), (6.0, 1), (6.05, -1), (9.0, -1), (9.05, 0), (10, 0)]),
    }


# CVODE's settings tried with --settings (Model.simulate's solver_settings), against its defaults
SETTINGS = {
    "CVODE's defaults": {},
    "max order 4": {"max_order": 4},
    "max order 3": {"max_order": 3},
    "stability limit detection": {"stability_limit_detection": True},
    "Newton conv. coef. 0.05": {"nonlin_conv_coef": 0.05},
    "Newton conv. coef. 0.3": {"nonlin_conv_coef": 0.3},
    "Newton iterations 5": {"max_nonlin_iters": 5},
    "LU every 5 steps": {"lsetup_frequency": 5},
    "LU every 50 steps": {"lsetup_frequency": 50},
    "Jacobian every 20 steps": {"jac_eval_frequency": 20},
    "Jacobian every 200 steps": {"jac_eval_frequency": 200},
}


CPU = {"last": float("inf")}   # the least CPU time (time.process_time) of the last `run`'s repeats


def run(model, t_end, events, rtol=None, repeat=1, atol=None, settings=None):
    """The least wall time of `repeat` runs and the last result; CPU["last"] their least CPU time (on a
    shared machine the wall time also holds the waits for a core)."""
    best, cpu, result = float("inf"), float("inf"), None
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        result = model.simulate(t_end=t_end, dt=0.01, inputs=cycle(t_end), events=events, rtol=rtol, atol=atol,
                                solver_settings=settings)
        best = min(best, time.perf_counter() - t0)
        cpu = min(cpu, time.process_time() - c0)
    CPU["last"] = cpu
    return best, result


def error(result, ref) -> float:
    """The largest difference of an output over the run, relative to that output's range."""
    worst = 0.0
    for name in result.names:
        if name in result.columns and "." not in name:
            span = float(np.ptp(ref[name])) or 1.0
            worst = max(worst, float(np.max(np.abs(result[name] - ref[name]))) / span)
    return worst


def compile_both(path: str):
    """The model with the root function of before (whole right-hand side) and of now (its slice), each
    compiled into a cache folder of its own (the cache key does not see `emit.SLICED_ROOTS`)."""
    base = os.environ.get("BGC_CACHE_DIR") or tempfile.mkdtemp(prefix="bgc-bench-events-")
    models = {}
    for label, sliced in (("before", False), ("now", True)):
        os.environ["BGC_CACHE_DIR"] = os.path.join(base, label)
        emit.SLICED_ROOTS = sliced
        models[label] = bgc.compile(path)
    emit.SLICED_ROOTS = True
    return models


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--t-end", type=float, default=10.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--model", default=str(ROOT / "machines" / "excavator_hx60w.bg"))
    ap.add_argument("--settings", action="store_true", help="also CVODE's settings (SETTINGS), events off")
    args = ap.parse_args(argv)
    models = compile_both(args.model)
    model = models["now"]
    print(f"{model.name}: {len(model.states)} states, {model._lib.bgc_n_roots()} switching functions")
    _, ref = run(model, args.t_end, "restart", rtol=1e-10)
    _, ref_off = run(model, args.t_end, "off", rtol=1e-10)
    print(f"reference (rtol 1e-10): restart vs off differ by {error(ref, ref_off):.2e} of the outputs' ranges")
    print(f"{'events':<17}{'steps':>8}{'err fails':>11}{'conv fails':>12}{'rhs evals':>11}{'events':>8}"
          f"{'g evals':>9}{'wall s':>9}{'cpu s':>8}{'x real time':>13}{'max error':>11}")
    rows = {}
    cases = (("off", "now", "off"), ("restart/before", "before", "restart"), ("restart/now", "now", "restart"))
    for label, which, mode in cases:
        wall, r = run(models[which], args.t_end, mode, repeat=args.repeat)
        s = r.stats
        rows[label] = cpu = CPU["last"]
        print(f"{label:<17}{s['steps']:>8}{s['err_test_fails']:>11}{s['conv_fails']:>12}{s['rhs_evals']:>11}"
              f"{s['root_stops']:>8}{s['root_evals']:>9}{wall:>9.4f}{cpu:>8.4f}{args.t_end / cpu:>13.0f}"
              f"{error(r, ref):>11.2e}")
    print("  x real time: t_end over the CPU time")
    for label, _, _ in cases[1:]:
        print(f"  {label}: {rows['off'] / rows[label]:.2f}x the speed of events off (CPU time, same run)")
    print(f"  the sliced root function: restart {rows['restart/before'] / rows['restart/now']:.2f}x faster than "
          "with the whole right-hand side (CPU time, same run)")
    if args.settings:
        print(f"\nCVODE's settings, events off{'':<22}{'steps':>8}{'err fails':>11}{'conv fails':>12}"
              f"{'jac evals':>11}{'LU setups':>11}{'wall s':>9}{'cpu s':>8}{'x real time':>13}{'max error':>11}")
        for label, settings in SETTINGS.items():
            wall, r = run(model, args.t_end, "off", repeat=args.repeat, settings=settings)
            s = r.stats
            print(f"{label:<50}{s['steps']:>8}{s['err_test_fails']:>11}{s['conv_fails']:>12}{s['jac_evals']:>11}"
                  f"{s['lin_setups']:>11}{wall:>9.4f}{CPU['last']:>8.4f}{args.t_end / CPU['last']:>13.0f}"
                  f"{error(r, ref):>11.2e}")
    print("target of issue 13: >= 1000x real time at the same accuracy against the reference")


if __name__ == "__main__":
    main()
