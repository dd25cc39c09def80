"""Jacobian: Equations -> the analytic d(der x)/dx, by forward differentiation
through the sorted blocks (chain rule, one small sympy diff per edge).

Each block variable v gets a sparse gradient {state index: expression}; a
gradient entry that is more than a symbol or number is named
`d(v)/d(x_j)` and computed as its own assignment, so the cost grows with
the number of edges of the equation graph, not with its inlined size.
Newton and linear blocks are differentiated by the implicit function theorem,
symbolically when small, by a numeric solve in the generated C when large.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import sympy as sp

from .equations import Assign, Equations, NewtonBlock
from .symbols import derivative


@dataclass
class JacSolve:
    """targets[j] = matrix^-1 * rhs[j], solved numerically in C (large Newton/linear blocks)."""

    matrix: list[list[sp.Expr]]
    rhs: dict[int, list[sp.Expr]]
    targets: dict[int, list[sp.Symbol]]


@dataclass
class Jacobian:
    blocks: list                               # Assign | JacSolve, in order
    entries: dict[tuple[int, int], sp.Expr]    # (row, col) -> expression
    analytic: bool = True                      # False: let CVODE use difference quotients
    tangent: "Tangent | None" = None           # the parameter sensitivity system (None: not derived)

    def format(self) -> str:
        """The `jacobian` dump: the gradient assignments and the nonzero entries."""
        out = [f"jacobian: {len(self.entries)} nonzero entries"]
        for b in self.blocks:
            if isinstance(b, Assign):
                out.append(f"  {b.var} = {b.expr}")
            else:
                out.append(f"  linear solve for {len(b.rhs)} column(s) of a {len(b.matrix)}x{len(b.matrix)} block")
        out += [f"  J[{i},{j}] = {e}" for (i, j), e in sorted(self.entries.items())]
        return "\n".join(out)


def _is_zero(e: sp.Expr) -> bool:
    """`e == 0`, without sympy's sympify(0) for every expression that is not a number (only a
    number can equal 0)."""
    return e.is_Number and e == 0


def _product(a: sp.Expr, b: sp.Expr) -> sp.Expr:
    """a * b, without sympy's general multiplication for the common cases of the chain rule: a factor 1,
    and a number times a symbol (built as the Mul sympy would build, numbers first)."""
    if a is sp.S.One:
        return b
    if b is sp.S.One:
        return a
    if a.is_Number and b.is_Symbol and a is not sp.S.Zero:
        return sp.Mul._from_args((a, b))
    return a * b


#: blocks (the model's and its Jacobian's); above this, codegen keeps temporaries in an array and splits
#: functions into chunks (backend_c/emit.py), and no sensitivity code is generated (nor derived here)
BIG_MODEL = 1500
_MAX_SYMBOLIC_SIZE = 2   # unknowns; larger blocks get their Jacobian columns by a solve in C
_TERMWISE_MIN = 16       # terms; a longer sum is differentiated term by term (smaller ones stay factored)


def jacobian(eq: Equations, sensitivities: bool = True) -> Jacobian:
    """The analytic Jacobian of `eq`, with the sensitivity system (`tangent`) unless `sensitivities`
    is False (a model that is only simulated: the tangent roughly doubles the C to compile)."""
    index = {sp.Symbol(s.name, real=True): j for j, s in enumerate(eq.states)}
    grad: dict[sp.Symbol, dict[int, sp.Expr]] = {}
    out: list[Assign] = []

    def name_entry(v, j, value):
        if value.is_Symbol or value.is_Number:
            return value
        d = sp.Symbol(f"d({v.name})/d({eq.states[j].name})", real=True)
        out.append(Assign(d, value))
        return d

    def chain(expr, skip=()):
        """{state index: d expr/d x_j} by the chain rule through the gradients known so far.  A long
        sum (a junction of thousands of bonds) is differentiated term by term, each term once;
        the contributions are added n-ary at the end (repeated `+` of sympy terms is quadratic)."""
        terms = expr.args if expr.is_Add and len(expr.args) > _TERMWISE_MIN else (expr,)
        contributions: dict[int, list[sp.Expr]] = {}
        for term in terms:
            for s in sorted(term.free_symbols, key=lambda s: s.name):
                if s in skip:
                    continue
                if s in index:
                    parts = {index[s]: sp.S.One}
                elif s in grad:
                    parts = grad[s]
                else:
                    continue
                if not parts:
                    continue
                ds = derivative(term, s)
                if _is_zero(ds):
                    continue
                for j, g in parts.items():
                    contributions.setdefault(j, []).append(_product(ds, g))
        return {j: c[0] if len(c) == 1 else sp.Add(*c) for j, c in contributions.items()}

    for b in eq.blocks:
        if isinstance(b, Assign):
            grad[b.var] = {j: name_entry(b.var, j, e) for j, e in chain(b.expr).items() if not _is_zero(e)}
            continue
        # R(T, z) = 0  =>  dT/dx = -(dR/dT)^-1 dR/dx
        dR = [chain(r, skip=set(b.unknowns)) for r in b.residuals]
        cols = sorted({j for d in dR for j in d})
        if len(b.unknowns) > _MAX_SYMBOLIC_SIZE:
            solve = JacSolve(b.jacobian, {}, {})
            for j in cols:
                solve.rhs[j] = [-d.get(j, sp.S.Zero) for d in dR]
                solve.targets[j] = [sp.Symbol(f"d({t.name})/d({eq.states[j].name})", real=True) for t in b.unknowns]
                for t, s in zip(b.unknowns, solve.targets[j]):
                    grad.setdefault(t, {})[j] = s
            out.append(solve)
            continue
        JR = sp.Matrix(b.jacobian)
        for j in cols:
            rhs = sp.Matrix([-d.get(j, sp.S.Zero) for d in dR])
            sol = [rhs[0] / JR[0, 0]] if len(b.unknowns) == 1 else list(JR.LUsolve(rhs))
            for t, s in zip(b.unknowns, sol):
                grad.setdefault(t, {})[j] = name_entry(t, j, s)
    entries: dict[tuple[int, int], sp.Expr] = {}
    for i, d in enumerate(eq.derivatives):
        for j, e in chain(d).items():
            if not _is_zero(e):
                entries[(i, j)] = e
    if not sensitivities:
        return Jacobian(out, entries)
    if len(eq.blocks) + len(out) > BIG_MODEL:    # codegen could not use it: do not derive it
        return Jacobian(out, entries, tangent=Tangent(
            available=False, reason=f"the model has {len(eq.blocks) + len(out)} blocks with its Jacobian; "
                                    f"sensitivity code is generated for up to {BIG_MODEL}"))
    return Jacobian(out, entries, tangent=tangent(eq))


# --- parameter sensitivities: the tangent of the whole system ---------------------------------------

_TANGENT_MAX_BLOCKS = BIG_MODEL   # the model's blocks; above this, no sensitivity code


def tangent_symbol(s: sp.Symbol) -> sp.Symbol:
    """The symbol of the tangent (directional derivative) of `s`: `sens(name)`, a name no user has."""
    return sp.Symbol(f"sens({s.name})", real=True)


@dataclass
class Tangent:
    """The forward sensitivity system of `Equations`, as one directional derivative.

    For a direction (sx, sp) -- a state sensitivity s = dx/dp_k and the tangent of the parameter
    array sp = dp/dp_k -- the tangent of every block variable v is `sens(v)`, so that

        d/dt s = df/dx . s + df/dp . sp      (`derivatives`)
        dy/dp_k = dy/dx . s + dy/dp . sp     (`outputs`)

    The partial derivatives that multiply the tangents are the `coefficients`: assignments in the
    model's variables only, computed once per evaluation for all directions; `blocks`, `derivatives`
    and `outputs` are linear in the tangents.  `params[i]` is the tangent of parameter i's default
    (derived parameters follow the ones they are computed from).  Newton and linear blocks get their
    tangents by the implicit function theorem (one linear solve with the block's Jacobian).
    `available` is False, with the `reason`, when a law cannot be differentiated: the caller must then
    use finite differences."""

    coefficients: list = field(default_factory=list)    # Assign: partial derivatives, direction-free
    blocks: list = field(default_factory=list)          # Assign | JacSolve of tangents, in order
    derivatives: list = field(default_factory=list)
    outputs: list = field(default_factory=list)
    params: list = field(default_factory=list)
    available: bool = True
    reason: str = ""


def _directional(expr: sp.Expr, known: dict, coefficients: list | None = None) -> sp.Expr:
    """sum over the symbols s of `expr` with a known tangent: d expr/d s * known[s] (a long sum
    term by term, as in `jacobian`).  With `coefficients`, each partial derivative that is more than a
    number or symbol is named and appended there as its own assignment."""
    terms = expr.args if expr.is_Add and len(expr.args) > _TERMWISE_MIN else (expr,)
    parts = []
    for term in terms:
        for s in sorted(term.free_symbols & known.keys(), key=lambda s: s.name):
            ds = derivative(term, s)
            if _is_zero(ds):
                continue
            if coefficients is not None and not (ds.is_Symbol or ds.is_Number):
                c = sp.Symbol(f"d#{len(coefficients)}/d({s.name})", real=True)
                coefficients.append(Assign(c, ds))
                ds = c
            parts.append(_product(ds, known[s]))
    return sp.Add(*parts)


def tangent(eq: Equations) -> Tangent:
    """The sensitivity equations of `eq` (see `Tangent`); unavailable, never wrong, where a law has no
    derivative sympy can write."""
    if len(eq.blocks) > _TANGENT_MAX_BLOCKS:
        return Tangent(available=False, reason=f"the model has {len(eq.blocks)} blocks; sensitivity code "
                                                f"is generated for up to {_TANGENT_MAX_BLOCKS}")
    known = {sp.Symbol(s.name, real=True): tangent_symbol(sp.Symbol(s.name, real=True)) for s in eq.states}
    param_known = {sp.Symbol(p.name, real=True): tangent_symbol(sp.Symbol(p.name, real=True)) for p in eq.params}
    known.update(param_known)
    out = Tangent()
    coefficients = out.coefficients
    try:
        out.params = [_directional(p.default, param_known) for p in eq.params]
        for b in eq.blocks:
            if isinstance(b, Assign):
                d = _directional(b.expr, known, coefficients)
                if not _is_zero(d):
                    out.blocks.append(Assign(tangent_symbol(b.var), d))
                    known[b.var] = tangent_symbol(b.var)
                continue
            # R(T, z) = 0  =>  dR/dT . sens(T) = -dR/dz . sens(z)
            outside = {s: v for s, v in known.items() if s not in set(b.unknowns)}
            rhs = [-_directional(r, outside, coefficients) for r in b.residuals]
            if all(_is_zero(r) for r in rhs):
                continue
            targets = [tangent_symbol(u) for u in b.unknowns]
            out.blocks.append(JacSolve(b.jacobian, {0: rhs}, {0: targets}))
            known.update(zip(b.unknowns, targets))
        out.derivatives = [_directional(d, known, coefficients) for d in eq.derivatives]
        out.outputs = [_directional(e, known, coefficients) for _, e in eq.outputs]
    except (ValueError, TypeError, NotImplementedError) as exc:
        return Tangent(available=False, reason=f"a law cannot be differentiated: {exc}")
    return out
