"""Multibond models simulated by bgc against calculations written here with numpy/scipy (issue 10,
part 1): the matrix MTF/TF expansion conserves power, and a torque-free asymmetric rigid body
written with vector bonds follows Euler's equations (diagonal and full inertia)."""
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import bgc

HERE = Path(__file__).parent
RIGID = HERE / "vector_rigid_body.bg"
POWER = HERE / "vector_mtf_power.bg"


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _vec(r, name, n=3):
    return np.array([r[f"{name}[{k}]"] for k in range(n)])


def _euler(J, h0, times):
    """Torque-free Euler equations in principal axes, dh/dt = h x w with w = h / J (independent of
    bgc: scipy's DOP853 at a tight tolerance)."""
    J = np.asarray(J, float)
    sol = solve_ivp(lambda t, h: np.cross(h, h / J), (times[0], times[-1]), h0, t_eval=times,
                    method="DOP853", rtol=1e-12, atol=1e-14)
    assert sol.success
    return sol.y


@pytest.mark.slow
def test_rotation_mtf_conserves_power_and_rotates_the_flow():
    """f_out = R(t, p) f_in and e_in . f_in = e_out . f_out for an MTF modulated by t and a state."""
    m = bgc.compile(POWER, model="RotatingMtf")
    r = m.simulate(t_end=4, dt=0.02, rtol=1e-9, atol=1e-12)
    f_in, f_out = _vec(r, "f_in"), _vec(r, "f_out")
    for k, t in enumerate(r.time):
        R = _rz(0.7 * t) @ _rx(0.3 * t) @ _ry(r["mass[0].p"][k])
        np.testing.assert_allclose(f_out[:, k], R @ f_in[:, k], rtol=0, atol=1e-12)
    scale = np.max(np.abs(r["p_in"]))
    assert scale > 0.1                                    # power does flow through it
    assert np.max(np.abs(r["p_in"] - r["p_out"])) < 1e-12 * max(scale, 1)
    # the full damping matrix couples the components: e = R f
    Rd = np.array([[0.2, 0.3, 0.4], [0.3, 1, 0], [0.4, 0, 2]])
    np.testing.assert_allclose(_vec(r, "e_damper"), Rd @ f_out, rtol=0, atol=1e-12)


@pytest.mark.slow
def test_projection_tf_is_power_conserving_with_the_transpose_on_the_effort():
    m = bgc.compile(POWER, model="Projection")
    r = m.simulate(t_end=3, dt=0.05, rtol=1e-9, atol=1e-12)
    a = np.array([0.6, 0, 0.8])
    np.testing.assert_allclose(r["f_out"], a @ _vec(r, "f_in"), rtol=0, atol=1e-12)
    np.testing.assert_allclose(_vec(r, "e_in"), np.outer(a, r["e_out"]), rtol=0, atol=1e-12)
    assert np.max(np.abs(r["p_in"])) > 0.05
    np.testing.assert_allclose(r["p_in"], r["p_out"], rtol=0, atol=1e-13)


@pytest.fixture(scope="module")
def tumble():
    m = bgc.compile(RIGID, model="Tumble")
    return m.simulate(t_end=20, dt=0.01, rtol=1e-10, atol=1e-12)


@pytest.mark.slow
def test_asymmetric_body_follows_euler_and_flips(tumble):
    r = tumble
    h = _vec(r, "b.h")
    ref = _euler([1, 2, 3], [0.01, 2, 0.01], r.time)
    assert np.max(np.abs(h - ref)) < 1e-6
    # the intermediate axis flips: h_2 goes from +2 to about -2, when the reference flips
    assert h[1].min() < -1.9 and h[1].max() > 1.9
    flips = np.count_nonzero(np.diff(np.sign(h[1])) != 0)
    assert flips == np.count_nonzero(np.diff(np.sign(ref[1])) != 0) >= 1
    # |h| and the energy are invariants: conserved to the solver tolerance
    norm = np.linalg.norm(h, axis=0)
    energy = 0.5 * np.sum(h * h / np.array([1, 2, 3])[:, None], axis=0)
    np.testing.assert_allclose(r["b.energy"], energy, rtol=1e-12)
    assert np.ptp(norm) < 1e-7 * norm[0]
    assert np.ptp(r["b.energy"]) < 1e-7 * r["b.energy"][0]


@pytest.mark.slow
def test_quaternion_orientation_keeps_the_world_angular_momentum(tumble):
    """quat_to_rot(q) h_body is the angular momentum in the reference frame: constant without torque."""
    r = tumble
    hw = _vec(r, "b.h_world")
    np.testing.assert_allclose(hw[:, 0], [0.01, 2, 0.01], atol=1e-12)
    assert np.max(np.abs(hw - hw[:, :1])) < 1e-7
    assert np.ptp(r["b.qnorm"]) < 1e-7
    # the orientation did turn a lot meanwhile
    assert np.ptp(r["b.quat[0].q"]) > 1


@pytest.mark.slow
def test_full_inertia_body_against_euler_in_its_principal_frame():
    m = bgc.compile(RIGID, model="TumbleFull")
    r = m.simulate(t_end=20, dt=0.01, rtol=1e-10, atol=1e-12)
    R0 = _rz(0.5) @ _rx(0.3)                  # principal axes (columns) in body axes
    hp0 = np.array([0.01, 2, 0.01])
    h = _vec(r, "b.h")
    np.testing.assert_allclose(h[:, 0], R0 @ hp0, atol=1e-12)
    ref = _euler([1, 2, 3], hp0, r.time)
    assert np.max(np.abs(R0.T @ h - ref)) < 2e-6
    # the difference is the solver's: it shrinks with the tolerance (measured 2.8e-6 at 1e-9, 5.5e-8 at 1e-11)
    errors = []
    for tol in (1e-9, 1e-11):
        rt = m.simulate(t_end=20, dt=0.01, rtol=tol, atol=tol * 1e-2)
        errors.append(np.max(np.abs(R0.T @ _vec(rt, "b.h") - ref)))
    assert errors[1] < errors[0] / 10
    # w = J^-1 h with the full matrix J = R0 diag(J) R0^T
    Jfull = R0 @ np.diag([1, 2, 3]) @ R0.T
    np.testing.assert_allclose(_vec(r, "b.omega"), np.linalg.solve(Jfull, h), atol=1e-10)
    assert np.ptp(np.linalg.norm(h, axis=0)) < 1e-7 * 2
    assert np.ptp(r["b.energy"]) < 1e-7
    assert (R0.T @ h)[1].min() < -1.9


@pytest.mark.slow
def test_two_full_inertias_joined_rigidly_add_up():
    """The second coupled inertia is in derivative causality and eliminated through its inverse law
    p = M f: the junction turns as one body of inertia Ja + Jb, w(t) = (Ja + Jb)^-1 * integral of tau."""
    m = bgc.compile(POWER, model="JoinedInertias")
    assert len(m.states) == 3
    r = m.simulate(t_end=2, dt=0.5, rtol=1e-10, atol=1e-12)
    R0 = _rz(0.5) @ _rx(0.3)
    Ja, Jb = R0 @ np.diag([1, 2, 3]) @ R0.T, np.array([[2, 0.1, 0], [0.1, 3, 0], [0, 0, 1]])
    impulse = np.array([0.1 * r.time, 0 * r.time, 0.2 * r.time + 0.05 * r.time ** 2])
    np.testing.assert_allclose(_vec(r, "omega"), np.linalg.solve(Ja + Jb, impulse), rtol=1e-8, atol=1e-12)


@pytest.mark.slow
def test_a_force_at_an_offset_point_drives_newton_euler():
    """The LinkPoint pattern: v_B = v_A + w x r through an MTF of modulus skew(r)^T, its effort side
    giving the moment r x F, with both Euler junction structures, against Newton-Euler in body
    axes integrated here: m dv/dt = F - w x m v, J dw/dt = r x F - w x J w."""
    mod = bgc.compile(RIGID, model="PushedBody")
    res = mod.simulate(t_end=5, dt=0.05, rtol=1e-10, atol=1e-12)
    m, J, r, F = 2.0, np.array([1.0, 2.0, 3.0]), np.array([0.5, 0, 0.1]), np.array([0.3, 1, -0.2])

    def rhs(t, y):
        v, w = y[:3], y[3:]
        return np.concatenate([F / m - np.cross(w, v), (np.cross(r, F) - np.cross(w, J * w)) / J])

    y0 = np.concatenate([[0.1, 0, 0], np.array([0.3, 0.1, 0.6]) / J])
    ref = solve_ivp(rhs, (0, 5), y0, t_eval=res.time, method="DOP853", rtol=1e-12, atol=1e-14).y
    np.testing.assert_allclose(_vec(res, "v"), ref[:3], atol=1e-7)
    np.testing.assert_allclose(_vec(res, "omega"), ref[3:], atol=1e-7)
    vB = ref[:3] + np.cross(ref[3:].T, r).T
    np.testing.assert_allclose(_vec(res, "vel_B"), vB, atol=1e-7)
