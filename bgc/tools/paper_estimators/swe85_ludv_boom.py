"""The SWE-85 LUDV paper's estimators (shared/seeds/001, Section 4)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

G = 9.80665


def inertia_about_pivot(masses, inertias, distances) -> float:
    """J about O1 of boom, dipper and bucket (eq. 10): sum of J_i + m_i * l_O1Gi^2."""
    return float(sum(J + m * l * l for m, J, l in zip(masses, inertias, distances)))


def equivalent_mass(J: float, lever: float) -> float:
    """The equivalent mass at the cylinder, m = J / r^2 (eqs. 8-11), r = l_O1B*sin(beta) the
    cylinder's moment arm about O1.  The paper's eq. (11) writes l_O1B for r, which holds when the
    cylinder is perpendicular to O1B (beta = 90 deg); see docs/ludv_boom.md."""
    return J / lever ** 2


def load_force(masses, horizontal_distances, lever: float) -> float:
    """The cylinder force that holds the links (eqs. 12-13): sum m_i g l_O1G'i / (l_O1B sin(beta))."""
    return float(sum(m * G * x for m, x in zip(masses, horizontal_distances)) / lever)


@dataclass
class ValveGains:
    KqKI: float      # m^3/(s A)
    b: float         # s
    Id: float        # A
    steady: list     # fitted steady flows per current
    taus: list


def fit_step(t, Q, t_step: float) -> tuple[float, float]:
    """Steady flow and time constant of Q(t) = Q_ss (1 - exp(-(t - t_step)/b)) after a current step."""
    t, Q = np.asarray(t, float), np.asarray(Q, float)
    after = t >= t_step
    tt, qq = t[after] - t_step, Q[after]
    q_ss0 = float(np.mean(qq[-max(5, qq.size // 5):]))
    fit = least_squares(lambda p: p[0] * (1 - np.exp(-tt / p[1])) - qq, [q_ss0, 0.1 * tt[-1]],
                        bounds=([-np.inf, 1e-6], [np.inf, tt[-1]]))
    return float(fit.x[0]), float(fit.x[1])


def valve_gains(step_records) -> ValveGains:
    """Kq*KI, b and the dead-band current Id from step responses of cylinder flow to valve current at
    several currents (Fig. 5, eqs. 1 and 4): each step gives Q_ss = Kq*KI*(I - Id) and b; a straight
    line through the (I, Q_ss) points gives the slope Kq*KI and the intercept -Kq*KI*Id.

    step_records: iterable of (current I, t, Q, t_step)."""
    currents, steady, taus = [], [], []
    for current, t, Q, t_step in step_records:
        q, tau = fit_step(t, Q, t_step)
        currents.append(current)
        steady.append(q)
        taus.append(tau)
    slope, intercept = np.polyfit(currents, steady, 1)
    return ValveGains(float(slope), float(np.median(taus)), float(-intercept / slope), steady, taus)
