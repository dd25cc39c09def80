"""Synthetic "measurements" from the excavator model at known parameters, with sensor noise and
quantisation (fixed seeds).  Noise: Gaussian with sigma = 1 % of the signal's range over its
record; quantisation: 0.05 bar for pressures, 0.005 deg for angles."""
import math

import numpy as np

import bgc

from ...conftest import ROOT

MODEL = ROOT / "machines" / "excavator_hx60w.bg"
STEP = (np.array([0.0, 0.5, 0.52, 10.0]), np.array([0.0, 0.0, 1.0, 1.0]))
Q_PRESSURE = 5e3            # Pa
Q_ANGLE = math.radians(0.005)
CQ = 0.62 * math.sqrt(2 / 860.0)      # the library's cq (Cd = 0.62, rho = 860 kg/m^3)
# the EnginePump tables: "the maker's curves"
PUMP1_CURVE = ([0.0, 2.5e7], [1.0e-3, 0.9e-3])
PUMP2_CURVE = ([0.0, 4e6, 6e6, 8e6, 1.2e7, 2.5e7], [1.0e-3, 1.0e-3, 6.667e-4, 5.0e-4, 3.333e-4, 1.6e-4])

_model = None


def model():
    global _model
    if _model is None:
        _model = bgc.compile(MODEL)
    return _model


def measure(signal, quantum, rng):
    signal = np.asarray(signal, float)
    noisy = signal + rng.normal(0.0, 0.01 * (signal.max() - signal.min()), signal.size)
    return np.round(noisy / quantum) * quantum


def record(inputs, seed, t_end=4.0, dt=0.005, params=None, channels=("p_pump1", "p_pump2", "p_arm_a", "p_arm_b")):
    """Simulate, then measure the named channels (pressures in Pa, angles in rad)."""
    r = model().simulate(t_end=t_end, dt=dt, inputs=inputs, params=params or {})
    rng = np.random.default_rng(seed)
    data = {"time": r.time}
    for c in channels:
        data[c] = measure(r[c], Q_ANGLE if c.endswith("angle") else Q_PRESSURE, rng)
    return data, r
