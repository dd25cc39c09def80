"""The LUDV paper's estimators on the boom model: valve gains from noisy step responses, and the
equivalent mass and load force of the links at several boom angles."""
import math

import numpy as np
import pytest

import bgc
from bgc.tools.paper_estimators import swe85_ludv_boom as ludv
from bgc.tools.paper_estimators.hx60w_excavator import lever_geometry

from ...conftest import ROOT

MODEL = ROOT / "machines" / "excavator_boom_ludv.bg"
MASSES, INERTIAS = (868.136, 357.115, 210.736), (450.9, 240.2, 94.9)
L, PHI = (2.0, 4.3, 5.2), (0.0, -0.45, -0.85)


def test_valve_gain_time_constant_and_dead_band_from_step_responses():
    model = bgc.compile(MODEL, model="ExcavatorBoomLudvSimplified")
    rng = np.random.default_rng(7)
    records = []
    t = np.arange(0.0, 1.5, 0.005)
    for current in (0.4, 0.6, 0.8, 1.0):
        step = (np.array([0, 0.2, 0.2001, 5]), np.array([0, 0, current, current]))
        r = model.simulate(times=t, inputs={"I": step}, params={"cyl.k_stop": 0.0}, rtol=1e-9, atol=1e-14)
        q = r["Q1"]
        noisy = q + rng.normal(0, 0.01 * np.ptp(q), q.size)           # flow meter noise: 1 % of range
        noisy = np.round(noisy / 1e-7) * 1e-7                          # 0.006 L/min resolution
        records.append((current, t, noisy, 0.2001))
    gains = ludv.valve_gains(records)
    # Tolerances: each step's steady flow is fitted from ~260 samples with 1 % noise (0.06 % of
    # the flow in the mean), so the slope through four points carries ~0.1 %, the intercept (Id)
    # ~1 % of 0.1 A; the time constant is fitted from the rise (tau = 0.08 s = 16 samples): ~2 %.
    assert gains.KqKI == pytest.approx(2.825e-4, rel=0.01)
    assert gains.Id == pytest.approx(0.1, abs=0.01)
    assert gains.b == pytest.approx(0.08, rel=0.05)


@pytest.mark.parametrize("theta", [0.1, 0.3, 0.6])
def test_equivalent_mass_and_load_force_match_the_model(theta):
    model = bgc.compile(MODEL, model="ExcavatorBoomLudvSimplified")
    J = ludv.inertia_about_pivot(MASSES, INERTIAS, L)
    _, r = lever_geometry(theta, a=0.6, b=1.5, phi0=1.2)
    # load force (eq. 13): the horizontal distances of G1..G3 from O1 at this angle
    xs = [l * math.cos(theta + p) for l, p in zip(L, PHI)]
    F = ludv.load_force(MASSES, xs, lever=r)
    # the model at rest at this angle: the cylinder force that makes the links' acceleration zero
    states = list(model.states)
    x = np.array([model.states[s] for s in states])
    x[states.index("links.w.x")] = theta
    Aa, Ab = 1.131e-2, 5.655e-3
    k = states.index("cyl.oil_a.q")
    k_rod = states.index("cyl.oil_b.q")
    y = lever_geometry(theta, 0.6, 1.5, 1.2)[0] - 1.2      # the piston position follows from the pins
    x[k_rod] = 0.0
    # choose the cap-side compression so that A1*p1 = F (rod side at 0), then the angular
    # momentum must not change: d(p_w)/dt = 0
    Va = 1.5e-3 + Aa * y
    x[k] = F / Aa * Va / 7e8
    dpw = model.rhs(0.0, x)[states.index("links.inertia.p")]
    assert abs(dpw) < 1e-6 * F * r
    # equivalent mass (eqs. 8-11 with the moment arm): a force step dF at rest accelerates the
    # piston by dF/m_eq
    dF = 1000.0
    x2 = x.copy()
    x2[k] += dF / Aa * Va / 7e8
    domega = (model.rhs(0.0, x2) - model.rhs(0.0, x))[states.index("links.inertia.p")] / J
    assert dF / (domega * r) == pytest.approx(ludv.equivalent_mass(J, r), rel=1e-6)
