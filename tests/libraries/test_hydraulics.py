"""The hydraulics library against hand calculations."""
import math

import numpy as np
import pytest
from scipy.optimize import brentq

import bgc

CQ = 0.62 * math.sqrt(2 / 860.0)     # Cd*sqrt(2/rho), the library default
P_TR = 1e4


# the oil of Volume and Cylinder: entrained air and the vapour floor (library defaults)
AIR, P_ATM, P_VAP = 0.005, 101325.0, 1000.0


def regularised_flow(cqA, dp):
    return cqA * dp / (dp * dp + P_TR * P_TR) ** 0.25


def specific_volume(p, beta, air=AIR):
    """Volume of the oil-air mixture at gauge pressure p per unit of its volume at atmospheric
    pressure: the liquid (modulus beta + p) and the air as an isothermal gas at P - p_vap."""
    return (1 - air) / (1 + p / beta) + air * (P_ATM - P_VAP) / (p + P_ATM - P_VAP)


def mixture_pressure(content, beta, air=AIR):
    """The gauge pressure at which oil of `content` (volume at atmospheric pressure) fills `1`:
    specific_volume(p) * content = 1, solved numerically (the library writes the root in closed form)."""
    return brentq(lambda p: specific_volume(p, beta, air) * content - 1.0, P_VAP - P_ATM + 1e-9, 1e9,
                  xtol=1e-9, rtol=1e-14)


def hand_bulk_modulus(p, beta, air=AIR):
    """-v dP/dv of specific_volume, differentiated by hand."""
    v = specific_volume(p, beta, air)
    dv = (1 - air) / (beta * (1 + p / beta) ** 2) + air * (P_ATM - P_VAP) / (p + P_ATM - P_VAP) ** 2
    return v / dv


def compile_circuit(body, outputs, t_end, extra=""):
    text = f"""model Circuit
  import hydraulics.*;
{extra}
{body}
{outputs}
  experiment(t_end = {t_end}, dt = {t_end / 200});
end Circuit;
"""
    return bgc.compile(source=text)


FEED = """
  parameter Q = 5e-4 "m^3/s";
  Sf pump(f = Q);
  0 outlet;
  Volume line(V = 5e-4, beta = 1.5e9);
  Tank tank;
  0 drain;
  bond pump -> outlet;
  bond outlet -> line.a;
  bond tank.a -> drain;
"""


def test_orifice_steady_flow():
    model = compile_circuit(FEED + "  Orifice o(A = 2e-5);\n  bond outlet -> o.a;\n  bond o.b -> drain;",
                            "  output p = line.p;\n  output q = o.Q;", 0.5)
    r = model.simulate(rtol=1e-10, atol=1e-16)
    Q, cqA = 5e-4, CQ * 2e-5
    dp = brentq(lambda d: regularised_flow(cqA, d) - Q, 1.0, 1e9, xtol=1e-6)
    assert r["p"][-1] == pytest.approx(dp, rel=1e-7)
    assert r["q"][-1] == pytest.approx(Q, rel=1e-7)
    # the turbulent law (paper eq. 3) differs by the regularisation error, here
    # 2*((1 + (p_tr/dp)^2)^(1/4) - 1) = 1.0e-4 in pressure (dp = 7 bar, p_tr = 0.1 bar)
    assert r["p"][-1] == pytest.approx((Q / cqA) ** 2, rel=1.1e-4)


def test_relief_valve_cracks_and_follows_its_gradient():
    body = FEED + "  ReliefValve relief(p_crack = 2e7, K = 1e-10, w = 2e5);\n  bond outlet -> relief.a;\n  bond relief.b -> drain;"
    model = compile_circuit(body, "  output p = line.p;", 2.0)
    r = model.simulate(rtol=1e-10, atol=1e-16)
    assert r["p"][-1] == pytest.approx(2e7 + 5e-4 / 1e-10 + 2e5 / 2, rel=1e-7)
    # below cracking the volume just fills: its content is V + Q*t; p = 7.5 MPa at t = 0.01 s, half
    # of beta*Q*t/V = 15 MPa without air, since the air took the first 2.5 cm^3 (0.5 % of 0.5 L)
    t_k = 1
    content = (5e-4 + 5e-4 * r.time[t_k]) / 5e-4
    assert r["p"][t_k] == pytest.approx(mixture_pressure(content, 1.5e9), rel=1e-6)


def test_check_valve_blocks_below_cracking_and_opens_above():
    body = """
  parameter ps = 2e5 "Pa";
  Se supply(e = ps);
  CheckValve cv(p_crack = 3e5, p_open = 2e5, A_max = 1e-5);
  0 mid_node;
  Volume mid(V = 1e-4);
  Orifice o(A = 1e-5);
  Tank tank;
  0 drain;
  bond supply -> cv.a;
  bond cv.b -> mid_node;
  bond mid_node -> mid.a;
  bond mid_node -> o.a;
  bond o.b -> drain;
  bond tank.a -> drain;
"""
    model = compile_circuit(body, "  output q = cv.Q;\n  output p = mid.p;", 1.0)
    closed = model.simulate(params={"ps": 2.5e5}, rtol=1e-10, atol=1e-16)
    # p stays at 0 up to the round-off of the chamber law (1e-14 of the absolute pressure)
    assert np.max(np.abs(closed["q"])) == 0.0 and np.max(np.abs(closed["p"])) < 1e-6
    opened = model.simulate(params={"ps": 1e7}, rtol=1e-10, atol=1e-16)
    # fully open check valve and the orifice in series share the drop: p_mid = ps/2 (equal areas)
    assert opened["p"][-1] == pytest.approx(1e7 / 2, rel=1e-4)
    assert opened["q"][-1] == pytest.approx(regularised_flow(CQ * 1e-5, 1e7 / 2), rel=1e-4)


def test_pump_follows_its_pressure_flow_curve():
    body = """
  Pump pump;
  0 outlet;
  Volume line(V = 5e-4);
  Orifice o(A = 1.5e-5);
  Tank tank;
  0 drain;
  bond pump.a -> outlet;
  bond outlet -> line.a;
  bond outlet -> o.a;
  bond o.b -> drain;
  bond tank.a -> drain;
"""
    model = compile_circuit(body, "  output p = line.p;\n  output q = pump.Q;", 1.0)
    r = model.simulate(rtol=1e-10, atol=1e-16)
    curve = lambda p: 1.0e-3 + (0.9e-3 - 1.0e-3) * p / 2.5e7
    p = brentq(lambda d: regularised_flow(CQ * 1.5e-5, d) - curve(d), 1.0, 2.5e7, xtol=1e-6)
    assert r["p"][-1] == pytest.approx(p, rel=1e-6) and r["q"][-1] == pytest.approx(curve(p), rel=1e-6)


def test_line_pressure_drop_is_laminar():
    body = FEED + "  Line hose(R = 3e8);\n  bond outlet -> hose.a;\n  bond hose.b -> drain;"
    model = compile_circuit(body, "  output p = line.p;", 0.5)
    r = model.simulate(rtol=1e-10, atol=1e-16)
    assert r["p"][-1] == pytest.approx(3e8 * 5e-4, rel=1e-6)


def test_line_inlet_holds_the_oil_of_volume():
    """A Line filled from -0.95 bar through its inlet and drained through its hose to the tank: the
    inlet's pressure is the air-content law of its oil content at every sample (the hand calculation
    of Volume, solved numerically here), its beta_eff the law differentiated by hand, and it settles
    at the laminar drop R*Q."""
    body = """
  parameter Q = 5e-4 "m^3/s";
  Sf pump(f = Q);
  Line hose(V = 5e-4, beta = 1.2e9, p0 = -0.95e5);
  Tank tank;
  0 drain;
  bond pump -> hose.a;
  bond hose.b -> drain;
  bond tank.a -> drain;
"""
    model = compile_circuit(body, "  output p = hose.p;\n  output p_abs = hose.p_abs;\n  output beta_eff = hose.beta_eff;", 1.0)
    r = model.simulate(rtol=1e-11, atol=1e-16)
    p, q = r["p"], r["hose.oil.oil.q"]
    assert p[0] == pytest.approx(-0.95e5, rel=1e-12) and np.min(r["p_abs"]) > P_VAP
    for i in range(0, len(r.time), 20):
        assert p[i] == pytest.approx(mixture_pressure((5e-4 + q[i]) / 5e-4, 1.2e9), abs=1e-6 * 1e5), i
        assert r["beta_eff"][i] == pytest.approx(hand_bulk_modulus(p[i], 1.2e9), rel=1e-9), i
    assert p[-1] == pytest.approx(2e8 * 5e-4, rel=1e-6)          # the default laminar R
    # not the former linear law beta*q/V: at 1 bar gauge the entrained air (0.5 % of 0.5 L at 1 atm)
    # is compressed to half, so the hose holds 1.25 cm^3 more oil than the 0.04 cm^3 of the liquid
    assert q[-1] == pytest.approx(5e-4 * (1 / specific_volume(p[-1], 1.2e9) - 1), rel=1e-6)
    assert q[-1] == pytest.approx(0.005 * 5e-4 * (1 - P_ATM / (P_ATM + 1e5)) + 5e-4 * 1e5 / 1.2e9, rel=0.02)


CYLINDER = """
  parameter pa = 1e7 "Pa";
  parameter pb = 2e6 "Pa";
  parameter F_ext = 0.0 "N";
  Se src_a(e = pa);
  Se src_b(e = pb);
  Orifice oa(A = 1e-5);
  Orifice ob(A = 1e-5);
  Cylinder cyl(stroke = 0.8, x_start = 0.4);
  1 load;
  I mass(m = 500);
  C spring(c = 1/2e6);
  Se push(e = F_ext);
  bond src_a -> oa.a;
  bond oa.b -> cyl.a;
  bond src_b -> ob.a;
  bond ob.b -> cyl.b;
  bond cyl.rod -> load;
  bond load -> mass;
  bond load -> spring;
  bond push -> load;
"""


def test_cylinder_force_balance():
    model = compile_circuit(CYLINDER, "  output x = cyl.x;\n  output F = cyl.F;", 4.0)
    r = model.simulate(rtol=1e-10, atol=1e-14)
    Aa, Ab, k = 7.854e-3, 4.006e-3, 2e6
    F = Aa * 1e7 - Ab * 2e6
    assert r["F"][-1] == pytest.approx(F, rel=1e-6)
    assert r["spring.q"][-1] == pytest.approx(F / k, rel=1e-6)
    assert r["x"][-1] == pytest.approx(0.4 + F / k, rel=1e-6)
    assert r["cyl.pa"][-1] == pytest.approx(1e7, rel=1e-6) and r["cyl.pb"][-1] == pytest.approx(2e6, rel=1e-6)


def test_cylinder_end_stop_contact():
    # no spring force at 0.8 + contact: push the rod with 80 kN against the upper stop.  The piston
    # outruns the orifice that feeds the growing chamber (2e-4 m^2 passes 1.1e-3 m^3/s at 1 bar), so
    # the chamber cavitates until the 3.1 L are refilled (~3 s), then settles at the source's 0 bar.
    circuit = CYLINDER.replace("C spring(c = 1/2e6);", "C spring(c = 1e3);").replace("A = 1e-5", "A = 2e-4")
    model = compile_circuit(circuit, "  output x = cyl.x;", 4.0)
    r = model.simulate(t_end=12, dt=0.1, params={"pa": 0.0, "pb": 0.0, "F_ext": 8e4}, rtol=1e-9, atol=1e-14)
    assert P_VAP < r["cyl.pa_abs"][3] < 0.1e5                     # at t = 0.3 s: a cavity at the floor
    assert r["x"][-1] == pytest.approx(0.8 + 8e4 / 1e8, rel=1e-6)
    assert np.max(r["x"]) < 0.8 + 2 * 8e4 / 1e8        # damped contact, no deep overshoot
    r = model.simulate(t_end=12, dt=0.1, params={"pa": 0.0, "pb": 0.0, "F_ext": -8e4}, rtol=1e-9, atol=1e-14)
    assert r["x"][-1] == pytest.approx(-8e4 / 1e8, rel=1e-6)


def test_main_valve_neutral_bypass_and_full_stroke():
    body = """
  parameter Q = 5e-4 "m^3/s";
  input u = 0.0;
  Sf pump(f = Q);
  0 outlet;
  Volume pump_volume(V = 5e-4);
  MainValve valve(u = u);
  0 a_line;
  0 b_line;
  // the lines' 2e-4 m^3 are in the dead volumes (a Volume on a chamber's node would put one of the
  // two nonlinear C laws in derivative causality; with one law for both they add exactly)
  Cylinder cyl(stroke = 2.0, x_start = 0.2, Va0 = 4e-4, Vb0 = 4e-4);
  1 load;
  I mass(m = 200);
  Tank tank;
  0 drain;
  bond pump -> outlet;
  bond outlet -> pump_volume.a;
  bond outlet -> valve.p;
  bond valve.a -> a_line;
  bond a_line -> cyl.a;
  bond valve.b -> b_line;
  bond b_line -> cyl.b;
  bond valve.c -> drain;
  bond valve.t -> drain;
  bond tank.a -> drain;
  bond cyl.rod -> load;
  bond load -> mass;
"""
    model = compile_circuit(body, "  output p = pump_volume.p;\n  output v = cyl.v;\n  output qc = valve.Q_c;", 1.0)
    neutral = model.simulate(rtol=1e-9, atol=1e-15)
    cqAc = CQ * 3e-4
    p_bypass = brentq(lambda d: regularised_flow(cqAc, d) - 5e-4, 1.0, 1e8)
    assert neutral["p"][-1] == pytest.approx(p_bypass, rel=1e-5)
    assert neutral["qc"][-1] == pytest.approx(5e-4, rel=1e-6) and abs(neutral["v"][-1]) < 1e-9
    # (3 s: at the low pressures of a free mass the air makes the oil column soft and slow to settle)
    full = model.simulate(t_end=3.0, inputs={"u": 1.0}, rtol=1e-9, atol=1e-15)
    # spool fully open, bypass shut: all pump flow drives the piston, v = Q/Aa
    # the pump's 5e-4 m^3/s is counted at atmospheric pressure: in the chamber at pa the mixture
    # (0.5 % air at 1 bar) takes specific_volume(pa) of it
    assert full["v"][-1] == pytest.approx(5e-4 * specific_volume(full["cyl.pa"][-1], 1.5e9) / 7.854e-3, rel=1e-4)
    assert full["valve.x"][-1] == pytest.approx(1 - math.exp(-1.0 / 0.05), rel=1e-6)
    back = model.simulate(inputs={"u": -1.0}, rtol=1e-9, atol=1e-15)
    assert back["v"][-1] == pytest.approx(-5e-4 * specific_volume(back["cyl.pb"][-1], 1.5e9) / 4.006e-3, rel=1e-4)


def test_effective_bulk_modulus_against_a_hand_calculation():
    """A closed 1 L volume filled at a constant rate from -0.95 bar: (V + q) dp/dq, read from the
    simulated pressure, is the effective bulk modulus of the air-content law at every pressure."""
    text = """model Fill
  import hydraulics.*;
  parameter Q = 1e-4 "m^3/s";
  Sf pump(f = Q);
  Volume v(V = 1e-3, beta = 1.5e9, p0 = -0.95e5);
  bond pump -> v.a;
  output p = v.p;
  output p_abs = v.p_abs;
  output beta_eff = v.beta_eff;
  experiment(t_end = 1.5, dt = 1e-4);
end Fill;
"""
    r = bgc.compile(source=text).simulate(rtol=1e-11, atol=1e-16)
    p, q, t = r["p"], r["v.oil.q"], r.time
    assert p[-1] > 1e7 and p[0] == pytest.approx(-0.95e5, rel=1e-12)
    assert np.all(np.diff(p) > 0) and r["p_abs"][0] == pytest.approx(P_ATM - 0.95e5, rel=1e-12)
    # hand calculation (beta = 1.5 GPa, air 0.5 %, p_vap = 1 kPa): at p = 0 the liquid gives
    # 0.995/1.5e9 = 6.63e-10 1/Pa and the air 0.005*100325/100325^2 = 4.98e-8 1/Pa, so
    # beta_eff = 1/(6.63e-10 + 4.98e-8) = 1.98e7 Pa; at 5 bar (6.0 bar abs) 4.84e8 Pa; at 100 bar 1.50e9 Pa;
    # at -0.5 bar (0.51 bar abs) 5.06e6 Pa.
    hand = {-0.5e5: 5.06e6, 0.0: 1.98e7, 5e5: 4.84e8, 1e7: 1.50e9}
    dpdq = np.gradient(p, q)
    for pk, expected in hand.items():
        assert hand_bulk_modulus(pk, 1.5e9) == pytest.approx(expected, rel=5e-3)
        i = int(np.argmin(np.abs(p - pk)))
        measured = (1e-3 + q[i]) * dpdq[i]                  # -v dP/dv with v = V/(V + q)
        assert measured == pytest.approx(hand_bulk_modulus(p[i], 1.5e9), rel=2e-3), pk
        assert r["beta_eff"][i] == pytest.approx(hand_bulk_modulus(p[i], 1.5e9), rel=1e-9), pk
    # the textbook form (Merritt 1967): beta*(1 + a*pa/P)/(1 + a*beta*pa/P^2), a = air/(1 - air),
    # without the vapour pressure: the same law within 2 % at 0 and 5 bar
    a = AIR / (1 - AIR)
    for pk in (0.0, 5e5):
        P = pk + P_ATM
        textbook = 1.5e9 * (1 + a * P_ATM / P) / (1 + a * 1.5e9 * P_ATM / P ** 2)
        assert hand_bulk_modulus(pk, 1.5e9) == pytest.approx(textbook, rel=0.02)


def test_closed_chamber_pulled_open_settles_at_the_floor():
    """The cap side shut, the rod side vented, a 20 kN load pulls the rod out: the cap chamber
    expands to the end stop and its pressure settles just above p_vap instead of going negative."""
    text = """model Pull
  import hydraulics.*;
  parameter F = 2e4 "N";
  Sf shut(f = 0);
  Tank tank;
  Orifice vent(A = 1e-4);
  Cylinder cyl(stroke = 0.8, x_start = 0.4);
  1 load;
  I mass(m = 500);
  Se pull(e = F);
  bond shut -> cyl.a;
  bond tank.a -> vent.a;
  bond vent.b -> cyl.b;
  bond cyl.rod -> load;
  bond load -> mass;
  bond pull -> load;
  output x = cyl.x;
  output pa_abs = cyl.pa_abs;
  experiment(t_end = 2, dt = 0.001);
end Pull;
"""
    r = bgc.compile(source=text).simulate(rtol=1e-10, atol=1e-14)
    Aa, Va0, k_stop = 7.854e-3, 2e-4, 1e8
    assert np.min(r["pa_abs"]) > P_VAP                          # never below the floor
    assert r["x"][-1] > 0.8                                      # pulled to the end stop
    # the content stays what filled the chamber at x = 0.4 and 0 bar; at rest on the stop the load
    # balances the stop and the (almost vacuum) cap side: F + Aa*p_a = k_stop*(x - 0.8)
    content = Va0 + Aa * 0.4
    x = 0.8
    for _ in range(5):
        pa = mixture_pressure(content / (Va0 + Aa * x), 1.5e9)
        x = 0.8 + (2e4 + Aa * pa) / k_stop
    assert r["x"][-1] == pytest.approx(x, rel=1e-7)
    assert r["pa_abs"][-1] == pytest.approx(pa + P_ATM, rel=1e-4)
    assert P_VAP < r["pa_abs"][-1] < P_VAP + 1e3                  # 1.5 kPa abs: gas and vapour
