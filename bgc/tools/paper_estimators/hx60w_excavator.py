"""The excavator paper's estimators (shared/seeds/000, Section 3), from easily measured data:
cylinder and pump pressures and link angles.  SI units throughout; a flow coefficient cqA is
the product of the paper's c_q (which includes the oil density) and the area: Q = cqA*sqrt(dP),
in m^3/(s Pa^0.5).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares


# ---- flow coefficients (eqs. 3-5) -------------------------------------------------------------
def flow_coefficient(Q, dP) -> float:
    """cqA from near-steady samples of flow Q and pressure drop dP (eqs. 3, 5): the least-squares
    fit of Q = cqA*sqrt(dP) over all samples."""
    Q, dP = np.atleast_1d(np.asarray(Q, float)), np.atleast_1d(np.asarray(dP, float))
    s = np.sqrt(np.clip(dP, 0.0, None))
    if not np.any(s > 0):
        raise ValueError("flow_coefficient needs a positive pressure drop")
    return float(np.sum(Q * s) / np.sum(s * s))


def pump_flow(p, curve_p, curve_q):
    """Pump flow from its outlet pressure and the maker's pressure-flow curve (Sec. 3.1)."""
    return np.interp(p, curve_p, curve_q)


def cylinder_outflow(Q_in, A_in: float, A_out: float):
    """Flow out of a cylinder from the flow into it and the area ratio (eq. 4)."""
    return np.asarray(Q_in) * A_out / A_in


# ---- the two-pump path (eq. 6) and the per-valve split (eqs. 7-8) ------------------------------
@dataclass
class TwoPumpPath:
    Ceq1: float       # P1 -> Pm, equivalent of the series bypasses
    Ceq2: float       # P2 -> Pm
    Cq3_in: float     # Pm -> cylinder, arm folding
    Cq3_out: float    # Pm -> cylinder, arm spreading
    Pm_in: float      # Pa
    Pm_out: float     # Pa


def two_pump_path(P1, P2, P3, Q1, Q2) -> TwoPumpPath:
    """Solve eq. (6) for the equivalent flow coefficients and the unknown pressure Pm.

    Each argument is a pair (value while folding, value while spreading), e.g. P1 = (P1_in, P1_out),
    taken from near-steady motion; Q3 = Q1 + Q2.  Dividing the in/out equations of one pump gives
    two equations linear in (Pm_in, Pm_out):  P1_in - Pm_in = (Q1_in/Q1_out)^2 (P1_out - Pm_out),
    and the same for pump 2."""
    k1 = (Q1[0] / Q1[1]) ** 2
    k2 = (Q2[0] / Q2[1]) ** 2
    A = np.array([[1.0, -k1], [1.0, -k2]])
    b = np.array([P1[0] - k1 * P1[1], P2[0] - k2 * P2[1]])
    if abs(np.linalg.det(A)) < 1e-9:
        raise ValueError("eq. (6) is singular: the two pumps' flow ratios between the experiments are equal")
    Pm_in, Pm_out = np.linalg.solve(A, b)
    Pm = (Pm_in, Pm_out)
    Q3 = (Q1[0] + Q2[0], Q1[1] + Q2[1])

    def coef(Q, dp):
        if dp <= 0:
            raise ValueError("eq. (6) gives a non-positive pressure drop: the data is not near steady state")
        return Q / np.sqrt(dp)

    for dp in (P1[0] - Pm_in, P1[1] - Pm_out, P2[0] - Pm_in, P2[1] - Pm_out):
        coef(1.0, dp)                      # reject non-positive drops
    # each equivalent coefficient from both experiments, by least squares (the larger drop weighs more)
    Ceq1 = flow_coefficient(Q1, [P1[0] - Pm_in, P1[1] - Pm_out])
    Ceq2 = flow_coefficient(Q2, [P2[0] - Pm_in, P2[1] - Pm_out])
    return TwoPumpPath(Ceq1, Ceq2, coef(Q3[0], Pm[0] - P3[0]), coef(Q3[1], Pm[1] - P3[1]), Pm_in, Pm_out)


def bypass_split(Ceq1: float, Ceq2: float, swing_area_ratio: float, n_series: int = 4) -> dict:
    """Per-valve coefficients from the equivalents (eqs. 7-8).

    n_series identical bypasses in series between P1 and Pm: 1/Ceq1^2 = n/c_b^2, so c_b = sqrt(n)*Ceq1
    (= 2*Ceq1 for the paper's four).  Between P2 and Pm the swing bypass and an orifice in parallel:
    Ceq2 = c_swing + c_ori, with c_swing = c_b * (its maximum area / the others')."""
    c_b = np.sqrt(n_series) * Ceq1
    c_swing = c_b * swing_area_ratio
    return {"cqA_bypass": float(c_b), "cqA_swing": float(c_swing), "cqA_orifice": float(Ceq2 - c_swing)}


# ---- capacitance from the natural frequency (eqs. 9-12) --------------------------------------
@dataclass
class Oscillation:
    omega_n: float    # rad/s, undamped natural frequency
    zeta: float       # damping ratio
    omega_d: float    # rad/s, damped frequency
    amplitude: float
    offset: float


def fit_damped_oscillation(t, y) -> Oscillation:
    """Fit y = c + a*exp(-zeta*wn*t)*cos(wd*t + phi) (the free vibration of eq. 9), starting from
    the spectrum's peak."""
    t = np.asarray(t, float) - float(t[0])
    y = np.asarray(y, float)
    yc = y - y.mean()
    dt = np.median(np.diff(t))
    spectrum = np.abs(np.fft.rfft(yc * np.hanning(yc.size)))
    freqs = np.fft.rfftfreq(yc.size, dt)
    w0 = 2 * np.pi * freqs[1 + np.argmax(spectrum[1:])]
    a0 = np.sqrt(2) * yc.std()

    def model(q):
        c, a, sigma, wd, phi = q
        return c + a * np.exp(-sigma * t) * np.cos(wd * t + phi)

    best = None
    for phi0 in np.linspace(-np.pi, np.pi, 8, endpoint=False):
        fit = least_squares(lambda q: model(q) - y, [y.mean(), a0, 0.5, w0, phi0],
                            bounds=([-np.inf, 0, -5.0, 0.5 * w0, -4 * np.pi], [np.inf, np.inf, 10 * w0, 1.5 * w0, 4 * np.pi]))
        if best is None or fit.cost < best.cost:
            best = fit
    c, a, sigma, wd, _ = best.x
    wn = float(np.hypot(wd, sigma))
    return Oscillation(wn, float(sigma / wn), float(wd), float(a), float(c))


def hydraulic_stiffness_factor(Aa: float, Ab: float, Va: float, Vb: float) -> float:
    """A1^2/V1 + A2^2/V2 of eq. (10), in m; times beta0 it is the cylinder's oil stiffness."""
    return Aa ** 2 / Va + Ab ** 2 / Vb


def bulk_modulus(omega_n: float, M: float, Aa: float, Ab: float, Va: float, Vb: float, lever: float = 1.0) -> float:
    """beta0 from eqs. (10)-(11): K = omega_n^2 M = beta0 (A1^2/V1 + A2^2/V2) * lever^2.

    M is the inertia of the oscillating link about its joint (kg m^2) with the cylinder's moment
    arm `lever` (m), or the equivalent mass at the cylinder (kg) with lever = 1."""
    return omega_n ** 2 * M / (lever ** 2 * hydraulic_stiffness_factor(Aa, Ab, Va, Vb))


def capacitance(V: float, beta0: float) -> float:
    """C = V/beta0 (eq. 12), m^3/Pa."""
    return V / beta0


def inertia_about(pivot, bodies) -> float:
    """The moment of inertia about `pivot` (x, y) of rigid bodies given as (m, J, (x_cog, y_cog))."""
    px, py = pivot
    return float(sum(J + m * ((x - px) ** 2 + (y - py) ** 2) for m, J, (x, y) in bodies))


def lever_geometry(phi: float, a: float, b: float, phi0: float):
    """Length L and moment arm r = dL/dphi of an actuator across a joint (as LeverActuator)."""
    psi = phi + phi0
    L = np.sqrt(a * a + b * b - 2 * a * b * np.cos(psi))
    return float(L), float(a * b * np.sin(psi) / L)
