"""Benchmark: the least-squares Jacobian of the calibration fits from CVODES forward sensitivities
against finite differences, in one run, on the documented Cascaded Tanks calibration
(docs/calibration.md; data in ../shared/data/cascaded_tanks/, not part of bgc) and on the documented
drift example with multiple shooting.

Part 1 is the plain model's fit as documented (7 parameters, `--multistart 4`); part 2 (`--rounds N`,
default 1) runs the documented loop with N diagnosis rounds: the plain fit again, the fit of every
candidate effect at every place, and the refit with the best; part 3 is the drift example of
docs/calibration.md (a 2 kg mass, an unmodelled bias force, `shooting=8`: 2 parameters and 14 segment
start states).  Each part runs once with sensitivities first, untimed, so that every model it compiles
is in the cache (the library is the same for both modes); then timed with
gradients="finite-differences" and with gradients="sensitivities".  Printed: wall time and CPU time
of this process (on a shared machine the CPU time is the steadier measure), simulations (plain / with
sensitivities), the final cost and the speed-ups, and the machine's load average.  No thresholds:
speed is reported, not tested.

    python bench/bench_calibrate_gradients.py [--rounds 1] [--decimate 1] [--skip-loop] [--skip-shooting]

The data folder is ../shared/data/ beside the repository, or $BGC_SHARED_DATA.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import bgc  # noqa: E402
from bgc.tools.calibrate import fit as fit_module  # noqa: E402
from bgc.tools.calibrate.data import Dataset, load_data  # noqa: E402
from bgc.tools.calibrate.fit import Problem, fit_model  # noqa: E402
from bgc.tools.calibrate.loop import calibrate, parse_fit  # noqa: E402

# the records lie beside the working copy; BGC_SHARED_DATA names another folder (a git worktree elsewhere)
DATA = Path(os.environ.get("BGC_SHARED_DATA", ROOT.parent / "shared" / "data")) / "cascaded_tanks"
MODEL = ROOT / "machines" / "cascaded_tanks.bg"
FIT = ["kp=1e-4:1", "a1=1e-4:1", "a2=1e-4:1", "A2=0.05:20", "tank1.q0=0:100", "tank2.q0=0:400", "y_off=-3:3"]
EFFECTS = ["overflow", "overflow_split", "external_leakage", "input_lag"]


class Counter:
    """Counts the simulations of every Problem (plain runs and sensitivity runs)."""

    def __init__(self):
        self.plain = self.sens = 0
        self._run = Problem._run

    def __enter__(self):
        counter = self

        def counted(problem, *args, **kwargs):
            sens = kwargs.get("sensitivities", args[5] if len(args) > 5 else None)
            if sens:
                counter.sens += 1
            else:
                counter.plain += 1
            return counter._run(problem, *args, **kwargs)

        Problem._run = counted
        return self

    def __exit__(self, *exc):
        Problem._run = self._run


def decimated(data: Dataset, step: int) -> Dataset:
    if step <= 1:
        return data
    return Dataset(data.path, data.time[::step], {k: v[::step] for k, v in data.columns.items()})


def plain_fit(model, data, mode: str, multistart: int):
    problem = Problem(model, data, {"u": "u"}, {"y": "y"}, gradients=mode)
    params = [parse_fit(spec, model) for spec in FIT]
    return fit_model(problem, params, multistart=multistart)


def loop(data, mode: str, rounds: int, multistart: int):
    return calibrate(str(MODEL), data, inputs={"u": "u"}, outputs={"y": "y"}, fit=FIT, diagnose=True,
                     max_effects=rounds, multistart=multistart, families=EFFECTS, gradients=mode)


def drift_fit(mode: str):
    """The drift example of docs/calibration.md (tests/tools/calibrate/test_fit.py builds it) with 8
    shooting segments."""
    from tests.tools.calibrate.test_fit import axis_fit

    with fit_module.default_gradients(mode):
        return axis_fit(8)


def timed(what: str, mode: str, job):
    """Run `job`, print its wall and CPU time, simulations and `what(result)`; (wall, cpu)."""
    with Counter() as c:
        t0, c0 = time.perf_counter(), time.process_time()
        out = job()
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    print(f"  {mode:19s} {wall:8.1f} s wall {cpu:8.1f} s cpu   simulations {c.plain:5d} plain + {c.sens:4d} "
          f"with sensitivities   {what(out)}", flush=True)
    return wall, cpu


def compare(title: str, what, job) -> tuple[float, float]:
    """One part: a warm-up with sensitivities (compiles), then finite differences and sensitivities
    timed; prints and returns the speed-ups (wall, cpu)."""
    print(f"{title}:", flush=True)
    job("sensitivities")
    times = {mode: timed(what, mode, lambda mode=mode: job(mode)) for mode in ("finite-differences", "sensitivities")}
    ratios = tuple(fd / sens for fd, sens in zip(times["finite-differences"], times["sensitivities"]))
    print(f"  speed-up {ratios[0]:.1f}x wall, {ratios[1]:.1f}x cpu   (load average {load()})", flush=True)
    return ratios


def load() -> str:
    return " ".join(f"{x:.1f}" for x in os.getloadavg())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=1, help="diagnosis rounds of the loop part")
    ap.add_argument("--multistart", type=int, default=4)
    ap.add_argument("--decimate", type=int, default=1, help="keep every k-th sample (quick runs)")
    ap.add_argument("--skip-loop", action="store_true", help="only the plain fit")
    ap.add_argument("--skip-shooting", action="store_true", help="no shooting part")
    args = ap.parse_args(argv)
    print(f"load average {load()} on {os.cpu_count()} cores", flush=True)
    if not args.skip_shooting:
        compare("drift example, shooting=8 (2 parameters + 14 segment start states)",
                lambda r: f"cost {r.cost:.6g}  " + " ".join(f"{k}={v:.4g}" for k, v in r.values.items()), drift_fit)
    if not (DATA / "estimation.csv").exists():
        print(f"skipped: the Cascaded Tanks records are not in {DATA} (get them from 4TU.ResearchData, "
              "DOI 10.4121/12960104, see docs/calibration.md)")
        return 0
    data = decimated(load_data(DATA / "estimation.csv"), args.decimate)
    model = bgc.compile(MODEL)
    print(f"Cascaded Tanks, {data.time.size} samples, {len(FIT)} parameters, multistart {args.multistart}; "
          f"sensitivities available: {model.has_sensitivities}")
    compare("plain-model fit", lambda r: f"cost {r.cost:.6g}  " + " ".join(f"{k}={v:.4g}" for k, v in r.values.items()),
            lambda mode: plain_fit(model, data, mode, args.multistart))
    if not args.skip_loop:
        describe = lambda cal: (f"cost {cal.after.fit.cost:.6g}  added: "            # noqa: E731
                                + (", ".join(f"{c.effect} at {c.location}" for c in cal.after.effects) or "none"))
        compare(f"the loop, {args.rounds} diagnosis round(s), effects {', '.join(EFFECTS)}", describe,
                lambda mode: loop(data, mode, args.rounds, args.multistart))
    return 0


if __name__ == "__main__":
    sys.exit(main())
