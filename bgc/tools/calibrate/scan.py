"""Start values for a candidate with a nonsmooth parameter: a coarse scan, the rest refitted at each value.

Some effects have a parameter in which the cost is flat or kinked from its "no effect" value, so that
a gradient method started there does not move: a backlash's gap (a gap smaller than the contact's
deflection does nothing; beyond, the cost has a kink at every value where the motion starts or stops
reaching the contact).  Worse, the base fit has already absorbed part of the effect (a softer spring
and a heavier load stand in for the play), so even at the right gap the cost at the base fit's values
is higher than without the effect: a grid evaluated at those values picks "no gap".

A family marks such a parameter with `EffectParam.grid`, the values to try.  `scan_start` fixes it at
each value in turn, refits the model's fitted parameters and the effect's other parameters briefly
(`SCAN_NFEV` evaluations, warm-started from the stage's values), and returns the best point of the
scan; the candidate's fit (loop.py) then frees everything, the scanned parameter too, from there.
The scan costs len(grid) short fits per candidate, only for the families that declare a grid.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from .fit import FitParam, Problem, fit_model

SCAN_NFEV = 8
"""Residual evaluations of each brief refit of the scan (a few Gauss-Newton steps: enough to let the
model's parameters give back what they absorbed; the full fit afterwards converges)."""


@dataclass
class ScanPoint:
    value: float                     # the scanned parameter, held at this value
    cost: float                      # the cost (0.5 * sum of squared scaled residuals) after the brief refit
    own: dict[str, float]            # the model's fitted parameters after it
    rest: list[float]                # the effect's other parameters after it (in the candidate's order)


def scanned_index(params) -> int | None:
    """The index of the candidate's parameter that declares a scan grid (the first one), or None."""
    return next((i for i, p in enumerate(params) if p.grid), None)


def scan_start(problem_with: Callable[[dict], Problem], own: list[FitParam], fixed: dict[str, float],
               params, names: list[str]) -> tuple[dict[str, float], list[float], list[ScanPoint]]:
    """The best start for a candidate whose parameter `params[i]` (names[i]) declares a grid:
    `problem_with(fixed)` builds the candidate's fit problem with the values `fixed` held; `own` are the
    model's fitted parameters (warm starts), `fixed` the stage's values of everything else.  Returns the
    model's parameters and the candidate's start values at the best grid point, and the scan itself."""
    i = scanned_index(params)
    if i is None:
        raise ValueError("no parameter of the candidate declares a scan grid")
    others = [k for k in range(len(params)) if k != i]
    points = []
    for value in params[i].grid:
        problem = problem_with({**fixed, names[i]: value})
        free = [FitParam(p.name, fixed.get(p.name, p.initial), p.lo, p.hi, p.scale) for p in own]
        free += [FitParam(names[k], params[k].initial, params[k].lo, params[k].hi, params[k].scale) for k in others]
        res = fit_model(problem, free, max_nfev=SCAN_NFEV, restarts=0)
        points.append(ScanPoint(float(value), float(res.cost), {p.name: res.values[p.name] for p in own},
                                [res.values[names[k]] for k in others]))
    best = min(points, key=lambda pt: pt.cost)
    start = list(best.rest)
    start.insert(i, best.value)
    return best.own, start, points
