"""Verifiers of the intermediate forms: each checks the invariants that the next pass relies on.

They find bugs in bgc, not in models: a violated invariant is an `IRError` (an internal error), never
a user's `BgcError`.  The pipeline runs them between passes when asked (`run(verify=True)`, or
`BGC_VERIFY=1` in the environment, which the tests set); by default they are off.
"""
from __future__ import annotations

from . import elements
from .causality import CausalGraph
from .equations import Assign, Equations, NewtonBlock
from .graph import FlatGraph
from .symbols import T, sym


class IRError(AssertionError):
    """An intermediate form breaks an invariant: a bug in the pass that produced it."""


def _fail(what: str, problems: list[str]) -> None:
    if problems:
        shown = "; ".join(problems[:5]) + (f"; and {len(problems) - 5} more" if len(problems) > 5 else "")
        raise IRError(f"{what}: {shown}")


def verify_flat(g: FlatGraph) -> None:
    """Every bond joins two elements and is numbered by its place; every port names a bond; every
    displacement is a 1-junction's."""
    problems = []
    for i, b in enumerate(g.bonds):
        if b.id != i:
            problems.append(f"bond {b.name} is at position {i}")
        problems += [f"bond {b.name} ends at `{end}`, which is no element"
                     for end in (b.src, b.dst) if end not in g.elements]
    for port, (bid, _) in g.ports.items():
        if not 0 <= bid < len(g.bonds):
            problems.append(f"port `{port}` names bond #{bid}, which does not exist")
    for j in g.displacements:
        if g.elements.get(j) is None or g.elements[j].kind != "1":
            problems.append(f"displacement `{j}.x` is not a 1-junction's")
    _fail(f"flat graph of {g.name}", problems)


def verify_causal(cg: CausalGraph) -> None:
    """Every bond has its effort set by one of its two ends; derivative causality only on storage."""
    g = cg.graph
    problems = []
    for b in g.bonds:
        setter = cg.effort_by.get(b.id)
        if setter is None:
            problems.append(f"bond {b.name} ({b.src} -> {b.dst}) has no effort setter")
        elif setter not in (b.src, b.dst):
            problems.append(f"the effort of bond {b.name} ({b.src} -> {b.dst}) is set by `{setter}`, not an end")
    problems += [f"`{n}` in derivative causality is no I or C" for n in cg.derivative
                 if n not in g.elements or not elements.kind(g.elements[n].kind).is_storage]
    _fail(f"causal graph of {g.name}", problems)


def verify_equations(eq: Equations) -> None:
    """Each parameter's default reads only earlier parameters; every symbol a block reads is a state,
    parameter, input, t, or defined by an earlier block (a Newton block also reads its own unknowns);
    the derivatives and outputs read only those too."""
    problems, earlier = [], set()
    for p in eq.params:
        later = {s.name for s in p.default.free_symbols} - earlier
        if later:
            problems.append(f"the default of parameter `{p.name}` reads {', '.join(sorted(later))}, "
                            "which is no earlier parameter")
        earlier.add(p.name)
    known = {T} | set(eq.state_symbols()) | {sym(p.name) for p in eq.params} | {sym(n) for n in eq.inputs}

    def check(where: str, exprs, also=()) -> None:
        unknown = set().union(*[e.free_symbols for e in exprs]) - known - set(also)
        if unknown:
            problems.append(f"{where} reads {', '.join(sorted(map(str, unknown)))} before it is defined")

    for b in eq.blocks:
        if isinstance(b, Assign):
            check(f"`{b.var}`", [b.expr])
            if b.var in known:
                problems.append(f"`{b.var}` is defined twice")
            known.add(b.var)
        elif isinstance(b, NewtonBlock):
            check(f"the block for {', '.join(map(str, b.unknowns))}",
                  b.residuals + [e for row in b.jacobian for e in row], b.unknowns)
            known.update(b.unknowns)
        else:
            problems.append(f"a block of type {type(b).__name__}")
    for s, d in zip(eq.states, eq.derivatives):
        check(f"der({s.name})", [d])
    for name, e in eq.outputs:
        check(f"output `{name}`", [e])
    if len(eq.derivatives) != len(eq.states):
        problems.append(f"{len(eq.derivatives)} derivatives for {len(eq.states)} states")
    _fail(f"equations of {eq.name}", problems)
