"""The levelling calculation's leak-equalisation term (tests/machines/telehandler_levelling.py)
against a direct integration of the loop's two line balances (scipy, no bgc)."""
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from tests.machines.telehandler_levelling import equalisation_volume

AA = np.pi / 4 * 0.100 ** 2            # m^2, tilt cap (Table 3: 100 mm bore)
RHO = 1 - (0.060 / 0.100) ** 2         # Ab/Aa = 0.64 (60 mm rod; the slave's 45/75 is the same)
CA, CB = 1.11e-12, 0.92e-12            # m^3/Pa, the model's cap and rod lines over 1.75 GPa
LEAK = 2 * 0.01e-3 / 60 / 1e5          # m^3/(s Pa), Table 3's 0.01 L/min/bar, tilt + slave pistons


def integrate(F0, F1, leak, ramp=10.0, t_end=60.0):
    """The loop with the slave held, the tilt's force ramped F0 -> F1 (N): the cap and rod line
    balances C_a pa' = -q - e', C_b pb' = q + rho e', the tilt's force balance Aa pa - rho Aa pb = F,
    q = leak (pa - pb); returns e (m^3, the cap volume off the kinematic relation) at t_end."""
    dF = (F1 - F0) / ramp

    def rhs(t, y):
        pa, pb, e = y
        Fdot = dF if t < ramp else 0.0
        q = leak * (pa - pb)
        pb_dot = ((1 - RHO) * q - RHO * CA * Fdot / AA) / (CB + RHO ** 2 * CA)
        pa_dot = RHO * pb_dot + Fdot / AA
        return [pa_dot, pb_dot, -q - CA * pa_dot]

    p0 = F0 / (AA * (1 - RHO))          # equalised start
    sol = solve_ivp(rhs, (0.0, t_end), [p0, p0, 0.0], rtol=1e-10, atol=[1.0, 1.0, 1e-16], max_step=0.05)
    pa, pb, e = sol.y[:, -1]
    return pa, pb, e


def test_equalised_volume_matches_the_integrated_loop():
    F0, F1 = 76.0e3, 59.0e3                       # N: the tilt force at 1600 kg as its arm grows
    pa, pb, e = integrate(F0, F1, LEAK)
    assert pa == pytest.approx(pb, abs=1.0)       # equalised again (time constant ~3 s)
    dp = (F1 - F0) / (AA * (1 - RHO))
    assert e == pytest.approx(equalisation_volume(dp, CA, CB, RHO), rel=1e-6)
    assert e > 2e-5                               # m^3: ~3 mm of tilt stroke, the heavy-load error


def test_without_leakage_only_compressibility_moves_the_tilt():
    F0, F1 = 76.0e3, 59.0e3
    _, _, e_leak = integrate(F0, F1, LEAK)
    pa, pb, e = integrate(F0, F1, 0.0)
    assert pa != pytest.approx(pb, abs=1e5)       # the chambers stay apart
    # no leak: e = -C_a dpa with dpa from the force balance and the rod line alone
    dpb = -RHO * CA * (F1 - F0) / AA / (CB + RHO ** 2 * CA)
    dpa = RHO * dpb + (F1 - F0) / AA
    assert e == pytest.approx(-CA * dpa, rel=1e-6)
    assert e_leak / e > 15.0                      # the leak multiplies the error ~20 times
