"""The calibration loop: fit, analyse, diagnose, augment, refit, report.

The model is parsed once; each stage is a tree, copied from the previous stage with its fitted values
and edited (bgc/frontend/edit.py through effects.py), compiled with `bgc.compile(tree=...)`.  The model
text is never edited and the environment never written: imports are found through `search_path`."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ...frontend import ast
from ...diagnostics import BgcError, Loc
from ...frontend.printer import format_source
from .data import Dataset, load_data
from .effects import Candidate, augment, candidates, probe_outputs, with_probes, with_values
from .fit import FitParam, FitResult, Problem, channel_errors, default_gradients, fit_model
from .residuals import analyse


@dataclass
class Stage:
    """One model in the loop: its tree (as compiled), the effects it has, its fit."""

    tree: ast.SourceFile
    top: str                         # the name of the model calibrated in `tree`
    effects: list[Candidate]
    fit: FitResult
    fit_params: list[FitParam]
    model: object = None             # the compiled model of `tree`

    def calibrated_tree(self) -> ast.SourceFile:
        """A copy of the tree that carries every fitted value (the base model's and each effect's)."""
        return with_values(self.tree, self.top, self.fit.values)

    @property
    def source(self) -> str:
        """The calibrated model as .bg text (what a report writes as `<Model>_calibrated.bg`)."""
        return format_source(self.calibrated_tree())


@dataclass
class Calibration:
    stages: list[Stage] = field(default_factory=list)
    rounds: list[list[dict]] = field(default_factory=list)     # ranked candidates per diagnosis round
    analysis_before: dict = field(default_factory=dict)
    analysis_after: dict = field(default_factory=dict)
    validation: dict = field(default_factory=dict)
    verdict: str = ""

    @property
    def before(self) -> Stage:
        return self.stages[0]

    @property
    def after(self) -> Stage:
        return self.stages[-1]


def parse_fit(spec: str, model) -> FitParam:
    """`NAME`, `NAME=LO:HI`: a parameter or a start value (`tank.q0`) to estimate."""
    name, _, bounds = spec.partition("=")
    name = name.strip()
    if name not in model.parameters:
        raise BgcError(f"--fit: the model has no parameter `{name}`",
                       hint="parameters: " + ", ".join(p for p in model.parameters if not p.startswith("cal_")))
    lo, hi = -math.inf, math.inf
    if bounds:
        try:
            lo_s, hi_s = bounds.split(":")
            lo, hi = float(lo_s) if lo_s else -math.inf, float(hi_s) if hi_s else math.inf
        except ValueError:
            raise BgcError(f"--fit {spec}: bounds must read LO:HI") from None
        if not lo < hi:
            raise BgcError(f"--fit {spec}: the lower bound must be below the upper")
    initial = float(model.parameters[name])
    if not lo <= initial <= hi:
        initial = lo if math.isfinite(lo) and not math.isfinite(hi) else hi if not math.isfinite(lo) else 0.5 * (lo + hi)
    scale = abs(initial) or (hi - lo if math.isfinite(hi - lo) else 1.0)
    return FitParam(name, initial, lo, hi, scale)


@dataclass
class _Compiler:
    """Compiles the trees of one calibration: its top model, imports also searched in the model's folder."""

    top: str
    search_path: list[str]

    def compile(self, tree: ast.SourceFile):
        import bgc

        return bgc.compile(tree=tree, model=self.top, search_path=self.search_path)

    def flatten(self, tree: ast.SourceFile):
        from ...pipeline import run

        return run(tree=tree, model=self.top, until="flatten", search_path=self.search_path)["flatten"]


def _sse(fit: FitResult, problem: Problem) -> float:
    return float(sum(np.nansum((r / problem.spread[m]) ** 2) for m, r in fit.residuals.items()))


def calibrate(*args, gradients: str = "sensitivities", **kwargs) -> Calibration:
    """The calibration loop (`_calibrate`); `gradients` ("sensitivities" or "finite-differences") is how
    every fit of the loop gets its least-squares Jacobian (see fit.Problem)."""
    with default_gradients(gradients):
        return _calibrate(*args, **kwargs)


def _calibrate(model_path, data, inputs: dict[str, str], outputs: dict[str, str], fit: list[str],
              validate=None, diagnose: bool = False, report_dir=None, model: str | None = None,
              max_effects: int = 3, multistart: int = 0, families=None, significance: float = 10.0,
              source: str | None = None, force: bool = False) -> Calibration:
    """Run the loop on the .bg file `model_path` (or the text `source=`, model_path None); returns a
    Calibration and, with report_dir, writes report.json/report.md/plots there.  A report_dir that
    holds files already is refused unless `force` (checked before anything is compiled); the model
    and the data files are never written over."""
    from ...frontend.loader import select_model
    from ...frontend.parser import parse_source

    text, src_file = _model_text(model_path, source)
    tree = parse_source(text, src_file)
    top = select_model(tree, model).name
    if report_dir is not None:
        from .report import check_report_dir

        check_report_dir(report_dir, force, top, outputs, _files_of_run(model_path, data, validate))
    data = data if isinstance(data, Dataset) else load_data(data)
    compiler = _Compiler(top, _search_path(model_path))
    base_model = compiler.compile(tree)
    fit_params = [parse_fit(s, base_model) for s in fit]
    if report_dir is not None and diagnose:   # the calibrated model it writes carries every fitted value
        with_values(tree, top, {p.name: p.initial for p in fit_params})
    cal = Calibration()
    problem = Problem(base_model, data, inputs, outputs)
    first = fit_model(problem, fit_params, multistart=multistart)
    cal.stages.append(Stage(tree, top, [], first, fit_params, base_model))
    measured = problem.measured
    data_inputs = {u: data.column(c) for u, c in inputs.items()}
    cal.analysis_before = analyse(data.time, first.residuals, measured, data_inputs)
    current = cal.stages[0]
    if diagnose:
        for _ in range(max_effects):
            ranked = _diagnose(current, compiler, data, inputs, outputs, families)
            cal.rounds.append([r["summary"] for r in ranked])
            if not ranked or ranked[0]["delta_bic"] > -significance:
                break
            best = ranked[0]
            new_tree = augment(current.calibrated_tree(), top, [best["candidate"]])
            new_model = compiler.compile(new_tree)
            params = current.fit_params + [FitParam(n, v, p.lo, p.hi, p.scale) for n, v, p in
                                           zip(best["candidate"].param_names(), best["values"], best["candidate"].params)]
            warm = {**current.fit.values, **best["own_values"],
                    **dict(zip(best["candidate"].param_names(), best["values"]))}
            params = [FitParam(p.name, warm.get(p.name, p.initial), p.lo, p.hi, p.scale) for p in params]
            refit = fit_model(Problem(new_model, data, inputs, outputs), params, multistart=multistart)
            current = Stage(new_tree, top, current.effects + [best["candidate"]], refit, params, new_model)
            cal.stages.append(current)
        cal.verdict = ("no significant missing effect" if len(cal.stages) == 1 else
                       "added: " + ", ".join(f"{c.effect} at {c.location}" for c in cal.after.effects))
    after_problem = Problem(cal.after.model, data, inputs, outputs)
    cal.analysis_after = analyse(data.time, cal.after.fit.residuals, after_problem.measured, data_inputs)
    if validate is not None:
        vdata = validate if isinstance(validate, Dataset) else load_data(validate)
        cal.validation = {"before": _validation_errors(cal.before, base_model, vdata, inputs, outputs),
                          "after": _validation_errors(cal.after, cal.after.model, vdata,
                                                      inputs, outputs)}
    if report_dir is not None:
        from .report import write_report

        write_report(cal, Path(report_dir), data, inputs, outputs, top, base_model)
    return cal


def _files_of_run(model_path, data, validate) -> list[tuple]:
    """The files a calibration reads (a report must not replace them), as (path, what) pairs."""
    files = [(model_path, "the model source")] if model_path is not None else []
    files += [(d, "the data") for d in (data, validate) if isinstance(d, (str, Path))]
    return files


def _model_text(model_path, source) -> tuple[str, str]:
    """The model's text and its file name for diagnostics: a path is always read, text comes as source."""
    if (model_path is None) == (source is None):
        raise TypeError("pass either a .bg file path or source text as source=... (exactly one)")
    if source is not None:
        return str(source), "<string>"
    try:
        return Path(model_path).read_text(), str(model_path)
    except OSError as exc:
        raise BgcError(f"cannot read model file: {exc.strerror}", Loc(str(model_path))) from None


def _search_path(model_path) -> list[str]:
    """Imports of the model are found in its own folder (also when it is compiled as a tree)."""
    if model_path is not None and Path(str(model_path)).exists():
        return [str(Path(model_path).resolve().parent)]
    return []


def _validation_errors(stage: Stage, model, vdata: Dataset, inputs, outputs) -> dict:
    problem = Problem(model, vdata, inputs, outputs)
    sim = problem.simulate(stage.fit.values)
    return {m: channel_errors(problem.measured[m], np.nan_to_num(sim[m])) for m in outputs}


def _diagnose(stage: Stage, compiler: _Compiler, data, inputs, outputs, families) -> list[dict]:
    """Rank every candidate at every place by a short refit of its own parameters (the others fixed):
    the score is the fraction of the residual it explains, the test a BIC difference."""
    base = stage.calibrated_tree()
    flat = compiler.flatten(base)
    probe_model = compiler.compile(with_probes(base, stage.top, probe_outputs(flat)))
    fixed_values = dict(stage.fit.values)
    probe = {}
    try:
        r = probe_model.simulate(times=data.time, params=fixed_values,
                                 inputs={u: (data.time, data.column(c)) for u, c in inputs.items()})
        probe = {n: r[n] for n in r.names if n.startswith("_probe_")}
    except Exception:   # a probe that fails to simulate gives no scales; the defaults apply
        probe = {}
    cands = candidates(flat, probe, {u: data.column(c) for u, c in inputs.items()},
                       float(data.time[-1] - data.time[0]), families)
    taken = {(c.effect, c.location) for c in stage.effects}
    base_problem = Problem(stage.model, data, inputs, outputs)
    sse0 = _sse(stage.fit, base_problem)
    n = stage.fit.n_samples
    ranked = []
    for c in cands:
        if (c.effect, c.location) in taken:
            continue
        try:
            m = compiler.compile(augment(base, stage.top, [c]))
        except BgcError:
            continue          # this place does not accept the fragment (causality): not a candidate
        # refit the effect's parameters together with the model's own (warm-started), so that a
        # parameter that compensated for the missing effect (a viscous term standing in for Coulomb
        # friction) is released
        cp = Problem(m, data, inputs, outputs)
        names = c.param_names()
        alone = Problem(m, data, inputs, outputs, fixed=fixed_values)
        starts = [[p.initial for p in c.params]]
        if c.effect in ("overflow", "overflow_split", "end_stop", "dead_band"):
            starts = [_grid_start(alone, c, names)]  # thresholds: the cost is far from convex in them
        own = [FitParam(fp.name, fixed_values.get(fp.name, fp.initial), fp.lo, fp.hi, fp.scale) for fp in stage.fit_params]
        # first the effect alone (the model's parameters fixed: cheap), then everything from there
        first = None
        for s0 in starts:
            res = fit_model(alone, [FitParam(nm, v, p.lo, p.hi, p.scale) for nm, v, p in zip(names, s0, c.params)],
                            max_nfev=25)
            if first is None or res.cost < first.cost:
                first = res
        fps = own + [FitParam(nm, first.values[nm], p.lo, p.hi, p.scale) for nm, p in zip(names, c.params)]
        best = fit_model(cp, fps, max_nfev=25)
        sse = _sse(best, cp)
        k = len(names)
        delta_bic = n * math.log(max(sse, 1e-300) / max(sse0, 1e-300)) + k * math.log(n)
        score = 1.0 - sse / sse0 if sse0 > 0 else 0.0
        ranked.append({"candidate": c, "values": [best.values[nm] for nm in names], "delta_bic": delta_bic,
                       "own_values": {fp.name: best.values[fp.name] for fp in own},
                       "summary": {"effect": c.effect, "location": c.location, "score": score,
                                   "delta_bic": delta_bic, "params": {nm: best.values[nm] for nm in names}}})
    ranked.sort(key=lambda r: r["delta_bic"])
    return ranked


def _grid_start(problem: Problem, c: Candidate, names: list[str]) -> list[float]:
    """Start values for a threshold effect: the best of a grid over its first parameter."""
    p0 = c.params[0]
    rest = [p.scale if p.initial == 0 else p.initial for p in c.params[1:]]   # an active effect (k at its scale)
    if c.effect == "dead_band":
        grid = [p0.scale * f for f in (0.1, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0)]
    else:                                            # a level inside the observed span, from the top
        grid = [p0.initial - f * p0.scale for f in (0.02, 0.05, 0.1, 0.2, 0.3, 0.45, 0.6)]
    best, best_sse = None, math.inf
    for g0 in grid:
        values = dict(zip(names, [g0] + rest))
        sse = float(np.sum(problem.scaled_residual(values) ** 2))
        if sse < best_sse:
            best, best_sse = [g0] + rest, sse
    return best
