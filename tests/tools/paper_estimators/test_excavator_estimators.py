"""The paper's estimators (Section 3) recover the excavator model's parameters from noisy,
quantised synthetic measurements."""
import math

import numpy as np
import pytest

from bgc.tools.paper_estimators import hx60w_excavator as est

from .excavator_data import CQ, PUMP1_CURVE, PUMP2_CURVE, STEP, record

# arm cylinder 90/60 mm and the valve areas of machines/excavator_hx60w.bg (the truth)
AA_ARM, AB_ARM = 6.362e-3, 3.534e-3
A_C, A_MAX = 6e-5, 1.2e-4
TRUTH = {
    "Ceq1": CQ * A_C / 2,                 # four bypasses of A_c in series
    "Ceq2": CQ * (3e-5 + 2e-5),           # swing bypass || orifice
    "Cq3": CQ / math.sqrt(1 / (2 * A_MAX) ** 2 + 1 / A_MAX ** 2),   # load check + P->A passage
    "cqA_bypass": CQ * A_C, "cqA_swing": CQ * 3e-5, "cqA_orifice": CQ * 2e-5,
    "cqA_return": CQ * A_MAX,             # B->T passage at full stroke
}
WINDOW = (0.9, 1.1)   # s: the arm moves steadily, far from its end stops


def window_mean(data, channel):
    t = data["time"]
    keep = (t >= WINDOW[0]) & (t <= WINDOW[1])
    return float(np.mean(data[channel][keep]))


@pytest.fixture(scope="module")
def arm_records():
    # the records end at 1.3 s, before the arm reaches an end stop; pressure sensors at 1 kHz
    fold, _ = record({"u_arm": STEP}, seed=1, dt=0.001, t_end=1.3)
    spread, _ = record({"u_arm": (STEP[0], -STEP[1])}, seed=2, dt=0.001, t_end=1.3)
    return fold, spread


def test_two_pump_path_and_valve_split(arm_records):
    fold, spread = arm_records
    P1 = (window_mean(fold, "p_pump1"), window_mean(spread, "p_pump1"))
    P2 = (window_mean(fold, "p_pump2"), window_mean(spread, "p_pump2"))
    P3 = (window_mean(fold, "p_arm_a"), window_mean(spread, "p_arm_b"))
    Q1 = tuple(est.pump_flow(p, *PUMP1_CURVE) for p in P1)
    Q2 = tuple(est.pump_flow(p, *PUMP2_CURVE) for p in P2)
    path = est.two_pump_path(P1, P2, P3, Q1, Q2)
    split = est.bypass_split(path.Ceq1, path.Ceq2, swing_area_ratio=0.5)
    # Tolerance, from the noise: each window mean carries 1 % of a ~90 bar range / sqrt(201) =
    # 0.06 bar; Pm comes from the 2x2 solve of eq. (6), which amplifies it several times, and the
    # drops are 12 bar (Ceq1) and 2-5 bar (Ceq2, Cq3).  Over 20 noise seeds the relative errors had
    # standard deviations 1.8 % (Ceq1), 5.6 % (Ceq2), 6-7 % (Cq3), 11 % (the orifice, a difference
    # of two estimates) and biases below 2.5 % (the motion is only near-steady); the tolerances are
    # about three standard deviations plus the bias.
    assert path.Ceq1 == pytest.approx(TRUTH["Ceq1"], rel=0.06)
    assert path.Ceq2 == pytest.approx(TRUTH["Ceq2"], rel=0.18)
    assert path.Cq3_in == pytest.approx(TRUTH["Cq3"], rel=0.20)
    assert path.Cq3_out == pytest.approx(TRUTH["Cq3"], rel=0.20)
    assert split["cqA_bypass"] == pytest.approx(TRUTH["cqA_bypass"], rel=0.06)
    assert split["cqA_swing"] == pytest.approx(TRUTH["cqA_swing"], rel=0.06)
    assert split["cqA_orifice"] == pytest.approx(TRUTH["cqA_orifice"], rel=0.35)
    # Pm lies between the pumps and the cylinder
    assert P3[0] < path.Pm_in < min(P1[0], P2[0])


def test_return_passage_from_cylinder_outflow(arm_records):
    fold, _ = arm_records
    p1, p2 = window_mean(fold, "p_pump1"), window_mean(fold, "p_pump2")
    Q_in = est.pump_flow(p1, *PUMP1_CURVE) + est.pump_flow(p2, *PUMP2_CURVE)
    Q_out = est.cylinder_outflow(Q_in, AA_ARM, AB_ARM)          # eq. (4)
    c = est.flow_coefficient(Q_out, window_mean(fold, "p_arm_b") - 0.0)   # tank at atmosphere
    # the rod-side drop is ~1 bar, its record's range 10 bar: noise 0.1 bar/sqrt(201) = 0.007 bar
    # -> 0.7 % in dP, 0.4 % in c; the pump flows from the curves at noisy pressures add < 0.1 %
    assert c == pytest.approx(TRUTH["cqA_return"], rel=0.04)


def boom_geometry():
    """The start pose of the Manipulator (link lengths, CoGs, masses of the model's specification)."""
    th1, th2, th3 = 0.5, -1.4, -2.4
    links = [(610.0, 897.0, 1.89, 4.2, th1), (250.0, 110.0, 0.99, 2.3, th2), (160.0, 20.7, 0.40, 1.05, th3)]
    bodies, pivot = [], (0.0, 0.0)
    for m, J, cog, length, th in links:
        if m == 160.0:
            # the bucket linkage's side links (24 kg with half the H-link) pivot 0.37 m from the
            # wrist: carried as a point mass at the wrist (0.2 m off their CoG: 1 kg m^2 of 16000)
            bodies.append((24.0, 0.35, pivot))
        bodies.append((m, J, (pivot[0] + cog * math.cos(th), pivot[1] + cog * math.sin(th))))
        pivot = (pivot[0] + length * math.cos(th), pivot[1] + length * math.sin(th))
    return bodies


def oil_bulk_modulus(p, beta=1.4e9, air=0.005, p_atm=101325.0, p_vap=1000.0):
    """Effective bulk modulus of the library's oil with entrained air at gauge pressure p
    (libraries/hydraulics/volume.bg: -v dP/dv of the liquid and the isothermal air)."""
    v_liquid, v_gas = (1 - air) / (1 + p / beta), air * (p_atm - p_vap) / (p + p_atm - p_vap)
    return (v_liquid + v_gas) / (v_liquid / (beta * (1 + p / beta)) + v_gas / (p + p_atm - p_vap))


def test_bulk_modulus_from_the_natural_frequency_with_the_valve_shut():
    # valve shut; released with the cap side 20 % below the holding pressure: the boom rings
    params = {"circuit.boom.pa_start": 0.8 * 4.2459e6}
    data, _ = record({}, seed=3, t_end=2.0, dt=0.001, params=params, channels=("boom_angle",))
    osc = est.fit_damped_oscillation(data["time"], data["boom_angle"])
    M = est.inertia_about((0.0, 0.0), boom_geometry())
    L, r = est.lever_geometry(0.5, a=0.9, b=1.6, phi0=0.9)
    x = L - 1.35                                    # cylinder extension from the pin geometry
    Aa, Ab, stroke, V0 = 8.659e-3, 5.341e-3, 0.75, 6e-4
    Va, Vb = V0 + Aa * x, V0 + Ab * (stroke - x)
    beta0 = est.bulk_modulus(osc.omega_n, M, Aa, Ab, Va, Vb, lever=r)
    # Eq. (10) has one beta0 for both chambers: what it finds is the stiffness-weighted effective
    # modulus of the oil with entrained air at the chambers' pressures (cap 42 bar: 1.33 GPa, rod
    # 10 bar: 0.89 GPa), not the liquid's 1.4 GPa.
    ka, kb = Aa ** 2 / Va, Ab ** 2 / Vb
    truth = (ka * oil_bulk_modulus(4.2459e6) + kb * oil_bulk_modulus(1e6)) / (ka + kb)
    # Tolerance 6 %: the frequency fit is within 0.5 % at this noise; the rest is the 1-DOF model of
    # eq. (9) - the arm and bucket are not rigid (their own oil columns) and gravity adds stiffness.
    assert beta0 == pytest.approx(truth, rel=0.06)
    assert est.capacitance(1e-3, beta0) == pytest.approx(1e-3 / truth, rel=0.06)
    assert 0 < osc.zeta < 0.2


def test_flow_coefficient_and_oscillation_fit_on_exact_data():
    dp = np.linspace(1e5, 1e7, 50)
    assert est.flow_coefficient(3e-6 * np.sqrt(dp), dp) == pytest.approx(3e-6, rel=1e-12)
    t = np.linspace(0, 2, 2001)
    wn, zeta = 40.0, 0.05
    y = 0.3 + 0.01 * np.exp(-zeta * wn * t) * np.cos(wn * math.sqrt(1 - zeta ** 2) * t + 0.4)
    osc = est.fit_damped_oscillation(t, y)
    assert osc.omega_n == pytest.approx(wn, rel=1e-6) and osc.zeta == pytest.approx(zeta, rel=1e-5)
    with pytest.raises(ValueError):
        est.flow_coefficient([1.0], [0.0])
