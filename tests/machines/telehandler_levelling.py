"""The T164's hydraulic self-levelling from its pin geometry: an independent calculation (numpy/scipy,
no bgc) of the fork's pitch error over the boom's travel, used by the tests and by
machines/telehandler_plots.py.

The loop (Puras et al., Machines 2024, Sec. 4.1.2 and Fig. 11): the slave cylinder sits between the
platform and the boom near its pivot; the tilt cylinder between the mobile boom and the attachment.
They are joined cap to cap and rod to rod, the tilt valve shut.  All in the boom's plane (x forward,
z up, the Table 2 pose is delta = 0; angles counter-clockwise = nose up):

- the boom turns by delta about the hinge O: the slave's length Ls(delta) = |O + R(delta)(S_pin - O) - S_base|;
- the attachment turns by psi relative to the mobile boom about the head pin H: the tilt cylinder's
  length Lt(psi) = |H + R(psi)(T_pin - H) - T_base| (its base rides on the mobile boom);
- kinematic levelling (incompressible oil, no leak): the cap volume the slave takes in is the one the
  tilt gives up, Aa_s dLs = -Aa_t dLt, so Lt = Lt0 - (Aa_s/Aa_t) (Ls - Ls0); both cylinders have the
  same rod/bore ratio (Table 3: 45/75 = 60/100), so the rod side agrees.  The fork's pitch is
  delta + psi: its error is what the geometry leaves of delta.

Under load the loop's pressure follows the attachment's moment M about H: the Table 3 leakage across
the pistons equalises the two chambers at rest, p_eq = M / (arm_t * A_rod_t), arm_t = dLt/dpsi.  When
the arm changes over the travel, p_eq changes, and the oil that the re-equalisation moves across the
pistons moves the tilt cylinder.  With the cap/rod compliances C_a, C_b (V/beta of each line) and
rho = Ab/Aa, the two line balances C_a dpa = -q - de, C_b dpb = q + rho de (q: leak cap -> rod, e: the
cap volume off the kinematic relation) give, from equalised to equalised,
    e = -dp * ((rho C_a + C_b) / (1 - rho) + C_a),
so the fork turns by e / (Aa_t arm_t) more: nose up when the loop pressure falls.  Without leakage
only the -C_a-like compressibility term would act (about 20 times less here).
"""
import math

import numpy as np
from scipy.optimize import brentq

G = 9.80665


def rot(a, v):
    """v (x, z) turned counter-clockwise by a (rad)."""
    c, s = math.cos(a), math.sin(a)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def pins(p):
    """The pins (x, z) from a dict of the model's parameter values (names of TelehandlerT164)."""
    pt = lambda n: np.array([p[n + "_x"], p[n + "_z"]])
    return {"O": pt("hinge"), "H": pt("head"), "S_base": pt("slave_base"), "S_pin": pt("slave_pin"),
            "T_base": pt("tilt_base"), "T_pin": pt("tilt_pin")}


def areas(p):
    """Cap and rod areas (m^2) of the slave and tilt cylinders from the bores and rods (Table 3)."""
    a = {}
    for n in ("slave", "tilt"):
        D, d = p[f"hyd.{n}_bore"], p[f"hyd.{n}_rod_d"]
        a[n] = (math.pi / 4 * D ** 2, math.pi / 4 * (D ** 2 - d ** 2))
    return a


def slave_length(g, delta):
    return float(np.linalg.norm(g["O"] + rot(delta, g["S_pin"] - g["O"]) - g["S_base"]))


def tilt_length(g, psi):
    return float(np.linalg.norm(g["H"] + rot(psi, g["T_pin"] - g["H"]) - g["T_base"]))


def tilt_arm(g, psi, h=1e-6):
    """dLt/dpsi (m/rad): the tilt cylinder's moment arm about the head pin, signed."""
    return (tilt_length(g, psi + h) - tilt_length(g, psi - h)) / (2 * h)


def follow_angle(g, delta, ratio):
    """psi (rad) of the attachment on the mobile boom once the tilt has moved by -ratio x the slave."""
    target = tilt_length(g, 0.0) - ratio * (slave_length(g, delta) - slave_length(g, 0.0))
    return brentq(lambda a: tilt_length(g, a) - target, -delta - 0.5, -delta + 0.5)


def kinematic_error(p, deltas):
    """Fork pitch error (rad) against the boom's rotation delta from the Table 2 pose (rad)."""
    g, a = pins(p), areas(p)
    ratio = a["slave"][0] / a["tilt"][0]
    return np.array([d + follow_angle(g, d, ratio) for d in np.atleast_1d(deltas)])


def attachment_moment(p):
    """N m: the nose-down moment about the head pin of the attachment group (attachment, load,
    tilt piston; Table 2 with load_mass), fork level."""
    hx = p["head_x"]
    return G * sum(p["m_" + n] * (p["x_" + n] - hx) for n in ("att", "load", "tiltp"))


def loop_compliances(p):
    """(C_a, C_b) m^3/Pa: the cap and rod lines' volumes at the start over the oil's bulk modulus
    (Table 3's 1.75 GPa; the 0.5 % air adds 1 % at 100-250 bar)."""
    a = areas(p)
    beta = p["hyd.beta"]
    Va = p["hyd.tilt.Va0"] + a["tilt"][0] * p["tilt_x0"] + p["hyd.slave.Va0"] + a["slave"][0] * p["slave_x0"]
    Vb = (p["hyd.tilt.Vb0"] + a["tilt"][1] * (p["hyd.tilt_stroke"] - p["tilt_x0"])
          + p["hyd.slave.Vb0"] + a["slave"][1] * (p["hyd.slave_stroke"] - p["slave_x0"]))
    return Va / beta, Vb / beta


def equalisation_volume(dp, Ca, Cb, rho):
    """m^3: the cap volume the loop ends up off the kinematic relation when the leak has
    re-equalised it from one common pressure to one dp higher (module doc)."""
    return -dp * ((rho * Ca + Cb) / (1 - rho) + Ca)


def levelling(p, deltas):
    """dict of arrays over the boom rotations `deltas` (rad): kinematic error, the equalised loop
    pressure p_eq (Pa), the leak-equalisation error (rad, see the module doc) and their sum."""
    g, a = pins(p), areas(p)
    ratio = a["slave"][0] / a["tilt"][0]
    deltas = np.atleast_1d(deltas)
    psi = np.array([follow_angle(g, d, ratio) for d in deltas])
    arm = np.array([tilt_arm(g, s) for s in psi])
    Aa, Ab = a["tilt"]
    p_eq = attachment_moment(p) / (np.abs(arm) * (Aa - Ab))
    Ca, Cb = loop_compliances(p)
    rho = Ab / Aa
    if deltas[0] != 0:
        raise ValueError("deltas must start at 0 (the Table 2 pose, where the loop is equalised)")
    vol = equalisation_volume(p_eq - p_eq[0], Ca, Cb, rho)
    leak = vol / (Aa * arm)
    kin = deltas + psi
    return {"delta": deltas, "kinematic": kin, "p_eq": p_eq, "arm": arm, "leak": leak, "total": kin + leak}
