"""mechanics3d (libraries/mechanics3d/) against derivations written here with numpy/scipy, not bgc:
a torque-free asymmetric body (Euler's equations), a spherical pendulum and a spatial four-bar
(a closed loop: Newton-Euler with Lagrange multipliers), a bead on a rotating rod (Lagrange), a strut holding a
hinged bar (statics), two welded bodies (one body of the parallel-axis inertia) and a box on four
tyres (static deflection, bounce frequency, lever-rule wheel loads, no pull when a wheel lifts).

The joints are stiff spring-dampers (penalty method, README of the library): every test that closes
a joint asserts the joint's constraint error (`gap`, `tilt`) over the whole run.  The frames are
vector ports of 3, wired with one bond per vector; the last tests check that wiring."""
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import bgc
from bgc.diagnostics import BgcErrors
from bgc.pipeline import run

G = 9.80665
FIX = Path(__file__).resolve().parent / "mechanics3d_fixtures"


# --- independent rigid-body kinematics (numpy) -------------------------------------------------

def skew(a):
    return np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])


def rotm(q):
    """Rotation matrix body -> world of a quaternion (w, x, y, z), normalised first."""
    w, x, y, z = np.asarray(q) / np.linalg.norm(q)
    return np.array([[w*w + x*x - y*y - z*z, 2*(x*y - w*z), 2*(x*z + w*y)],
                     [2*(x*y + w*z), w*w - x*x + y*y - z*z, 2*(y*z - w*x)],
                     [2*(x*z - w*y), 2*(y*z + w*x), w*w - x*x - y*y + z*z]])


def qdot(q, w):
    """dq/dt = 1/2 q (x) (0, w) with w in the body frame."""
    qw, qx, qy, qz = q
    return 0.5 * np.array([-qx*w[0] - qy*w[1] - qz*w[2], qw*w[0] + qy*w[2] - qz*w[1],
                           qw*w[1] + qz*w[0] - qx*w[2], qw*w[2] + qx*w[1] - qy*w[0]])


def euler_rhs(J):
    """Torque-free Euler equations J w' = -w x J w with the quaternion: state (q, w)."""
    def rhs(_, s):
        q, w = s[:4], s[4:]
        return np.concatenate([qdot(q, w), np.linalg.solve(J, -np.cross(w, J @ w))])
    return rhs


# --- 1. torque-free asymmetric body ------------------------------------------------------------



def test_torque_free_asymmetric_body_conserves_energy_momentum_and_flips():
    """Spin about the intermediate axis (Jy) with a tiny perturbation: the body flips over (the
    tennis-racket effect) while the energy and the world angular momentum stay constant."""
    r = bgc.compile(FIX / "free_body.bg").simulate(rtol=1e-10, atol=1e-12)
    J = np.diag([1.0, 2.0, 3.0])
    w0 = np.array([0.01, 3.0, 0.01])
    ke0, h0 = 0.5 * w0 @ J @ w0, J @ w0
    assert np.max(np.abs(r["b.KE"] - ke0)) < 1e-7 * ke0
    for i, c in enumerate("xyz"):
        assert np.max(np.abs(r[f"b.H{c}"] - h0[i])) < 1e-7 * np.linalg.norm(h0), c
    # the flip: w_y goes from +3 to about -3 and back
    assert r["b.wby"].min() < -2.9 and r["b.wby"][0] == pytest.approx(3.0)
    flips = np.sum(np.diff(np.sign(r["b.wby"])) != 0)
    assert flips >= 2
    # |q|^2 is held at 1 by the normalisation term (R is a quadratic form of q)
    assert np.max(np.abs(r["b.qsq"] - 1)) < 1e-8
    # against Euler's equations integrated here, up to the first flip and a bit beyond
    ref = solve_ivp(euler_rhs(J), (0, 20), np.concatenate([[1, 0, 0, 0], w0]), t_eval=r.time,
                    method="DOP853", rtol=1e-12, atol=1e-13)
    upto = r.time <= 8.0
    assert np.sum(np.diff(np.sign(ref.y[5][upto])) != 0) >= 1      # the reference flips in that window too
    for i, c in enumerate("xyz"):
        assert np.max(np.abs(r[f"b.wb{c}"][upto] - ref.y[4 + i][upto])) < 1e-4, c
    # the free fall is compensated by the applied force m g: the CoG stays put
    assert np.max(np.abs(r["b.z"] - 10.0)) < 1e-9


# --- 2. spherical pendulum (a rigid body on a ball joint) --------------------------------------

PENDULUM = """model SphericalPendulum
  import mechanics3d.*;
  RigidBody b(m = 2.0, Jx = 0.02, Jy = 0.03, Jz = 0.04, x0 = 0.6, z0 = -0.8, vy0 = 1.5,
              wx0 = 1.2, wz0 = 0.9);
  1 hv[3]; 1 hw[3];
  bond hv -> b.v;
  bond hw -> b.w;
  LinkPoint p(rx = -0.6, rz = 0.8, qw = b.qw, qx = b.qx, qy = b.qy, qz = b.qz, x = b.x, y = b.y, z = b.z);
  bond p.v -> hv;
  bond p.w -> hw;
  SphericalJoint j;
  Ground w;
  bond j.a -> w.p;
  bond j.aw -> w.pw;
  bond j.b -> p.p;
  bond j.bw -> p.pw;
  output E = b.KE + b.PE "J";
  experiment(t_end = 3, dt = 0.01);
end SphericalPendulum;
"""


@pytest.mark.slow
def test_spherical_pendulum_matches_rigid_body_about_a_fixed_point():
    """A body on a ball joint at the origin, swinging and spinning in 3D, against Euler's equations
    about the pivot (inertia moved there by the parallel-axis theorem) with the weight's torque."""
    r = bgc.compile(source=PENDULUM).simulate(rtol=1e-9, atol=1e-11)
    m, rc = 2.0, np.array([0.6, 0.0, -0.8])        # CoG from the pivot, body frame (= world at t = 0)
    Jp = np.diag([0.02, 0.03, 0.04]) + m * (rc @ rc * np.eye(3) - np.outer(rc, rc))

    def rhs(_, s):
        q, w = s[:4], s[4:]
        tau = np.cross(rc, rotm(q).T @ np.array([0, 0, -m * G]))
        return np.concatenate([qdot(q, w), np.linalg.solve(Jp, tau - np.cross(w, Jp @ w))])

    w0 = np.array([1.2, 0.0, 0.9])                 # w0 x rc = (0, 1.5, 0): the CoG's start velocity
    assert np.allclose(np.cross(w0, rc), [0, 1.5, 0])
    ref = solve_ivp(rhs, (0, 3), np.concatenate([[1, 0, 0, 0], w0]), t_eval=r.time, method="DOP853",
                    rtol=1e-11, atol=1e-12)
    cog = np.array([rotm(ref.y[:4, i]) @ rc for i in range(len(r.time))])
    swing = np.ptp(cog, axis=0)
    assert swing[0] > 1.0 and swing[1] > 0.9       # it really swings in 3D
    for i, c in enumerate("xyz"):
        assert np.max(np.abs(r[f"b.{c}"] - cog[:, i])) < 1e-5, c
    assert np.max(r["j.gap"]) < 1e-7                # the ball joint's constraint error (1e9 N/m)
    assert np.ptp(r["E"]) < 1e-5 * abs(r["E"][0])  # the joint damping takes (almost) nothing


# --- 3. a spatial four-bar: a closed loop of revolute and spherical joints ----------------------

def newton_euler_reference(bodies, points, axes, y0, t_eval):
    """Newton-Euler of rigid bodies with the joints' constraint forces as Lagrange multipliers
    (index-1 form, Baumgarte-stabilised): M du/dt = f + G^T lambda, G du/dt = -(dG/dt) u - feedback.
    bodies: [(m, J)]; points: [(i, s_i, j, s_j)]: point s_i of body i on point s_j of body j, or on
    the world point s_j when j is None; axes: [(i, n_i, e)]: body i's axis n_i stays normal to the
    world vector e (two of them make a hinge to the ground).  State per body: CoG, quaternion,
    world velocity, body angular velocity."""
    nb = len(bodies)
    a, b = 400.0, 40.0

    def rhs(_, y):
        c = [y[13*i:13*i + 3] for i in range(nb)]
        q = [y[13*i + 3:13*i + 7] for i in range(nb)]
        v = [y[13*i + 7:13*i + 10] for i in range(nb)]
        w = [y[13*i + 10:13*i + 13] for i in range(nb)]
        R = [rotm(qi) for qi in q]
        rows, bias = [], []
        for i, si, j, sj in points:
            Gm = np.zeros((3, 6 * nb))
            Gm[:, 6*i:6*i + 3], Gm[:, 6*i + 3:6*i + 6] = np.eye(3), -R[i] @ skew(si)
            pos = c[i] + R[i] @ si
            vel = v[i] + R[i] @ np.cross(w[i], si)
            acc = R[i] @ np.cross(w[i], np.cross(w[i], si))
            if j is None:
                pos = pos - np.asarray(sj)
            else:
                Gm[:, 6*j:6*j + 3], Gm[:, 6*j + 3:6*j + 6] = -np.eye(3), R[j] @ skew(sj)
                pos = pos - c[j] - R[j] @ sj
                vel = vel - v[j] - R[j] @ np.cross(w[j], sj)
                acc = acc - R[j] @ np.cross(w[j], np.cross(w[j], sj))
            rows.append(Gm)
            bias.append(-acc - a * pos - b * vel)
        for i, n, e in axes:
            Gm = np.zeros((1, 6 * nb))
            Gm[0, 6*i + 3:6*i + 6] = -e @ R[i] @ skew(n)
            rows.append(Gm)
            bias.append([-e @ R[i] @ np.cross(w[i], np.cross(w[i], n)) - a * (e @ R[i] @ n)
                         - b * (Gm[0, 6*i + 3:6*i + 6] @ w[i])])
        Gm, bias = np.vstack(rows), np.concatenate(bias)
        M, f = np.zeros((6 * nb, 6 * nb)), np.zeros(6 * nb)
        for i, (m, J) in enumerate(bodies):
            M[6*i:6*i + 3, 6*i:6*i + 3], M[6*i + 3:6*i + 6, 6*i + 3:6*i + 6] = m * np.eye(3), J
            f[6*i:6*i + 3] = [0, 0, -m * G]
            f[6*i + 3:6*i + 6] = -np.cross(w[i], J @ w[i])
        nc = len(bias)
        K = np.block([[M, -Gm.T], [Gm, np.zeros((nc, nc))]])
        acc = np.linalg.solve(K, np.concatenate([f, bias]))[:6 * nb]
        out = np.zeros(13 * nb)
        for i in range(nb):
            out[13*i:13*i + 3], out[13*i + 3:13*i + 7] = v[i], qdot(q[i], w[i])
            out[13*i + 7:13*i + 13] = acc[6*i:6*i + 6]
        return out

    return solve_ivp(rhs, (t_eval[0], t_eval[-1]), y0, t_eval=t_eval, method="DOP853", rtol=1e-11, atol=1e-12)


def start_state(*bodies):
    """[(cog, v, w_body)] at the identity orientation -> the reference's state vector."""
    return np.concatenate([np.concatenate([c, [1, 0, 0, 0], v, w]) for c, v, w in bodies])


def hinge_normals(n):
    """Two unit vectors normal to the axis n (the bgc joint's construction; any pair would do)."""
    n = np.asarray(n, float) / np.linalg.norm(n)
    h = np.array([1.0, 0, 0]) if abs(n[0]) <= 0.8 else np.array([0, 1.0, 0])
    e1 = h - (h @ n) * n
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(n, e1)


@pytest.mark.slow
def test_spatial_four_bar_closed_loop_matches_newton_euler():
    """RSSR: crank on a vertical hinge at the origin, rocker on a hinge at (1, 0, 0) about the tilted
    axis (0.3, 1, 0.2), coupler on two ball joints: one closed loop, swung by gravity."""
    r = bgc.compile(FIX / "four_bar.bg").simulate()
    bodies = [(2.0, np.diag([0.002, 0.02, 0.02])), (1.5, 0.09 * np.eye(3)), (3.0, np.diag([0.07, 0.07, 0.003]))]
    n_r = np.array([0.3, 1.0, 0.2]) / np.linalg.norm([0.3, 1.0, 0.2])
    points = [(0, np.array([-0.15, 0, 0]), None, [0, 0, 0]),
              (0, np.array([0.15, 0, 0]), 1, np.array([-0.35, 0, -0.25])),
              (1, np.array([0.35, 0, 0.25]), 2, np.array([0, 0, 0.25])),
              (2, np.array([0, 0, -0.25]), None, [1.0, 0, 0])]
    axes = [(0, np.array([0, 0, 1.0]), np.array([1.0, 0, 0])), (0, np.array([0, 0, 1.0]), np.array([0, 1.0, 0])),
            *[(2, n_r, e) for e in hinge_normals(n_r)]]
    d = np.array([0.7, 0, 0.5])                        # coupler: crank tip -> rocker tip
    w_c = np.cross(d, [0, -0.9, 0]) / (d @ d)          # its start rate: rocker tip at rest, no spin
    y0 = start_state(([0.15, 0, 0], [0, 0.45, 0], [0, 0, 3.0]), ([0.65, 0, 0.25], [0, 0.45, 0], w_c),
                     ([1.0, 0, 0.25], [0, 0, 0], [0, 0, 0]))
    ref = newton_euler_reference(bodies, points, axes, y0, r.time)
    assert np.ptp(r["crank_angle"]) > 4.0              # the crank swings through most of a turn
    assert np.ptp(r["rocker_angle"]) > 2.5             # and the rocker through 3 rad
    def error(res):
        return max(np.max(np.abs(res[f"{body}.{c}"] - ref.y[13 * i + k]))
                   for i, body in enumerate(("crank", "coupler", "rocker")) for k, c in enumerate("xyz"))

    # the penalty joints' compliance (gaps ~6e-7 m) shifts the motion by ~1.5e-5 m over the 2 s...
    err = error(r)
    assert err < 3e-5
    # ...and ten times stiffer joints bring it ten times closer to the rigid mechanism: convergence
    stiff = {f"{j}.{k}": 1e10 for j in ("crank_hinge", "rocker_hinge", "ball_a", "ball_b") for k in ("k_t", "k_r")
             if not (j.startswith("ball") and k == "k_r")}
    stiff.update({name[:-3] + "c" + name[-2:]: 1e6 * np.sqrt(10) for name in stiff})   # .k_t -> .c_t
    r10 = bgc.compile(FIX / "four_bar.bg").simulate(params=stiff, rtol=1e-10, atol=1e-12)
    assert error(r10) < 0.1 * err and np.max(r10["loop_gap"]) < 0.11 * np.max(r["loop_gap"])
    # the loop's closure: every joint's gap and hinge misalignment over the whole run
    assert np.max(r["loop_gap"]) < 1e-6 and np.max(r["loop_tilt"]) < 5e-7
    # the total energy (bodies and the joints' springs): the joints' dampers take a little of it
    # (measured 6e-6 of it in the violent swing) and never give any back (beyond the tolerance)
    assert np.ptp(r["E"]) < 2e-5 * abs(r["E"][0]) and np.max(np.diff(r["E"])) < 2e-6


# --- 4. bead on a rotating rod: driven revolute + prismatic on a moving parent, both 1D ports ----

@pytest.mark.slow
def test_bead_on_rotating_rod_matches_lagrange():
    """L = 1/2 (J0 + m s^2) phi'^2 + 1/2 m s'^2, generalised forces F on s, T on phi:
    m s'' = m s phi'^2 + F,  d/dt[(J0 + m s^2) phi'] = T, J0 = Jz(rod) + Jz(bead)."""
    r = bgc.compile(FIX / "bead_on_rod.bg").simulate()
    m, J0, F, T = 1.0, 1.0 + 0.001, 0.5, 0.3

    def rhs(_, y):
        s, sd, phi, L = y
        phid = L / (J0 + m * s * s)
        return [sd, s * phid ** 2 + F / m, phid, T]

    ref = solve_ivp(rhs, (0, 1.5), [0.3, 0.0, 0.0, (J0 + m * 0.09) * 2.0], t_eval=r.time,
                    method="DOP853", rtol=1e-12, atol=1e-13)
    assert ref.y[0][-1] > 1.0                              # the bead slides out far
    assert np.max(np.abs(r["s"] - ref.y[0])) < 1e-5
    assert np.max(np.abs(r["radius"] - ref.y[0])) < 1e-5  # s is the radius: the slide follows the rod
    assert np.max(np.abs(r["phi"] - ref.y[2])) < 1e-5
    for k in ("slider_gap", "hub_gap"):
        assert np.max(r[k]) < 1e-7, k
    for k in ("slider_tilt", "hub_tilt"):
        assert np.max(r[k]) < 1e-7, k


# --- 5. strut holding a hinged bar ---------------------------------------------------------------

@pytest.mark.slow
def test_strut_holds_and_turns_a_hinged_bar():
    """Bar (10 kg, CoG 1 m from the hinge, J about the hinge 3.4 + 10 = 13.4 kg m^2) with a strut
    from (0, 0, -1) to the bar point (0.5, 0, 0): the strut's moment arm about the hinge is
    0.5 * u_z with u = (0.5, 0, 1)/|(0.5, 0, 1)|."""
    model = bgc.compile(FIX / "strut_bar.bg")
    L = np.hypot(0.5, 1.0)
    arm = 0.5 * 1.0 / L
    hold = 10.0 * G * 1.0 / arm
    still = model.simulate(inputs={"F": hold})
    assert still["L"][0] == pytest.approx(L, rel=1e-9)
    # the joints start unloaded and take the load within a millisecond (their spring-in); after it
    # the bar stays: the angle stays below a microradian and the rate dies away
    assert np.max(np.abs(still["angle"])) < 1e-6 and abs(still["rate"][-1]) < 1e-7
    r = model.simulate(inputs={"F": 300.0})
    alpha = (10.0 * G * 1.0 - 300.0 * arm) / 13.4       # about +y: the weight turns x toward -z
    # angle(t) = 1/2 alpha t^2 at first (the joints' spring-in is below 1e-6 of it)
    assert r["rate"][-1] / r.time[-1] == pytest.approx(alpha, rel=2e-3)
    # the strut point moves at (0, 0, -0.5 w): the strut lengthens at u . v = -0.5 w / L
    assert r["extension_rate"][-1] == pytest.approx(-0.5 * r["rate"][-1] / L, rel=1e-4)
    assert np.max(r["hinge_gap"]) < 1e-6


# --- 6. two welded bodies = one body of the parallel-axis inertia -------------------------------

@pytest.mark.slow
def test_welded_pair_moves_as_one_body():
    r = bgc.compile(FIX / "welded_pair.bg").simulate()
    # combined CoG at the origin; inertia about it by the parallel-axis theorem
    J = np.diag([0.1 + 0.05, 0.2 + 0.05 + 3 * 0.2 ** 2 + 1 * 0.6 ** 2, 0.25 + 0.05 + 3 * 0.2 ** 2 + 0.6 ** 2])
    w0 = np.array([5.0, 0.3, 0.2])
    ref = solve_ivp(euler_rhs(J), (0, 2), np.concatenate([[1, 0, 0, 0], w0]), t_eval=r.time,
                    method="DOP853", rtol=1e-12, atol=1e-13)
    for i, c in enumerate("xyz"):
        assert np.max(np.abs(r[f"w{c}"] - ref.y[4 + i])) < 1e-5, c
    assert np.max(np.abs(r["lwx"] - r["wx"])) < 1e-5
    assert np.ptp(ref.y[5]) > 0.3                       # the wobble is there to be followed
    # the pair's CoG falls freely: z = -g t^2 / 2, x stays 0
    assert np.max(np.abs(r["cog_z"] + 0.5 * G * r.time ** 2)) < 1e-8
    assert np.max(np.abs(r["cog_x"])) < 1e-8
    assert np.max(r["gap"]) < 1e-8 and np.max(r["tilt"]) < 1e-8


# --- 7. a box on four tyres ----------------------------------------------------------------------

@pytest.mark.slow
def test_box_on_four_tyres_static_deflection_bounce_and_loads():
    model = bgc.compile(FIX / "four_tyres.bg")
    m, k, c = 2000.0, 600e3, 1e3
    ds = m * G / (4 * k)                               # static deflection of each tyre
    sym = {"a_f": 1.4, "a_r": 1.4, "z_start": -(ds + 0.003)}
    # bounce: released 3 mm below equilibrium, it oscillates at the damped natural frequency
    r = model.simulate(t_end=2, dt=0.0005, params=sym)
    wn = np.sqrt(4 * k / m)
    zeta = 4 * c / (2 * np.sqrt(4 * k * m))
    period = 2 * np.pi / (wn * np.sqrt(1 - zeta ** 2))
    d = r["z"] - (0.5 - ds)
    i = np.where(np.sign(d[1:]) != np.sign(d[:-1]))[0]
    crossings = r.time[i] - d[i] * (r.time[i + 1] - r.time[i]) / (d[i + 1] - d[i])
    assert len(crossings) >= 8
    assert 2 * np.mean(np.diff(crossings[:8])) == pytest.approx(period, rel=1e-4)
    assert np.max(np.abs(r["pitch"])) < 1e-9           # symmetric: pure bounce
    # static: settled (e^-15) deflection and the lever-rule wheel loads with the CoG off centre
    r = model.simulate(t_end=15, dt=0.01, params={"a_f": 1.4, "a_r": 1.4})
    assert r["defl_FL"][-1] == pytest.approx(ds, rel=1e-6)
    r = model.simulate(t_end=15, dt=0.01)              # a_f = 1.2, a_r = 1.6
    W, L, h, a_f, a_r = m * G, 2.8, 0.5, 1.2, 1.6
    # the lever rule in the settled pose: the nose-down pitch theta = (d_front - d_rear)/L moves the
    # CoG forward by h*theta over the footprints (held by their horizontal springs); fixed point
    theta = 0.0
    for _ in range(50):
        front, rear = W * (a_r + h * theta) / L / 2, W * (a_f - h * theta) / L / 2
        theta = (front - rear) / k / L
    assert W * a_r / L / 2 < front < W * a_r / L / 2 * 1.001     # a 3e-4 correction to the plain lever rule
    for name, want in (("FL", front), ("FR", front), ("RL", rear), ("RR", rear)):
        assert r[f"wheel_{name}"][-1] == pytest.approx(want, rel=1e-6), name
    assert r["pitch"][-1] == pytest.approx(theta, rel=1e-4)
    assert sum(r[f"wheel_{n}"][-1] for n in ("FL", "FR", "RL", "RR")) == pytest.approx(W, rel=1e-9)
    # pushed along X at the CoG while parked: the footprints give push / (4 k_h), and the pitch that the
    # push's moment push*h causes against the tyres (4 k a^2, less the weight's m g h once the CoG
    # leans over the footprints) moves the CoG by h*theta more
    push, h, a = 2000.0, 0.5, 1.4
    r = model.simulate(t_end=15, dt=0.01, params={"a_f": a, "a_r": a}, inputs={"push": push})
    theta = push * h / (4 * k * a * a - m * G * h)
    assert r["x"][-1] == pytest.approx(push / (4 * 600e3) + h * theta, rel=1e-5)
    # dropped from 5 cm: the tyres never pull, and carry nothing while in the air
    r = model.simulate(t_end=1.5, dt=0.001, params={"a_f": 1.4, "a_r": 1.4, "z_start": 0.05})
    fz, defl = r["wheel_FL"], r["defl_FL"]
    assert fz.min() >= 0.0 and np.all(fz[defl < 0] == 0.0)
    assert fz.max() > 2 * m * G / 4                    # the landing is hard


# --- 8. lumping rigidly fixed parts (lump.py beside the library) --------------------------------

def _load_lump():
    import importlib.util
    path = Path(__file__).resolve().parents[2] / "libraries" / "mechanics3d" / "lump.py"
    spec = importlib.util.spec_from_file_location("mechanics3d_lump", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


PARTS = [  # a slanted rod of two point-like masses and a plate, world coordinates
    {"m": 2.0, "cog": [0.5, 0.5, 1.0], "J": [0.0, 0.0, 0.0]},
    {"m": 2.0, "cog": [-0.5, -0.5, 1.0], "J": [0.0, 0.0, 0.0]},
    {"m": 1.0, "cog": [0.0, 0.0, 1.0], "J": [[0.1, 0.02, 0.0], [0.02, 0.1, 0.0], [0.0, 0.0, 0.2]]},
]


def test_lump_parallel_axis_and_principal_frame():
    lump = _load_lump()
    res = lump.lump(PARTS, {"tip": [0.5, 0.5, 1.0]})
    assert res["m"] == 5.0 and np.allclose(res["cog"], [0, 0, 1.0])
    # by hand: the two masses at +-d along u = (1, 1, 0)/sqrt(2), d = sqrt(0.5): 2 m d^2 (I - u u^T)
    u = np.array([1.0, 1.0, 0.0]) / np.sqrt(2)
    J = 2 * 2.0 * 0.5 * (np.eye(3) - np.outer(u, u)) + np.array(PARTS[2]["J"])
    assert np.allclose(res["J"], J, atol=1e-12)
    R, Jp = res["R"], res["principal"]
    assert np.allclose(R @ np.diag(Jp) @ R.T, J, atol=1e-12) and np.isclose(np.linalg.det(R), 1.0)
    assert np.allclose(rotm(res["q"]), R, atol=1e-12)
    # principal: about u only the plate (0.1 + 0.02), across u in the plane 2 + (0.1 - 0.02), about z 2 + 0.2
    assert np.allclose(sorted(Jp), [0.12, 2.08, 2.2], atol=1e-12)
    assert np.allclose(res["cog"] + R @ res["offsets"]["tip"], [0.5, 0.5, 1.0], atol=1e-12)


@pytest.mark.slow
def test_lumped_body_in_a_model_keeps_its_world_geometry():
    """The printed RigidBody/LinkPoint lines, compiled: the point sits at its world position and the
    world inertia R diag(J) R^T gives the angular momentum of a spin about world z."""
    lump = _load_lump()
    res = lump.lump(PARTS, {"tip": [0.5, 0.5, 1.0]})
    text = lump.bg_text(res)
    w_world = np.array([0.0, 0.0, 1.5])
    wb = res["R"].T @ w_world                        # the same spin in the principal (body) frame
    text = text.replace(");", f", wx0 = {float(wb[0])!r}, wy0 = {float(wb[1])!r}, wz0 = {float(wb[2])!r});", 1)
    src = f"""model Lumped
  import mechanics3d.*;
  {text.splitlines()[0]}
  1 hv[3]; 1 hw[3];
  bond hv -> body.v;
  bond hw -> body.w;
  {text.splitlines()[1]}
  bond tip.v -> hv;
  bond tip.w -> hw;
  Se f[3](e = [0, 0, 5.0*g]);
  Se tau[3](e = 0);
  bond f -> tip.p;
  bond tau -> tip.pw;
  experiment(t_end = 0.001, dt = 0.001);
end Lumped;
"""
    r = bgc.compile(source=src).simulate(rtol=1e-10, atol=1e-12)
    assert [r[f"tip.{c}"][0] for c in "XYZ"] == pytest.approx([0.5, 0.5, 1.0], abs=1e-9)
    H = res["J"] @ w_world
    assert [r[f"body.H{c}"][0] for c in "xyz"] == pytest.approx(list(H), abs=1e-9)


# --- 9. structure: no transformer is ever driven backwards -------------------------------------

@pytest.mark.parametrize("name", ["four_bar", "bead_on_rod", "strut_bar", "welded_pair", "four_tyres", "cylinder_lift",
                                  "mini_machine", "slide_on_support"])
def test_no_transformer_is_inverted_and_no_storage_is_eliminated(name):
    """Every MTF of the library gets its flow on its input side (a backward MTF would divide by its
    modulus: a rotation entry or an offset, which passes through zero), and the penalty joints leave
    no storage in derivative causality and no algebraic loop."""
    comp = run(FIX / f"{name}.bg", until="equations")
    cg = comp.results["causality"]
    g = cg.graph
    mtfs = [el for el in g.elements.values() if el.kind == "MTF"]
    assert len(mtfs) >= 15
    for el in mtfs:
        first = [b for b in g.bonds_of(el.name) if b.dst == el.name][0]
        assert cg.effort_by[first.id] == el.name, el.name     # the MTF sets the effort there: flow in
    assert cg.derivative == [] and comp.results["equations"].loops == []


# --- 10. the hydraulic port: a hydraulics.Cylinder lifts a load on a PrismaticJoint ---------------

@pytest.mark.slow
def test_cylinder_lifts_a_load_through_the_prismatic_joint():
    from scipy.optimize import brentq
    model = bgc.compile(FIX / "cylinder_lift.bg")
    m, Aa, Ab, b = 500.0, 7.854e-3, 4.006e-3, 5e3       # the Cylinder's default rod side and friction
    hold = model.simulate(params={"lift": 1.0})          # cap pressure = m g / Aa: the load stays
    assert np.max(np.abs(hold["z"] - 1.0)) < 1e-9
    r = model.simulate(params={"lift": 1.2})
    # signs: the load rises, and the cylinder's extension, the joint's slide and the load's height agree
    assert r["z"][-1] - 1.0 > 0.01
    assert np.max(np.abs((r["x"] - 0.5) - (r["s"] - 0.5))) < 1e-12
    assert np.max(np.abs((r["z"] - 1.0) - (r["s"] - 0.5))) < 1e-9
    # steady rise: p_a Aa - p_b Ab - b v = m g; the orifices pass the displaced volumes plus the oil
    # compressed into (released from) the growing (shrinking) chamber at constant pressure, p/beta of it
    cq, A, p_tr, p_s, beta = 0.62 * np.sqrt(2 / 860.0), 2e-5, 1e4, 1.2 * m * G / Aa, 1.5e9

    def flow(dp):
        return cq * A * dp / (dp * dp + p_tr * p_tr) ** 0.25

    def residual(v):
        p_a = brentq(lambda p: flow(p_s - p) - Aa * v * (1 + p / beta), 0, p_s)
        p_b = brentq(lambda p: flow(p) - Ab * v * (1 - p / beta), 0, p_s)
        return p_a * Aa - p_b * Ab - b * v - m * G

    v = brentq(residual, 1e-6, 0.05)
    v_sim = (r["z"][-1] - r["z"][-2]) / (r.time[-1] - r.time[-2])
    assert v_sim == pytest.approx(v, rel=1e-4)
    assert r["force"][-1] == pytest.approx(m * G, rel=1e-6)   # the rod carries the weight at steady speed


# --- 11. an unbound orientation or position is an error, not a silently wrong offset --------------

def test_unbound_link_point_inputs_are_located_errors():
    text = """model Unbound
  import mechanics3d.*;
  Body1 b(r1x = 1.0);
  LinkPoint p(rx = 1, qw = b.qw, qx = b.qx, qy = b.qy, qz = b.qz);
  1 hv[3]; 1 hw[3];
  bond p.v -> hv;
  bond p.w -> hw;
  Se f[3](e = 0);
  Se tau[3](e = 0);
  bond hv -> f;
  bond hw -> tau;
  FreeFrame f1;
  FreeFrame f2;
  bond f1.p -> p.p;
  bond f1.pw -> p.pw;
  bond f2.p -> b.p1;
  bond f2.pw -> b.p1w;
end Unbound;
"""
    with pytest.raises((bgc.BgcError, BgcErrors)) as err:
        run(source=text, until="flatten")
    message = str(err.value)
    assert "input `p.x` is undefined" in message and "bind x = body.x" in message
    assert "p.qw" not in message                      # the bound ones are fine


# --- 12. a small machine: chassis on tyres, boom on a hinge held by a cylinder through a strut ---

@pytest.mark.slow
def test_mini_machine_statics():
    """Wheel loads and holding pressure against statics: the rigid assembly (chassis + boom) on four
    tyres, its settled pitch moving the CoG over the footprints (as in the box test), and the boom's
    moment about its pivot balanced by the strut force Aa * p_cap."""
    m_c, m_b, Aa, k = 3000.0, 800.0, 7.854e-3, 600e3
    pivot, b_pin, a_pin, cog_b = map(np.array, ([-2.0, 0, 2.0], [-0.8, 0, 2.3], [-0.5, 0, 1.0], [0.0, 0, 2.5]))
    u = (b_pin - a_pin) / np.linalg.norm(b_pin - a_pin)
    arm = -np.cross(b_pin - pivot, u)[1]             # strut moment about the pivot per newton (about -y)

    def hold_pressure(theta):                        # the whole geometry turned nose-down by theta
        r = cog_b - pivot
        lever = r[0] * np.cos(theta) + r[2] * np.sin(theta)
        return m_b * G * lever / arm / Aa

    model = bgc.compile(FIX / "mini_machine.bg")
    r = model.simulate(params={"p_hold": hold_pressure(0.0)})
    W = (m_c + m_b) * G
    x_cog = (m_c * -1.2 + m_b * 0.0) / (m_c + m_b)
    h = (m_c * 0.8 + m_b * 2.5) / (m_c + m_b)       # above the contact points
    L, theta = 2.5, 0.0
    for _ in range(50):                              # lever rule, the CoG moved forward by h*theta
        x = x_cog + h * theta
        front, rear = W * (x + L) / L / 2, W * -x / L / 2
        theta = (front - rear) / k / L
    for name, want in (("FL", front), ("FR", front), ("RL", rear), ("RR", rear)):
        assert r[f"wheel_{name}"][-1] == pytest.approx(want, rel=1e-5), name   # measured 1.6e-6
    assert abs(W * (x_cog + L) / L / 2 / front - 1) > 2e-3    # the plain lever rule would be off by 0.23 %
    assert sum(r[f"wheel_{n}"][-1] for n in ("FL", "FR", "RL", "RR")) == pytest.approx(W, rel=1e-6)
    assert r["pitch"][-1] == pytest.approx(theta, rel=1e-4)
    assert r["p_cap"][-1] == pytest.approx(hold_pressure(theta), rel=1e-5)
    assert r["strut_force"][-1] == pytest.approx(Aa * r["p_cap"][-1], rel=1e-6)
    # the boom stays put on the chassis (oil stiffness), the pivot's constraint error stays small
    assert abs(r["boom_angle"][-1]) < 1e-4 and np.max(r["pivot_gap"]) < 2e-5 and np.max(r["pivot_tilt"]) < 1e-6


# --- 13. a slid PrismaticJoint carries its couple: support loads of a base with a slider out ------

SLIDE_AXIS = np.array([0.8, 0.6, 0.0])               # slide_on_support.bg: horizontal, oblique
WELD_O = np.array([0.0, 0.0, 1.0])                   # the weld point on the base
BASE_COG, M_BASE = np.array([0.4, 0.1, 1.2]), 300.0
JOINT_A, SLIDER_OFFSET, M_SLIDER = np.array([0.6, 0.0, 1.0]), np.array([0.3, 0.0, -0.15]), 150.0


def support_loads(s):
    """Statics of the rigid assembly about the weld point O (numpy, not bgc), for slides s (array):
    the weld's force F and torque M on the base balance both weights, the slider's CoG at
    A + s n + c.  F + sum W = 0, M + sum (r - O) x W = 0."""
    s = np.atleast_1d(s)
    W_base, W_slider = np.array([0, 0, -M_BASE * G]), np.array([0, 0, -M_SLIDER * G])
    cog_slider = JOINT_A + s[:, None] * SLIDE_AXIS + SLIDER_OFFSET
    M = -(np.cross(BASE_COG - WELD_O, W_base) + np.cross(cog_slider - WELD_O, W_slider))
    F = -(W_base + W_slider) * np.ones((len(s), 1))
    return F, M


def assert_support_loads(r, s_ref, settled):
    """The simulated weld loads after the joints' spring-in (t >= settled; the joints start unloaded)
    against the statics; the joints' constraint errors over the whole run."""
    F, M = support_loads(s_ref)
    keep = r.time >= settled
    scale = M_SLIDER * G * 1.0                            # the couple of the slider's weight per metre of slide
    for i, c in enumerate("xyz"):
        assert np.max(np.abs(r[f"F{c}"][keep] - F[keep, i])) < 1e-6 * (M_BASE + M_SLIDER) * G, c
        assert np.max(np.abs(r[f"M{c}"][keep] - M[keep, i])) < 5e-6 * scale, c   # measured 9e-7 (compliance)
    assert np.max(r["slide_gap"]) < 1e-5 and np.max(r["slide_tilt"]) < 1e-5
    assert np.max(r["weld_gap"]) < 1e-5 and np.max(r["weld_tilt"]) < 1e-5


@pytest.mark.slow
def test_slid_prismatic_joint_carries_the_couple_to_the_support():
    """A slider 1.2 m out from the joint's point on a welded base: the weld's moment holds the slider's
    weight at its real place (the old joint applied the side force at the base's point: My was short
    by m g s n_x = 1412 N m, Mx by 1059 N m).  Then the slider driven out at 0.5 m/s through the rod
    port (a servo): the support moment follows the moving centre of mass."""
    model = bgc.compile(FIX / "slide_on_support.bg")
    still = model.simulate()
    assert np.max(np.abs(still["s"] - 1.2)) < 1e-6              # the servo holds the slide
    assert_support_loads(still, np.full(len(still.time), 1.2), settled=0.2)
    # the couple is there to be carried: without it Mx and My would be off by these
    assert abs(support_loads(1.2)[1][0, 1] - support_loads(0.0)[1][0, 1]) > 1400
    moving = model.simulate(params={"s0": 0.2, "v": 0.5})
    s_ref = 0.2 + 0.5 * moving.time
    assert np.max(np.abs(moving["s"] - s_ref)) < 1e-6          # the servo tracks the ramp
    # s is where the slider's point really is: the CoG moves along the axis from A + s n
    cog = np.stack([moving["slider_x"], moving["slider_y"], moving["slider_z"]], axis=1)
    assert np.max(np.abs(cog - (JOINT_A + s_ref[:, None] * SLIDE_AXIS + SLIDER_OFFSET))) < 2e-5
    assert_support_loads(moving, s_ref, settled=0.2)
    late = moving.time >= 0.2
    assert np.ptp(moving["My"][late]) > 0.85 * M_SLIDER * G * 0.8   # the moment does follow the slide (0.9 m)


# --- 14. the library's frames are vector ports (multibonds of 3) ---------------------------------

def _pendulum_wiring(bonds: str) -> str:
    """The spherical pendulum above with its joint's two frames wired by `bonds`."""
    start, end = PENDULUM.index("  bond j.a -> w.p;"), PENDULUM.index("  output E")
    return PENDULUM[:start] + bonds + PENDULUM[end:]


def test_one_multibond_per_vector_is_three_component_bonds():
    """`bond j.a -> w.p;` (one bond of 3) flattens to exactly the graph of the three component bonds
    `bond j.a[k] -> w.p[k];`: the same elements and the same scalar bonds between them, the
    multibond's components marked as one group."""
    per_component = "".join(f"  bond j.{p}[{k}] -> {q}[{k}];\n" for p, q in
                            (("a", "w.p"), ("aw", "w.pw"), ("b", "p.p"), ("bw", "p.pw")) for k in range(3))
    vector = run(source=PENDULUM, until="flatten")["flatten"]
    scalar = run(source=_pendulum_wiring(per_component), until="flatten")["flatten"]
    assert set(vector.elements) == set(scalar.elements)
    assert sorted((b.src, b.dst) for b in vector.bonds) == sorted((b.src, b.dst) for b in scalar.bonds)
    groups = {b.group for b in vector.bonds if b.group}
    frames = {"j.a -> w.p", "j.aw -> w.pw", "j.b -> p.p", "j.bw -> p.pw"}
    hubs = {"hv -> b.v", "hw -> b.w", "p.v -> hv", "p.w -> hw"}
    assert frames | hubs <= groups
    assert frames.isdisjoint({b.group for b in scalar.bonds})
    for g in frames | hubs:        # components 0, 1, 2 along world X, Y, Z
        assert sorted(b.component for b in vector.bonds if b.group == g) == [0, 1, 2], g


def test_a_scalar_bonded_to_a_frame_is_a_located_error_naming_both_ends():
    text = _pendulum_wiring("  bond j.a -> w.p;\n  bond j.aw -> w.pw;\n  bond j.b -> p.p;\n"
                            "  Se push(e = 1);\n  bond push -> p.pw;\n")
    with pytest.raises((bgc.BgcError, BgcErrors)) as err:
        run(source=text, until="flatten")
    message = str(err.value)
    assert "bond `push -> p.pw` joins ends of different sizes" in message
    assert "`push` is a scalar" in message and "`p.pw` is a multibond of 3" in message
    line = text.splitlines().index("  bond push -> p.pw;") + 1
    assert f":{line}:" in message
