"""Synthetic "measured" data for the calibration tests: a truth model = a base model plus one
effect it does not declare, simulated at known parameters, with sensor noise (Gaussian, sigma =
0.5 % of each output's range) and quantisation (1/2000 of the range).  Fixed seeds."""
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

import bgc

FIXTURES = Path(__file__).resolve().parent / "fixtures"
NOISE = 0.005
QUANTUM = 1 / 2000


@dataclass
class Case:
    base: str                 # fixture file name
    model: str
    addition: str             # lines added to the truth model
    params: dict              # the truth's parameter values (base and effect)
    outputs: list
    t_end: float
    n: int = 301


def truth_text(case: Case) -> str:
    text = (FIXTURES / case.base).read_text()
    end = text.rindex(f"end {case.model};")
    return text[:end] + case.addition + "\n" + text[end:]


def input_signal(kind: str, t: np.ndarray, T: float) -> np.ndarray:
    """Estimation and validation inputs (different signals)."""
    if kind == "valve_est":
        return 0.6 * np.sin(2 * np.pi * 2 * t / T) + 0.3 * np.sin(2 * np.pi * 5 * t / T + 0.7)
    if kind == "valve_val":
        return 0.8 * np.sin(2 * np.pi * 3.3 * t / T + 0.4)
    if kind == "pump_est":
        return 3.0 + 2.5 * np.sin(2 * np.pi * 2 * t / T) + 1.0 * np.sign(np.sin(2 * np.pi * 7 * t / T))
    if kind == "pump_val":
        return 3.5 + 2.5 * np.sin(2 * np.pi * 3 * t / T + 1.0)
    raise ValueError(kind)


def make_data(case: Case, kind: str, path: Path, seed: int, truth=True):
    """Write a CSV with columns time, cmd, and the measured outputs; return the noise sigma per output."""
    model = bgc.compile(source=truth_text(case) if truth else (FIXTURES / case.base).read_text())
    t = np.linspace(0.0, case.t_end, case.n)
    u = input_signal(kind, t, case.t_end)
    r = model.simulate(times=t, params={k: v for k, v in case.params.items() if k in model.parameters},
                       inputs={"u": (t, u)}, rtol=1e-10, atol=1e-3 * model.experiment.get("atol", 1e-9))
    rng = np.random.default_rng(seed)
    cols, sigma = {"time": t, "cmd": u}, {}
    for o in case.outputs:
        y = r[o]
        span = float(np.ptp(y))
        sigma[o] = NOISE * span
        cols[f"meas_{o}"] = np.round((y + rng.normal(0.0, sigma[o], y.size)) / (QUANTUM * span)) * QUANTUM * span
    pd.DataFrame(cols).to_csv(path, index=False)
    return sigma


def noise_rms(sigma: float, span: float) -> float:
    """The RMS of noise plus quantisation: sqrt(sigma^2 + q^2/12)."""
    q = QUANTUM * span
    return float(np.sqrt(sigma ** 2 + q ** 2 / 12))
