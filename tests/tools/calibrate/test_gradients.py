"""The fits' Jacobian from sensitivities (fit.Problem.jacobian) against finite differences, and fits
that converge to the same parameters with both gradient modes."""
from pathlib import Path

import numpy as np
import pytest

import bgc
from bgc.diagnostics import BgcError
from bgc.tools.calibrate.data import Dataset
from bgc.tools.calibrate.fit import FitParam, Problem, default_gradients, fit_model

FIXTURES = Path(__file__).resolve().parent / "fixtures"
TRUTH = {"kp": 1.2e-5, "a1": 1.6e-5, "a2": 2.5e-5}


def _data(model, t_end=600.0, n=151, seed=3):
    t = np.linspace(0.0, t_end, n)
    u = 3.0 + 2.5 * np.sin(2 * np.pi * 2 * t / t_end) + 1.0 * np.sign(np.sin(2 * np.pi * 7 * t / t_end))
    r = model.simulate(times=t, params=TRUTH, inputs={"u": (t, u)}, rtol=1e-10, atol=1e-14)
    rng = np.random.default_rng(seed)
    cols = {"cmd": u}
    for o in ("h1", "h2"):
        cols[f"m_{o}"] = r[o] + rng.normal(0.0, 0.002 * np.ptp(r[o]), t.size)
    return Dataset("synthetic", t, cols)


@pytest.fixture(scope="module")
def tanks():
    model = bgc.compile(FIXTURES / "two_tanks.bg")
    return model, _data(model)


def _problem(model, data, **kw):
    return Problem(model, data, {"u": "cmd"}, {"h1": "m_h1", "h2": "m_h2"}, **kw)


def test_sensitivity_jacobian_matches_central_differences(tanks):
    model, data = tanks
    problem = _problem(model, data, rtol=1e-10)
    assert problem.gradients == "sensitivities"
    at = {"kp": 1.0e-5, "a1": 2.0e-5, "a2": 2.0e-5, "tank1.q0": 1e-3}
    names = list(at)
    J = problem.jacobian(at, names)
    assert J.shape == (2 * data.time.size, 4)
    tight = _problem(model, data, rtol=1e-12, atol=1e-18, gradients="finite-differences")   # differences need it
    for j, name in enumerate(names):
        h = 1e-3 * at[name]
        fd = (tight.scaled_residual({**at, name: at[name] + h})
              - tight.scaled_residual({**at, name: at[name] - h})) / (2 * h)
        assert np.max(np.abs(J[:, j] - fd)) < 1e-4 * np.max(np.abs(fd)), name
    # the optimizer's own sensitivity runs (jac_rtol 1e-5) are within 5e-4 of each column (measured 1.4e-4)
    loose = _problem(model, data).jacobian(at, names)
    assert np.max(np.abs(loose - J) / np.max(np.abs(J), axis=0)) < 5e-4


def test_data_side_settings_get_finite_difference_columns(tanks):
    model, data = tanks
    gain = lambda name, t, u, params: u * params.get("@gain", 1.0)     # noqa: E731
    problem = _problem(model, data, input_transform=gain, rtol=1e-12, atol=1e-18)
    at = {"kp": 1.0e-5, "@gain": 1.1}
    J = problem.jacobian(at, ["kp", "@gain"], steps={"@gain": 1e-4})
    # the pump flow is kp * gain * u: d/d gain = kp/gain * d/d kp
    assert np.max(np.abs(J[:, 1] - J[:, 0] * at["kp"] / at["@gain"])) < 1e-3 * np.max(np.abs(J[:, 1]))


def test_both_gradient_modes_fit_the_same_parameters(tanks):
    model, data = tanks
    start = [FitParam("kp", 0.7e-5, 1e-7, 1e-3, 1e-5), FitParam("a1", 1.0e-5, 1e-7, 1e-3, 1e-5),
             FitParam("a2", 3.5e-5, 1e-7, 1e-3, 1e-5)]
    fits = {mode: fit_model(_problem(model, data, gradients=mode), start) for mode in
            ("sensitivities", "finite-differences")}
    for name, truth in TRUTH.items():
        by_sens, by_fd = fits["sensitivities"].values[name], fits["finite-differences"].values[name]
        assert by_sens == pytest.approx(by_fd, rel=1e-4), name
        assert by_sens == pytest.approx(truth, rel=0.02), name
        assert fits["sensitivities"].stderr[name] == pytest.approx(fits["finite-differences"].stderr[name], rel=0.02)
    # the sensitivity fit iterates at rtol 1e-6 (its optimum moves by that integration error) and
    # reports at 1e-8, as the finite-difference fit
    assert fits["sensitivities"].cost == pytest.approx(fits["finite-differences"].cost, rel=1e-3)


def test_the_gradient_switch(tanks):
    model, data = tanks
    with pytest.raises(BgcError, match="gradients must be one of"):
        _problem(model, data, gradients="adjoint")
    with default_gradients("finite-differences"):
        problem = _problem(model, data)
    assert problem.gradients == "finite-differences" and problem.rtol == problem.fit_rtol == 1e-8
    problem = _problem(model, data)
    assert problem.gradients == "sensitivities" and (problem.rtol, problem.fit_rtol) == (1e-8, 1e-6)
    assert problem.jac_rtol == 1e-5


def test_the_cli_flag():
    from bgc.cli import build_parser

    parser = build_parser()
    base = ["calibrate", "m.bg", "--data", "d.csv", "--output", "y=y"]
    assert parser.parse_args(base).gradients == "sensitivities"
    assert parser.parse_args(base + ["--gradients", "finite-differences"]).gradients == "finite-differences"
    with pytest.raises(SystemExit):
        parser.parse_args(base + ["--gradients", "adjoint"])


def test_a_point_without_sensitivities_falls_back_to_differences(tanks, monkeypatch):
    model, data = tanks
    problem = _problem(model, data)
    calls = []
    monkeypatch.setattr(problem, "jacobian", lambda *a, **k: calls.append(a) and None)
    start = [FitParam(name, 1.5e-5, 1e-7, 1e-3, 1e-5) for name in TRUTH]
    fit = fit_model(problem, start)
    assert calls
    for name, truth in TRUTH.items():
        assert fit.values[name] == pytest.approx(truth, rel=0.02), name


def test_shooting_jacobian_matches_central_differences(tanks):
    """Three segments: the columns of the parameters and of the segment start states `@seg<k>.<state>`
    from one sensitivity run per segment, against central differences of whole segmented simulations.
    A fitted start value (tank1.q0) acts in the first segment only; A also sets the first segment's
    derived start value tank2.q0 = 0.1 A; @seg<k> acts in segment k only."""
    model, data = tanks
    problem = _problem(model, data, rtol=1e-10, shooting=3)
    at = {"kp": 1.0e-5, "a1": 2.0e-5, "a2": 2.0e-5, "A": 0.012, "tank1.q0": 1.1e-3,
          **{name: 1.3e-3 - 1e-4 * k for k, name in enumerate(problem.segment_names())}}
    names = list(at)
    assert len(names) == 5 + 2 * 2
    J = problem.jacobian(at, names)
    n = data.time.size
    tight = _problem(model, data, rtol=1e-12, atol=1e-18, gradients="finite-differences", shooting=3)
    for j, name in enumerate(names):
        h = 1e-3 * at[name]
        fd = (tight.scaled_residual({**at, name: at[name] + h})
              - tight.scaled_residual({**at, name: at[name] - h})) / (2 * h)
        assert np.max(np.abs(fd)) > 0, name
        assert np.max(np.abs(J[:, j] - fd)) < 1e-4 * np.max(np.abs(fd)), name
    rows = np.arange(2 * n) % n                  # the sample of each row (two channels)
    b1, b2 = problem.segment_bounds[1:]
    first, second = rows < b1, (rows >= b1) & (rows < b2)
    assert np.all(J[~first, names.index("tank1.q0")] == 0.0)
    for name in problem.segment_names():
        own = second if name.startswith("@seg1.") else rows >= b2
        assert np.all(J[~own, names.index(name)] == 0.0) and np.any(J[own, names.index(name)] != 0.0), name


def test_shooting_fits_the_drifting_axis_alike_with_both_gradients():
    """docs/calibration.md's drift example (a 2 kg mass, b = 3 N s/m, an unmodelled bias of 0.3 N,
    8 segments): the sensitivities' fit gives the finite differences' estimates (M = 1.906 kg,
    b = 2.876 N s/m, within 5 % of the truth) to a small fraction of their standard errors."""
    from .test_fit import axis_fit

    fits = {}
    for mode in ("sensitivities", "finite-differences"):
        with default_gradients(mode):
            fits[mode] = axis_fit(8)
        assert fits[mode].gradients == mode
    by_sens, by_fd = fits["sensitivities"], fits["finite-differences"]
    for name, truth in (("M", 2.0), ("b", 3.0)):
        assert abs(by_sens.values[name] - by_fd.values[name]) < 0.1 * by_fd.stderr[name], name
        assert by_sens.stderr[name] == pytest.approx(by_fd.stderr[name], rel=0.02), name
        assert by_sens.values[name] == pytest.approx(truth, rel=0.05), name
    assert by_sens.cost == pytest.approx(by_fd.cost, rel=1e-3)
    for name, value in by_fd.segment_starts.items():      # each fitted from its segment alone: looser
        assert by_sens.segment_starts[name] == pytest.approx(value, rel=1e-2, abs=1e-3), name
