"""Fit: nonlinear least squares on the simulation error (scipy least_squares), using the
compiled model with runtime parameters (no recompile per evaluation).

Each output channel is scaled by its measured spread, so channels in Pa and in rad weigh alike.
The least-squares Jacobian comes from CVODES forward sensitivities of the compiled model
(`Problem.jacobian`, `gradients="sensitivities"`: one simulation gives every column), with
finite-difference columns only for what the sensitivities cannot cover (data-side `@` settings of
`input_transform`, a model without sensitivity code); `gradients="finite-differences"` differences
whole simulations for every column.  Standard errors come from that Jacobian at the optimum:
cov = s^2 (J^T J)^-1.
"""
from __future__ import annotations

import contextlib
import contextvars
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from ...backend_c.runtime import Model, SensitivitiesUnavailable, SolverError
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


GRADIENT_MODES = ("sensitivities", "finite-differences")
_DEFAULT_GRADIENTS = contextvars.ContextVar("bgc_calibrate_gradients", default="sensitivities")


@contextlib.contextmanager
def default_gradients(mode: str):
    """Within the block, a Problem made without `gradients=` uses `mode` (how `calibrate` passes its
    switch to every fit of the loop)."""
    if mode not in GRADIENT_MODES:
        raise BgcError(f"gradients must be one of {', '.join(GRADIENT_MODES)}, not `{mode}`")
    token = _DEFAULT_GRADIENTS.set(mode)
    try:
        yield
    finally:
        _DEFAULT_GRADIENTS.reset(token)


class Problem:
    """Model + data + the mapping of inputs and outputs to columns.

    `gradients`: "sensitivities" (the default where the model has sensitivity code, see
    `jacobian`) or "finite-differences"."""

    def __init__(self, model: Model, data: Dataset, inputs: dict[str, str], outputs: dict[str, str],
                 fixed: dict | None = None, input_transform=None, rtol: float | None = None,
                 atol: float | None = None, gradients: str | None = None):
        self.model, self.data = model, data
        gradients = _DEFAULT_GRADIENTS.get() if gradients is None else gradients
        if gradients not in GRADIENT_MODES:
            raise BgcError(f"gradients must be one of {', '.join(GRADIENT_MODES)}, not `{gradients}`")
        self.gradients = gradients if model.has_sensitivities else "finite-differences"
        # `rtol`: the simulations whose errors are reported (1e-8).  `fit_rtol`: the optimizer's own
        # runs.  Finite differences need the integration error well below the effect of a parameter
        # step (1e-8); sensitivities are integrated under the same error control as the states, so
        # the usual 1e-6 gives a Jacobian accurate to about 1e-5 and residuals to 1e-6 of the signal.
        self.rtol = rtol if rtol is not None else 1e-8
        self.fit_rtol = rtol if rtol is not None else (1e-6 if self.gradients == "sensitivities" else 1e-8)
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

    def _run(self, params: dict, sensitivities=None, rtol: float | None = None):
        """The simulation of `params` at the data's time stamps, at `rtol` (default `self.rtol`); a
        partial Result after a solver failure."""
        all_params = {**self.fixed, **{k: v for k, v in params.items() if not k.startswith("@")}}
        inputs = dict(self._inputs)
        if self.input_transform:
            inputs = {k: (t, self.input_transform(k, t, u, params)) for k, (t, u) in inputs.items()}
        try:
            return self.model.simulate(times=self.data.time, params=all_params, inputs=inputs,
                                       rtol=rtol or self.rtol, atol=self.atol, sensitivities=sensitivities)
        except SolverError as exc:
            return exc.result

    def simulate(self, params: dict, rtol: float | None = None) -> dict[str, np.ndarray]:
        """Simulated outputs at the data's time stamps (NaN after a solver failure)."""
        r = self._run(params, rtol=rtol)
        n = self.data.time.size
        out = {}
        for m in self.outputs:
            y = np.full(n, np.nan)
            y[: len(r.time)] = r[m]
            out[m] = y
        return out

    def scaled_residual(self, params: dict, rtol: float | None = None) -> np.ndarray:
        sim = self.simulate(params, rtol)
        parts = [(self.measured[m] - sim[m]) / self.spread[m] for m in self.outputs]
        res = np.concatenate(parts)
        return np.where(np.isfinite(res), res, 1e3)      # a failed simulation is a very bad fit

    def jacobian(self, params: dict, names: list[str], steps: dict | None = None) -> np.ndarray | None:
        """d scaled_residual / d name for each of `names` (columns, in each parameter's own units) at
        `params`; None when the simulation fails or gives a non-finite value (use finite differences).

        With gradients="sensitivities", one CVODES run (at `fit_rtol`) gives the columns of the model's
        parameters; data-side `@` settings (applied by `input_transform`) get forward differences of
        step `steps[name]` (default 1e-4 max(|value|, 1e-8))."""
        n = self.data.time.size
        by_sens = [k for k in names if self.gradients == "sensitivities" and not k.startswith("@")
                   and k in self.model.parameters]
        J = np.zeros((n * len(self.outputs), len(names)))
        try:
            r = self._run(params, sensitivities=by_sens, rtol=self.fit_rtol)
        except SensitivitiesUnavailable:
            return None
        if len(r.time) != n:
            return None
        base = np.concatenate([(self.measured[m] - r[m]) / self.spread[m] for m in self.outputs])
        for j, name in enumerate(names):
            if name in by_sens:
                J[:, j] = np.concatenate([-r.sensitivity(m, name) / self.spread[m] for m in self.outputs])
                continue
            value = float(params[name])
            h = (steps or {}).get(name) or 1e-4 * max(abs(value), 1e-8)
            J[:, j] = (self.scaled_residual({**params, name: value + h}, self.fit_rtol) - base) / h
        return J if np.all(np.isfinite(J)) and np.all(np.isfinite(base)) else None


def _forward_differences(fun, z: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """scipy's '2-point' Jacobian of `fun` at z, stepping back from the upper bounds `hi` (the fallback
    when sensitivities fail at a point)."""
    f0 = fun(z)
    J = np.zeros((f0.size, z.size))
    for j in range(z.size):
        h = 1e-4 * max(abs(z[j]), 1.0) * (1.0 if z[j] >= 0 else -1.0)
        h = -abs(h) if z[j] + h > hi[j] else h
        zj = z.copy()
        zj[j] += h
        J[:, j] = (fun(zj) - f0) / h
    return J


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
        return problem.scaled_residual(dict(zip(names, z * scale)), problem.fit_rtol)

    def jac(z, *_):
        steps = dict(zip(names, 1e-4 * np.maximum(np.abs(z), 1.0) * scale))   # scipy's 2-point steps
        J = problem.jacobian(dict(zip(names, z * scale)), names, steps)
        return J * scale[None, :] if J is not None else _forward_differences(fun, z, hi)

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
                                max_nfev=max_nfev, jac=jac if problem.gradients == "sensitivities" else "2-point")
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
