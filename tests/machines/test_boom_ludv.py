"""The simplified LUDV boom (paper 001, Sec. 3.5): its transfer function derived from the bond graph
against the paper's eq. (7), term by term."""
import numpy as np
import sympy as sp
from scipy.signal import StateSpace, lsim

import bgc
from bgc.tools.linearize import linearize, symbolic, transfer_functions

from ..conftest import ROOT

MODEL = ROOT / "machines" / "boom_ludv_simplified.bg"


def test_transfer_function_against_eq7():
    A, B, C, D = symbolic(MODEL, ["xv", "Fc"], ["y"])
    G = transfer_functions(A, B, C, D)
    s = sp.Symbol("s")
    Kq, A1, A2, V1, V2, beta, m, Bc = (sp.Symbol(n, real=True) for n in ("Kq", "A1", "A2", "V1", "V2", "beta_e", "m", "Bc"))
    a0, a1, a2 = V1 * V2 * m, Bc * V1 * V2, beta * (V2 * A1 ** 2 + V1 * A2 ** 2)      # as printed in eq. (7)
    b1 = beta * Kq * (A1 * V2 + V1 * A2 ** 2 / A1)                                      # as printed in eq. (7)
    assert sp.simplify(G[0, 0] - b1 / (s * (a0 * s ** 2 + a1 * s + a2))) == 0
    # The load-force term: the printed b2 = V1*V2 would make a constant force give a ramp in y;
    # the bond graph gives b2(s) = -V1*V2*s: a constant force only compresses the oil (an offset),
    # and a force opposing the piston (eq. 6) lowers y.  docs/ludv_boom.md derives it.
    derived_b2 = -V1 * V2 * s
    assert sp.simplify(G[0, 1] - derived_b2 / (s * (a0 * s ** 2 + a1 * s + a2))) == 0
    assert sp.simplify(G[0, 1] - V1 * V2 / (s * (a0 * s ** 2 + a1 * s + a2))) != 0


def test_simulation_matches_the_linear_model():
    model = bgc.compile(MODEL)
    lin = linearize(model, ["xv"], ["y"])
    t = np.linspace(0, 2, 1001)
    xv = np.where(t >= 0.1, 1e-3, 0.0)
    r = model.simulate(times=t, inputs={"xv": (t, xv)}, rtol=1e-10, atol=1e-14)
    _, y, _ = lsim(StateSpace(lin.A, lin.B, lin.C, lin.D), xv, t)
    assert np.max(np.abs(r["y"] - y)) < 1e-3 * np.max(np.abs(y))
    # on average (the oil column still rings) the piston moves at Q1/A1 = Kq*xv/A1
    v = (r["y"][-1] - r["y"][500]) / (t[-1] - t[500])
    assert abs(v - 0.4 * 1e-3 / 1.131e-2) < 0.02 * 0.4 * 1e-3 / 1.131e-2


def test_both_boom_variants_follow_a_current_step():
    step = (np.array([0.0, 0.5, 0.501, 10.0]), np.array([0.0, 0.0, 0.8, 0.8]))
    expected = 2.825e-4 * (0.8 - 0.1)                    # Kq*KI*(I - Id), eq. (1) and (4)
    for variant in ("ExcavatorBoomLudv", "ExcavatorBoomLudvSimplified"):
        model = bgc.compile(ROOT / "machines" / "excavator_boom_ludv.bg", model=variant)
        r = model.simulate(inputs={"I": step})
        assert r.time[-1] == 3.0
        hold = r["theta"][: int(0.5 / 0.005)]
        assert np.ptp(hold) < 1e-3                       # the start pressures hold the pose
        assert r["Q1"][-1] == np.float64(r["Q1"][-1]) and abs(r["Q1"][-1] - expected) < 0.01 * expected
        assert r["theta"][-1] - r["theta"][0] > 0.05     # the boom rises


def test_linearised_boom_follows_the_nonlinear_one_for_a_small_load_step():
    model = bgc.compile(ROOT / "machines" / "excavator_boom_ludv.bg", model="ExcavatorBoomLudvSimplified")
    settle = model.simulate(t_end=3.0, dt=0.01, params={"cyl.b_visc": 2e5})      # a damped settling run
    x_eq = {s: settle[s][-1] for s in model.states}
    lin = linearize(model, ["links.tau_ext"], ["y"], x=x_eq, params={"cyl.b_visc": 2e5})
    t = np.linspace(0, 1.0, 501)
    step = 500.0                                         # N m, 0.3 % of the gravity torque
    r = model.simulate(times=t, x0=x_eq, inputs={"links.tau_ext": step}, params={"cyl.b_visc": 2e5},
                       rtol=1e-10, atol=1e-15)
    _, y, _ = lsim(StateSpace(lin.A, lin.B, lin.C, lin.D), np.full(t.size, step), t)
    dy = r["y"] - r["y"][0]
    assert np.max(np.abs(dy)) > 0
    assert np.max(np.abs(dy - y)) < 0.01 * np.max(np.abs(dy))
