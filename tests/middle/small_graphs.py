"""Small flat bond graphs built directly in a test (no parser): `graph(elements, bonds)`."""
from __future__ import annotations

import sympy as sp

from bgc.diagnostics import Loc
from bgc.middle.graph import FlatBond, FlatElement, FlatGraph, FlatParam


def graph(elements: list[tuple], bonds: list[tuple[str, str]], params: dict[str, float] | None = None,
          displacements: tuple[str, ...] = ()) -> FlatGraph:
    """A FlatGraph of `(name, kind, {attr: sympy expression or number})` elements (element k is
    declared at line k of `small.bg`) and `(src, dst)` bonds (bond n at line 100 + n).  Storage
    start values `NAME.p0`/`NAME.q0` and `x0` of the `displacements` become parameters of value 0,
    and `params` adds parameters of the given values."""
    g = FlatGraph("small")
    for line, (name, kind, attrs) in enumerate(elements, 1):
        loc = Loc("small.bg", line, 3)
        g.elements[name] = FlatElement(name, kind, {a: sp.sympify(v) for a, v in attrs.items()}, loc)
        start = {"I": "p0", "C": "q0"}.get(kind)
        if start:
            g.params[f"{name}.{start}"] = FlatParam(f"{name}.{start}", sp.Integer(0), "", loc)
    for n, (src, dst) in enumerate(bonds):
        g.bonds.append(FlatBond(n, src, dst, Loc("small.bg", 100 + n, 3)))
    for name, value in (params or {}).items():
        g.params[name] = FlatParam(name, sp.Float(value), "", Loc("small.bg", 1, 1))
    for j in displacements:
        g.displacements.append(j)
        g.params[f"{j}.x0"] = FlatParam(f"{j}.x0", sp.Integer(0), "", Loc("small.bg", 1, 1))
    return g
