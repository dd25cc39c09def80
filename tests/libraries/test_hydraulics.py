"""The hydraulics library against hand calculations."""
import math

import numpy as np
import pytest
from scipy.optimize import brentq

import bgc

CQ = 0.62 * math.sqrt(2 / 860.0)     # Cd*sqrt(2/rho), the library default
P_TR = 1e4


def regularised_flow(cqA, dp):
    return cqA * dp / (dp * dp + P_TR * P_TR) ** 0.25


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
    # below cracking the volume just fills: p = beta/V * Q * t
    t_k = 1
    assert r["p"][t_k] == pytest.approx(1.5e9 / 5e-4 * 5e-4 * r.time[t_k], rel=1e-6)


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
    assert np.max(np.abs(closed["q"])) == 0.0 and np.max(np.abs(closed["p"])) == 0.0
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
    # no spring force at 0.8 + contact: push the rod with 80 kN against the upper stop
    model = compile_circuit(CYLINDER.replace("C spring(c = 1/2e6);", "C spring(c = 1e3);"),
                            "  output x = cyl.x;", 4.0)
    r = model.simulate(params={"pa": 0.0, "pb": 0.0, "F_ext": 8e4}, rtol=1e-10, atol=1e-14)
    assert r["x"][-1] == pytest.approx(0.8 + 8e4 / 1e8, rel=1e-6)
    assert np.max(r["x"]) < 0.8 + 2 * 8e4 / 1e8        # damped contact, no deep overshoot
    r = model.simulate(params={"pa": 0.0, "pb": 0.0, "F_ext": -8e4}, rtol=1e-10, atol=1e-14)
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
  Volume va(V = 2e-4);
  Volume vb(V = 2e-4);
  Cylinder cyl(stroke = 2.0, x_start = 0.2);
  1 load;
  I mass(m = 200);
  Tank tank;
  0 drain;
  bond pump -> outlet;
  bond outlet -> pump_volume.a;
  bond outlet -> valve.p;
  bond valve.a -> a_line;
  bond a_line -> va.a;
  bond a_line -> cyl.a;
  bond valve.b -> b_line;
  bond b_line -> vb.a;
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
    full = model.simulate(inputs={"u": 1.0}, rtol=1e-9, atol=1e-15)
    # spool fully open, bypass shut: all pump flow drives the piston, v = Q/Aa
    assert full["v"][-1] == pytest.approx(5e-4 / 7.854e-3, rel=1e-3)
    assert full["valve.x"][-1] == pytest.approx(1 - math.exp(-1.0 / 0.05), rel=1e-6)
    back = model.simulate(inputs={"u": -1.0}, rtol=1e-9, atol=1e-15)
    assert back["v"][-1] == pytest.approx(-5e-4 / 4.006e-3, rel=1e-3)
