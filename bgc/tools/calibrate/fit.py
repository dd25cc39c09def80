"""Fit: nonlinear least squares on the simulation error (scipy least_squares), using the
compiled model with runtime parameters (no recompile per evaluation).

Each output channel is scaled by its measured spread, so channels in Pa and in rad weigh alike.
Sensitivities are finite differences of whole simulations (scipy's '2-point' Jacobian); standard
errors come from that Jacobian at the optimum: cov = s^2 (J^T J)^-1.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from ...backend_c.runtime import Model, SolverError
from ...diagnostics import BgcError
from .data import Dataset


@dataclass
class FitParam:
    name: str
    initial: float
    lo: float = -np.inf
    hi: float = np.inf
    scale: float = 1.0


@dataclass
class FitResult:
    values: dict[str, float]
    stderr: dict[str, float]
    cost: float                      # 0.5 * sum of squared scaled residuals
    residuals: dict[str, np.ndarray]  # measured - simulated, per channel, in the channel's units
    simulated: dict[str, np.ndarray]
    errors: dict[str, dict]          # per channel: rmse, nrmse, fit
    n_samples: int
    success: bool = True
    message: str = ""
    extra: dict = field(default_factory=dict)


def channel_errors(measured: np.ndarray, simulated: np.ndarray) -> dict:
    """RMSE, NRMSE (% of the measured range) and fit % = 100 (1 - |y - yhat| / |y - mean(y)|)."""
    err = measured - simulated
    rmse = float(np.sqrt(np.mean(err ** 2)))
    span = float(np.ptp(measured)) or 1.0
    denom = float(np.linalg.norm(measured - measured.mean())) or 1.0
    return {"rmse": rmse, "nrmse": 100.0 * rmse / span, "fit": 100.0 * (1.0 - float(np.linalg.norm(err)) / denom)}


class Problem:
    """Model + data + the mapping of inputs and outputs to columns."""

    def __init__(self, model: Model, data: Dataset, inputs: dict[str, str], outputs: dict[str, str],
                 fixed: dict | None = None, input_transform=None, rtol: float = 1e-8, atol: float | None = None):
        self.model, self.data = model, data
        # tight tolerances: finite-difference sensitivities need the integration error well below
        # the effect of a parameter step
        self.rtol = rtol
        self.atol = atol if atol is not None else 1e-3 * float(model.experiment.get("atol", 1e-9))
        self.inputs, self.outputs = dict(inputs), dict(outputs)
        self.fixed = dict(fixed or {})
        self.input_transform = input_transform    # callable(name, t, u, params) -> u (data-side effects)
        for name in self.inputs:
            if name not in model.inputs:
                raise BgcError(f"--input: the model has no input `{name}`",
                               hint="inputs: " + (", ".join(model.inputs) or "none"))
        for name in self.outputs:
            if name not in model.outputs and name not in model.states:
                raise BgcError(f"--output: the model has no output or state `{name}`",
                               hint="outputs: " + ", ".join(o for o in model.outputs if "." not in o))
        self.measured = {m: data.column(c) for m, c in self.outputs.items()}
        self.spread = {m: (float(np.std(y)) or 1.0) for m, y in self.measured.items()}
        self._inputs = {m: (data.time, data.column(c)) for m, c in self.inputs.items()}

    def simulate(self, params: dict) -> dict[str, np.ndarray]:
        """Simulated outputs at the data's time stamps (NaN after a solver failure)."""
        all_params = {**self.fixed, **{k: v for k, v in params.items() if not k.startswith("@")}}
        inputs = dict(self._inputs)
        if self.input_transform:
            inputs = {k: (t, self.input_transform(k, t, u, params)) for k, (t, u) in inputs.items()}
        try:
            r = self.model.simulate(times=self.data.time, params=all_params, inputs=inputs,
                                    rtol=self.rtol, atol=self.atol)
        except SolverError as exc:
            r = exc.result
        n = self.data.time.size
        out = {}
        for m in self.outputs:
            y = np.full(n, np.nan)
            y[: len(r.time)] = r[m]
            out[m] = y
        return out

    def scaled_residual(self, params: dict) -> np.ndarray:
        sim = self.simulate(params)
        parts = [(self.measured[m] - sim[m]) / self.spread[m] for m in self.outputs]
        res = np.concatenate(parts)
        return np.where(np.isfinite(res), res, 1e3)      # a failed simulation is a very bad fit


def fit_model(problem: Problem, params: list[FitParam], multistart: int = 0, seed: int = 0,
              max_nfev: int = 200) -> FitResult:
    """Least-squares fit of `params`; `multistart` extra starts drawn inside finite bounds."""
    names = [p.name for p in params]
    scale = np.array([p.scale if p.scale > 0 else 1.0 for p in params])
    lo = np.array([p.lo for p in params]) / scale
    hi = np.array([p.hi for p in params]) / scale
    x0 = np.clip(np.array([p.initial for p in params]) / scale, lo, hi)
    # start strictly inside the bounds: the trust-region reflective method cannot move a variable
    # that sits exactly on its bound (an effect parameter starting at "no effect" = 0)
    width = np.where(np.isfinite(hi - lo), hi - lo, 1.0)
    x0 = np.minimum(np.maximum(x0, lo + 1e-3 * width), hi - 1e-3 * width)

    def fun(z):
        return problem.scaled_residual(dict(zip(names, z * scale)))

    starts = [x0]
    rng = np.random.default_rng(seed)
    for _ in range(multistart):
        finite_lo = np.where(np.isfinite(lo), lo, x0 - 1.0)
        finite_hi = np.where(np.isfinite(hi), hi, x0 + 1.0)
        starts.append(rng.uniform(finite_lo, finite_hi))
    best = None
    if names:
        for z0 in starts:
            sol = least_squares(fun, z0, bounds=(lo, hi), method="trf", diff_step=1e-4, x_scale=1.0,
                                max_nfev=max_nfev)
            if best is None or sol.cost < best.cost:
                best = sol
        z = best.x
    else:
        z = np.zeros(0)
    values = dict(zip(names, (z * scale).tolist()))
    sim = problem.simulate(values)
    res = {m: problem.measured[m] - sim[m] for m in problem.outputs}
    n = sum(len(v) for v in res.values())
    stderr = {}
    if names:
        J = best.jac * (1.0 / scale)[None, :]
        dof = max(n - len(names), 1)
        s2 = 2 * best.cost / dof
        try:
            cov = s2 * np.linalg.inv(J.T @ J)
            stderr = {k: float(np.sqrt(max(cov[i, i], 0.0))) for i, k in enumerate(names)}
        except np.linalg.LinAlgError:
            stderr = {k: float("inf") for k in names}
    cost = 0.5 * float(np.sum(problem.scaled_residual(values) ** 2))
    errors = {m: channel_errors(problem.measured[m], np.nan_to_num(sim[m])) for m in problem.outputs}
    return FitResult(values, stderr, cost, res, sim, errors, n,
                     success=bool(best.success) if best is not None else True,
                     message=best.message if best is not None else "nothing to fit")
