"""Planar mechanics: the manipulator of three pinned links against an independent Lagrangian
derivation (sympy), and a pendulum against its closed-form equation."""
import math
from pathlib import Path

import pytest

import numpy as np
import sympy as sp
from scipy.integrate import solve_ivp

import bgc

from ..conftest import FIXTURES

G = 9.80665
# (m, J, theta0, pivot (px, py), tip (tx, ty)) as in three_links.bg
LINKS = [(868.0, 450.9, 0.8, (-2.0, 0.2), (2.5, -0.1)),
         (357.0, 240.2, -0.6, (-1.2, 0.0), (1.0, 0.1)),
         (211.0, 94.9, -1.8, (-0.4, 0.05), (0.5, 0.0))]


def rot(th, v):
    return sp.Matrix([v[0] * sp.cos(th) - v[1] * sp.sin(th), v[0] * sp.sin(th) + v[1] * sp.cos(th)])


def lagrangian_rhs():
    """M(q) q'' = f(q, q') from L = T - V with absolute link angles q."""
    t = sp.Symbol("t")
    q = [sp.Function(f"q{i}")(t) for i in range(3)]
    pivot = sp.Matrix([0, 0])
    T = V = 0
    for (m, J, _, p, tip), qi in zip(LINKS, q):
        cog = pivot - rot(qi, p)
        v = cog.diff(t)
        T += sp.Rational(1, 2) * m * (v.T * v)[0] + sp.Rational(1, 2) * J * qi.diff(t) ** 2
        V += m * G * cog[1]
        pivot = cog + rot(qi, tip)
    L = T - V
    qd = [qi.diff(t) for qi in q]
    qdd = [qi.diff(t, 2) for qi in q]
    eqs = [sp.diff(L.diff(qdi), t) - L.diff(qi) for qi, qdi in zip(q, qd)]
    M, f = sp.linear_eq_to_matrix([sp.expand(e) for e in eqs], qdd)
    x, y = sp.symbols("x0:3"), sp.symbols("y0:3")
    sub = {**{qd[i]: y[i] for i in range(3)}, **{q[i]: x[i] for i in range(3)}}
    Mf = sp.lambdify([x, y], M.subs(sub), "numpy")
    ff = sp.lambdify([x, y], f.subs(sub), "numpy")

    def rhs(_, s):
        th, om = s[:3], s[3:]
        acc = np.linalg.solve(np.array(Mf(th, om), dtype=float), np.array(ff(th, om), dtype=float).ravel())
        return np.concatenate([om, acc])
    return rhs


def test_three_link_manipulator_matches_lagrangian():
    model = bgc.compile(FIXTURES / "three_links.bg")
    r = model.simulate(rtol=1e-10, atol=1e-12)
    y0 = [l[2] for l in LINKS] + [0.0, 0.0, 0.0]
    ref = solve_ivp(lagrangian_rhs(), (0, 1.5), y0, method="Radau", t_eval=r.time, rtol=1e-11, atol=1e-12)
    for i, name in enumerate(("th1", "th2", "th3")):
        swing = np.max(np.abs(ref.y[i] - ref.y[i][0]))
        assert swing > 0.2                       # the links really fall
        assert np.max(np.abs(r[name] - ref.y[i])) < 1e-6 * swing, name
    # one degree of freedom per joint: an angle and an angular momentum per link (+ CoG positions)
    assert [s for s in model.states if s.endswith("rotation.p")] == [
        "boom.body.rotation.p", "arm.body.rotation.p", "bucket.body.rotation.p"]


def test_pendulum_matches_closed_form():
    text = """model Pendulum
  import mechanics.*;
  parameter L = 2.0 "m";
  parameter m = 10.0 "kg";
  1 vx;
  1 vy;
  1 w;
  PlanarBody body(m = m, J = m*L^2/12, theta0 = 0.3);
  LinkPoint pivot(theta = body.theta, ax = -L/2, ay = 0);
  GroundPin ground;
  bond vx -> body.vx;
  bond vy -> body.vy;
  bond body.w -> w;
  bond pivot.vx -> vx;
  bond pivot.vy -> vy;
  bond w -> pivot.w;
  bond ground.x -> pivot.px;
  bond ground.y -> pivot.py;
  output theta = body.theta;
  output Fy = ground.Fy;
  experiment(t_end = 3, dt = 0.01);
end Pendulum;
"""
    model = bgc.compile(source=text)
    assert len([s for s in model.states if s.endswith(".p")]) == 1
    r = model.simulate(rtol=1e-11, atol=1e-13)
    L, m = 2.0, 10.0
    Jp = m * L ** 2 / 12 + m * L ** 2 / 4          # about the pivot

    def rhs(_, s):
        return [s[1], -m * G * L / 2 * math.cos(s[0]) / Jp]

    ref = solve_ivp(rhs, (0, 3), [0.3, 0.0], method="Radau", t_eval=r.time, rtol=1e-12, atol=1e-13)
    assert np.max(np.abs(r["theta"] - ref.y[0])) < 1e-7
    # at release the pivot carries the weight minus the inertial part: Fy = m g (1 - m (L/2)^2 cos^2 / Jp)
    fy0 = m * G * (1 - m * (L / 2) ** 2 * math.cos(0.3) ** 2 / Jp)
    assert abs(r["Fy"][0] - fy0) < 1e-6 * m * G


def test_lever_actuator_turns_force_into_torque():
    """A force on the actuator accelerates a body about the joint with torque r(phi)*F."""
    text = """model LeverTest
  import mechanics.*;
  parameter F = 1000.0 "N";
  Se push(e = F);
  1 w(x0 = 0.2);
  I body(m = 10.0);
  LeverActuator act(phi = w.x, a = 1.0, b = 0.5, phi0 = 1.0);
  Frame frame;
  bond push -> act.rod;
  bond w -> act.child;
  bond act.parent -> frame.a;
  bond w -> body;
  output r = act.r;
  output L = act.L;
  output reaction = frame.torque;
end LeverTest;
"""
    r = bgc.compile(source=text).simulate(t_end=1e-3, dt=1e-3, rtol=1e-12, atol=1e-14)
    a, b, psi = 1.0, 0.5, 1.2
    L = math.sqrt(a * a + b * b - 2 * a * b * math.cos(psi))
    arm = a * b * math.sin(psi) / L
    assert r["L"][0] == pytest.approx(L, rel=1e-12) and r["r"][0] == pytest.approx(arm, rel=1e-12)
    # J dw/dt = r F at rest, and the frame takes the reaction -r F
    assert r["body.p"][1] / 1e-3 == pytest.approx(arm * 1000.0, rel=1e-4)
    assert r["reaction"][0] == pytest.approx(-arm * 1000.0, rel=1e-9)


# pins of the PinCylinder test: parent pin A, child pin B, each from the joint in its link's frame
PIN_A, PIN_B = (0.35, -0.85), (1.56, -0.35)


def pin_geometry(phi):
    """Length and moment arm by hand: the triangle joint-A-B with sides |A|, |B| and the angle
    between them phi + angle(B) - angle(A) (law of cosines), r = dL/dphi = |A||B| sin(angle)/L."""
    a, b = math.hypot(*PIN_A), math.hypot(*PIN_B)
    gamma = phi + math.atan2(PIN_B[1], PIN_B[0]) - math.atan2(PIN_A[1], PIN_A[0])
    L = math.sqrt(a * a + b * b - 2 * a * b * math.cos(gamma))
    return L, a * b * math.sin(gamma) / L


def test_pin_cylinder_moment_arm_and_power():
    """A constant cylinder force swings a body about a frame joint: at three joint angles the
    element's length and moment arm are the triangle's; force x extension rate = torque x joint
    rate at every sample, and the extension rate is dL/dt of the length."""
    text = """model PinSwing
  import mechanics.*;
  parameter F = 2e4 "N";
  Se push(e = F);
  1 w(x0 = 0.2);
  I body(m = 400.0);
  Se weight(e = -300.0*g*1.2*cos(w.x));
  PinCylinder cyl(phi = w.x, ax = 0.35, ay = -0.85, bx = 1.56, by = -0.35, L_min = 1.2);
  Frame frame;
  bond push -> cyl.rod;
  bond w -> cyl.child;
  bond cyl.parent -> frame.a;
  bond w -> body;
  bond weight -> w;
  output L = cyl.L;
  output r = cyl.r;
  output x = cyl.x;
  output v = cyl.v;
  output Fc = cyl.F;
  output tau = cyl.torque_child;
  output omega = cyl.omega;
  output reaction = frame.torque;
  experiment(t_end = 1.0, dt = 0.001);
end PinSwing;
"""
    model = bgc.compile(source=text)
    for phi in (-0.3, 0.2, 0.9):
        r = model.simulate(t_end=1e-3, dt=1e-3, x0={"w.x": phi}, rtol=1e-12, atol=1e-14)
        L, arm = pin_geometry(phi)
        assert r["L"][0] == pytest.approx(L, rel=1e-12) and r["r"][0] == pytest.approx(arm, rel=1e-12)
        assert r["x"][0] == pytest.approx(L - 1.2, rel=1e-12)
        assert r["tau"][0] == pytest.approx(arm * 2e4, rel=1e-12)            # torque r*F on the child
        assert r["reaction"][0] == pytest.approx(-arm * 2e4, rel=1e-9)        # and -r*F on the frame
    r = model.simulate(rtol=1e-11, atol=1e-13)
    assert np.ptp(r["w.x"]) > 0.3                                             # it really swings
    power_in, power_out = r["Fc"] * r["v"], r["tau"] * r["omega"]
    assert np.max(np.abs(power_in - power_out)) <= 1e-9 * np.max(np.abs(power_in))
    dLdt = np.gradient(r["L"], r.time)
    assert np.max(np.abs(dLdt[1:-1] - r["v"][1:-1])) < 1e-4 * np.max(np.abs(r["v"]))


# the rigid four-bar of four_bar.bg: ground pins A = (0, 0) and D at 1.1 m, 0.9 rad; bars (m, l)
FOUR_BAR = {"crank": (2.0, 0.4), "coupler": (5.0, 1.2), "rocker": (4.0, 1.0)}
GROUND_D = 1.1 * np.array([math.cos(0.9), math.sin(0.9)])


def four_bar_lagrangian():
    """One degree of freedom, the crank angle q: the coupler and rocker angles from the closed-form
    position solution (the pin C where the circles about B and D meet, the branch of the start
    pose), the kinetic energy (1/2) M(q) q'^2 and the potential V(q) of the three uniform bars, and
    Lagrange's equation M q'' + M'(q) q'^2 / 2 + V'(q) = 0.  Returns (rhs, angles(q))."""
    q = sp.Symbol("q")
    (m1, l1), (m2, l2), (m3, l3) = FOUR_BAR.values()
    B = sp.Matrix([l1 * sp.cos(q), l1 * sp.sin(q)])
    D = sp.Matrix(GROUND_D.tolist())
    BD = D - B
    L = sp.sqrt(BD.dot(BD))
    a = (L ** 2 + l2 ** 2 - l3 ** 2) / (2 * L)
    h = sp.sqrt(l2 ** 2 - a ** 2)
    u = BD / L
    C = B + a * u + h * sp.Matrix([-u[1], u[0]])
    th2, th3 = sp.atan2(C[1] - B[1], C[0] - B[0]), sp.atan2(C[1] - D[1], C[0] - D[0])
    bodies = [(m1, l1, B / 2, q), (m2, l2, (B + C) / 2, th2), (m3, l3, (C + D) / 2, th3)]
    M = sum(m * (P.diff(q).dot(P.diff(q))) + m * l ** 2 / 12 * th.diff(q) ** 2 for m, l, P, th in bodies)
    V = sum(m * G * P[1] for m, _, P, _ in bodies)
    Mf, dMf, dVf = (sp.lambdify(q, e, "math", cse=True) for e in (M, M.diff(q), V.diff(q)))
    angles = sp.lambdify(q, [th2, th3], "math")

    def rhs(_, s):
        return [s[1], -(0.5 * dMf(s[0]) * s[1] ** 2 + dVf(s[0])) / Mf(s[0])]
    return rhs, angles


def four_bar_energy(r):
    """Kinetic and potential energy of the three bars from the simulated angles and CoG velocities."""
    th = {n: r[f"{n}.theta"] for n in FOUR_BAR}
    B = FOUR_BAR["crank"][1] * np.array([np.cos(th["crank"]), np.sin(th["crank"])])
    C = GROUND_D[:, None] + FOUR_BAR["rocker"][1] * np.array([np.cos(th["rocker"]), np.sin(th["rocker"])])
    cog = {"crank": B / 2, "coupler": (B + C) / 2, "rocker": (C + GROUND_D[:, None]) / 2}
    energy = 0.0
    for n, (m, l) in FOUR_BAR.items():
        energy = energy + 0.5 * m * (r[f"{n}.vx_cog"] ** 2 + r[f"{n}.vy_cog"] ** 2) \
            + 0.5 * m * l ** 2 / 12 * r[f"{n}.omega"] ** 2 + m * G * cog[n][1]
    return energy, B, C


def test_rigid_four_bar_by_elimination_matches_the_lagrangian():
    """The closed loop with the library's joints: one rotation keeps integral causality and the eight
    other inertias are eliminated (a mass matrix solved in C, with the velocity-product terms of the
    angle-modulated MTFs).  Spun at 12 rad/s the crank turns round six times, the coupler passes the
    vertical and the rocker the horizontal (moduli of their MTFs pass through zero): the angles match
    the closed-form Lagrangian, energy is conserved and the loop stays closed to the tolerance."""
    model = bgc.compile(Path(__file__).parent / "four_bar.bg", sensitivities=False)
    assert [s for s in model.states if s.endswith(".p")] == ["crank.body.rotation.p"]
    assert "8 in derivative causality" in model.report
    J1 = FOUR_BAR["crank"][0] * FOUR_BAR["crank"][1] ** 2 / 12
    r = model.simulate(rtol=1e-10, atol=1e-12, x0={"crank.body.rotation.p": 12.0 * J1})
    rhs, angles = four_bar_lagrangian()
    ref = solve_ivp(rhs, (0, 3), [1.2, 12.0], method="DOP853", t_eval=r.time, rtol=1e-12, atol=1e-12)
    assert np.ptp(r["th1"]) > 6 * 2 * math.pi                          # it really turns round
    assert r["th2"].min() < math.pi / 2 < r["th2"].max() and r["th3"].min() < math.pi < r["th3"].max()
    # rad, over 40 rad of travel: CVODE's phase error at rtol 1e-10 (2.6e-6 measured)
    assert np.max(np.abs(r["th1"] - ref.y[0])) < 1e-5
    ref_angles = np.array([angles(q) for q in ref.y[0]]).T
    for got, want in zip((r["th2"], r["th3"]), ref_angles):
        assert np.max(np.abs(np.angle(np.exp(1j * (got - want))))) < 1e-5
    energy, B, C = four_bar_energy(r)
    coupler = FOUR_BAR["coupler"][1] * np.array([np.cos(r["th2"]), np.sin(r["th2"])])
    assert np.max(np.abs(B + coupler - C)) < 1e-7                      # loop closure (m): drift only
    assert np.max(np.abs(energy - energy[0])) < 1e-6 * energy[0]       # no damping: conserved
