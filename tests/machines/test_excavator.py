"""The HX60W-2 excavator: it compiles, runs the three step experiments of the paper (Fig. 13-15)
without solver failure, and its two variants of the Fig. 11 algebraic loop agree."""
import csv
from pathlib import Path

import numpy as np
import pytest

import bgc

from ..conftest import ROOT

MODEL = ROOT / "machines" / "excavator_hx60w.bg"
GOLDEN = ROOT / "tests" / "golden"
STEP = (np.array([0.0, 0.5, 0.52, 10.0]), np.array([0.0, 0.0, 1.0, 1.0]))   # = machines/inputs/step_at_0.5s.csv
INPUTS = ("u_boom", "u_arm", "u_bucket")
GOLDEN_COLUMNS = ["boom_angle", "arm_angle", "bucket_angle", "p_pump1", "p_pump2"]


@pytest.fixture(scope="module")
def merged():
    return bgc.compile(MODEL)


@pytest.fixture(scope="module")
def two_r():
    return bgc.compile(MODEL, model="ExcavatorHX60W_TwoR")


def test_structure_and_state_count(merged, two_r):
    report = merged.report
    assert "model ExcavatorHX60W: 26 states" in report
    # one degree of freedom per joint: the link CoG inertias are eliminated through the mass matrix
    assert "6 in derivative causality" in report and "linear system (mass matrix) in C" in report
    assert "algebraic loop solved by Newton iteration in C: confluence.logic2.law, confluence.check.law" in two_r.report
    assert "algebraic loop solved" not in report      # the merged R removes the loop (paper Fig. 11b)


def test_step_experiments_run_and_move_the_right_link(merged):
    results = {name: merged.simulate(inputs={name: STEP}) for name in INPUTS}
    for name, r in results.items():
        assert r.time[-1] == pytest.approx(4.0)          # no solver failure
    boom, arm, bucket = (results[n] for n in INPUTS)
    assert boom["boom_angle"][-1] - boom["boom_angle"][0] > 0.4        # the boom rises
    assert abs(boom["arm_angle"][-1] - boom["arm_angle"][0]) < 0.01
    assert arm["arm_angle"][-1] - arm["arm_angle"][0] > 0.8            # arm driven to its end stop
    assert bucket["bucket_angle"][-1] - bucket["bucket_angle"][0] > 0.7
    # at the bucket's end stop the pump delivers through the main relief: 240 bar + override
    # Q/K = 0.9e-3/1e-9 Pa = 9 bar (+ half the 2 bar transition)
    q_relief = 1.0e-3 - 0.1e-3 * 2.5e7 / 2.5e7        # pump curve at about 250 bar
    assert bucket["p_pump1"][-1] == pytest.approx(2.4e7 + q_relief / 1e-9 + 1e5, rel=0.01)
    # before the step the machine holds its pose: the start pressures balance the static load
    still = boom["boom_angle"][: int(0.5 / 0.005)]
    assert np.max(np.abs(still - still[0])) < 2e-3


def test_two_r_loop_and_merged_r_give_the_same_trajectories(merged, two_r):
    # The merged R applies the check valve's cracking to the whole drop of the path instead of the
    # check valve's own share; the two differ only while pump 2 exceeds the boom cap pressure.
    for name in INPUTS:
        a, b = merged.simulate(inputs={name: STEP}), two_r.simulate(inputs={name: STEP})
        for col in ("boom_angle", "arm_angle", "bucket_angle"):
            assert np.max(np.abs(a[col] - b[col])) < 5e-4, (name, col)           # rad
        for col in ("p_pump1", "p_pump2", "p_boom_a"):
            assert np.max(np.abs(a[col] - b[col])) < 5e5, (name, col)            # Pa (5 bar)


@pytest.mark.parametrize("name", INPUTS)
def test_step_golden(merged, name):
    r = merged.simulate(inputs={name: STEP})
    with open(GOLDEN / f"excavator_{name}.csv") as fh:
        rows = list(csv.reader(fh))
    data = np.array(rows[1:], dtype=float)
    assert rows[0] == ["time"] + GOLDEN_COLUMNS
    keep = slice(None, None, 40)
    assert np.allclose(r.time[keep], data[:, 0])
    for j, col in enumerate(GOLDEN_COLUMNS, start=1):
        scale = np.max(np.abs(data[:, j]))
        assert np.max(np.abs(r[col][keep] - data[:, j])) <= 1e-6 * scale, col


def write_goldens():
    """Regenerate tests/golden/excavator_*.csv (on purpose only)."""
    model = bgc.compile(MODEL)
    for name in INPUTS:
        r = model.simulate(inputs={name: STEP})
        with open(GOLDEN / f"excavator_{name}.csv", "w", newline="") as fh:
            w = csv.writer(fh, lineterminator="\n")
            w.writerow(["time"] + GOLDEN_COLUMNS)
            for i in range(0, len(r.time), 40):
                w.writerow([repr(float(r.time[i]))] + [repr(float(r[c][i])) for c in GOLDEN_COLUMNS])


if __name__ == "__main__":
    write_goldens()


@pytest.mark.parametrize("variant", ["merged", "two_r"])
def test_analytic_jacobian_matches_finite_differences(variant, merged, two_r):
    """The generated Jacobian through the mass-matrix solve and the Newton loop (implicit
    function theorem in C) against central differences of the generated rhs."""
    model = merged if variant == "merged" else two_r
    r = model.simulate(t_end=0.8, dt=0.01, inputs={"u_boom": STEP})
    x = np.array([r[s][-1] for s in model.states])
    inputs = {"u_boom": 1.0}
    J = model.jacobian(0.8, x, inputs=inputs)
    for j, name in enumerate(model.states):
        if name.endswith("spool.q") and x[j] == 0.0:
            continue   # a neutral spool sits on the kink of the bypass-area table: one-sided slope
        errors = []
        for rel in (1e-3, 1e-4, 1e-6):      # truncation error shrinks, round-off grows: take the best
            h = rel * max(abs(x[j]), 1e-9)
            xp, xm = x.copy(), x.copy()
            xp[j] += h
            xm[j] -= h
            fp, fm = model.rhs(0.8, xp, inputs=inputs), model.rhs(0.8, xm, inputs=inputs)
            column = (fp - fm) / (2 * h)
            roundoff = 1e-13 * (np.abs(fp) + np.abs(fm)) / h      # what the difference itself resolves
            scale = np.abs(column) + 1e-6 * np.max(np.abs(J), axis=1) + roundoff + 1e-12
            errors.append(np.max(np.abs(J[:, j] - column) / scale))
        assert min(errors) < 1e-3, name
