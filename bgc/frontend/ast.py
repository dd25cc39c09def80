"""The abstract syntax tree of a .bg file: plain dataclasses, one per construct.

Expressions are kept as small tuples-like dataclasses so that the elaborator can
resolve names in the scope of the model they were written in.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from ..diagnostics import BgcError, Loc


# ---- expressions -------------------------------------------------------------
@dataclass
class Num:
    value: float
    loc: Loc


@dataclass
class Ref:
    """A dotted name: `m`, `spring.q`, `boom_cyl.pa.e`."""

    parts: tuple[str, ...]
    loc: Loc

    @property
    def name(self) -> str:
        return ".".join(self.parts)


@dataclass
class Call:
    func: str
    args: list
    loc: Loc


@dataclass
class Index:
    """`base[index]`: one component of a vector (one row of a matrix); indices count from 0.
    `w[2].f` and `w.f[2]` both parse as Index(Ref(w.f), 2)."""

    base: object
    index: object
    loc: Loc


@dataclass
class Matrix:
    """A literal: `[a, b, c]` (one row: a vector of 3) or `[a, b; c, d]` (rows: a 2x2 matrix)."""

    rows: list[list]
    loc: Loc


@dataclass
class BinOp:
    op: str          # + - * / ^ < <= > >= == != and or
    left: object
    right: object
    loc: Loc


@dataclass
class UnaryOp:
    op: str          # - not
    operand: object
    loc: Loc


@dataclass
class IfExpr:
    cond: object
    then: object
    orelse: object
    loc: Loc


# ---- declarations --------------------------------------------------------------
@dataclass
class Import:
    path: tuple[str, ...]
    wildcard: bool
    loc: Loc


@dataclass
class Param:
    name: str
    default: object | None
    doc: str
    loc: Loc
    display: str = ""               # the unit plots and tables show (`display "bar"`); "" for the SI unit
    display_loc: Loc | None = None
    dims: tuple[int, ...] = ()      # () a number, (3,) a vector, (3, 3) a matrix


@dataclass
class Input:
    name: str
    default: object | None
    doc: str
    loc: Loc
    dims: tuple[int, ...] = ()      # (3,): a vector input, inputs NAME[0], NAME[1], NAME[2]


@dataclass
class Table:
    name: str
    rows: list[list[float]]
    doc: str
    loc: Loc


@dataclass
class Port:
    name: str
    doc: str
    loc: Loc
    size: int = 1                   # the components of its (multi)bond: `port a[3];`


@dataclass
class Output:
    name: str
    expr: object
    doc: str
    loc: Loc
    display: str = ""               # the unit plots and tables show (`display "bar"`); "" for the SI unit
    display_loc: Loc | None = None


@dataclass
class Bond:
    """`bond a -> b;` (a chain is split into single bonds by the parser).  An end is a Ref, or
    an Index of a Ref (`w[1]`: one component of a vector junction or port)."""

    src: object
    dst: object
    loc: Loc
    size: int | None = None         # `bond[3] a -> b;`: the size stated (None: from the ends)


@dataclass
class Arg:
    name: str
    expr: object
    loc: Loc


@dataclass
class Element:
    """A primitive element (Se, I, 0, TF, ...) or an instance of another model."""

    type_name: str
    name: str
    args: list[Arg]
    doc: str
    loc: Loc
    size: int | None = None         # `1 w[3];`: a vector element of 3 components (None: not given)


@dataclass
class Experiment:
    args: list[Arg]
    loc: Loc


@dataclass
class ModelDef:
    name: str
    doc: str
    loc: Loc
    imports: list[Import] = field(default_factory=list)
    params: list[Param] = field(default_factory=list)
    inputs: list[Input] = field(default_factory=list)
    tables: list[Table] = field(default_factory=list)
    ports: list[Port] = field(default_factory=list)
    outputs: list[Output] = field(default_factory=list)
    bonds: list[Bond] = field(default_factory=list)
    elements: list[Element] = field(default_factory=list)
    experiment: Experiment | None = None


@dataclass
class SourceFile:
    path: str
    models: list[ModelDef]


def end_text(end) -> str:
    """The text of a bond end: `w`, `inst.a`, `w[1]`."""
    return format_expr(end)


def format_expr(e) -> str:
    """Source-like text of an expression (for dumps and messages); iterative, so that a
    10 000-term sum (a left-deep chain of BinOps) prints without recursion."""
    out: list[str] = []
    todo: list = [e]
    while todo:
        item = todo.pop()
        if isinstance(item, _Text):
            out.append(item)
        else:
            todo.extend(reversed(_format_pieces(item)))
    return "".join(out)


class _Text(str):
    """A finished piece of `format_expr` output (a node is never one)."""


def _format_pieces(e) -> list:
    """The text pieces and sub-expressions that `e` prints as, left to right."""
    T = _Text
    if isinstance(e, Num):
        return [T(repr(e.value))]
    if isinstance(e, Ref):
        return [T(e.name)]
    if isinstance(e, Index):
        if isinstance(e.index, Num) and float(e.index.value).is_integer():
            return [e.base, T(f"[{int(e.index.value)}]")]
        return [e.base, T("["), e.index, T("]")]
    if isinstance(e, Matrix):
        pieces = [T("[")]
        for r, row in enumerate(e.rows):
            pieces += [T("; ")] * (r > 0)
            for k, a in enumerate(row):
                pieces += [T(", ")] * (k > 0) + [a]
        return pieces + [T("]")]
    if isinstance(e, Call):
        pieces: list = [T(f"{e.func}(")]
        for k, a in enumerate(e.args):
            pieces += [T(", ")] * (k > 0) + [a]
        return pieces + [T(")")]
    if isinstance(e, BinOp):
        return [T("("), e.left, T(f" {e.op} "), e.right, T(")")]
    if isinstance(e, UnaryOp):
        return [T("(not "), e.operand, T(")")] if e.op == "not" else [T("(-"), e.operand, T(")")]
    if isinstance(e, IfExpr):
        return [T("(if "), e.cond, T(" then "), e.then, T(" else "), e.orelse, T(")")]
    return [T(str(e))]


# ---- nesting limit -----------------------------------------------------------------
#: The deepest expression nesting accepted (parentheses around an operator, unary minus,
#: `^`, `if`, function calls).  The later passes (sympy, the Jacobian, the C printer) recurse
#: over expression trees; this limit keeps them well inside Python's recursion limit.
#: A chain of operators at one level (`a + b - c + ...`, `a * b / c`, `p and q and r`)
#: counts as one level however long it is.
MAX_NESTING = 100

#: operators that chain at one level: a left operand of the same group does not nest
_CHAINS = {"+": "sum", "-": "sum", "*": "product", "/": "product", "and": "and", "or": "or"}


def children(e) -> list:
    """The sub-expressions of an expression node, in source order."""
    if isinstance(e, BinOp):
        return [e.left, e.right]
    if isinstance(e, UnaryOp):
        return [e.operand]
    if isinstance(e, IfExpr):
        return [e.cond, e.then, e.orelse]
    if isinstance(e, Call):
        return list(e.args)
    if isinstance(e, Index):
        return [e.base, e.index]
    if isinstance(e, Matrix):
        return [a for row in e.rows for a in row]
    return []


def too_deep(e, limit: int):
    """The first node of `e` nested deeper than `limit` levels, or None (iterative)."""
    todo = [(e, 1)]
    while todo:
        node, level = todo.pop()
        if not isinstance(node, (BinOp, UnaryOp, IfExpr, Call, Index, Matrix)):
            continue
        if level > limit:
            return node
        chain = _CHAINS.get(node.op) if isinstance(node, BinOp) else None
        for k, child in enumerate(children(node)):
            same_chain = (k == 0 and chain is not None and isinstance(child, BinOp)
                          and _CHAINS.get(child.op) == chain)
            todo.append((child, level if same_chain else level + 1))
    return None


def expressions(sf: SourceFile):
    """Every expression written in a source file."""
    for m in sf.models:
        for d in m.params + m.inputs:
            if d.default is not None:
                yield d.default
        for o in m.outputs:
            yield o.expr
        for el in m.elements:
            for a in el.args:
                yield a.expr
        if m.experiment:
            for a in m.experiment.args:
                yield a.expr


def check_nesting(sf: SourceFile, limit: int | None = None) -> None:
    """Reject an expression nested deeper than `limit` (default MAX_NESTING) levels, at the
    construct that crosses it."""
    limit = limit or MAX_NESTING
    for e in expressions(sf):
        node = too_deep(e, limit)
        if node is not None:
            raise BgcError(f"expression nested deeper than {limit} levels", node.loc,
                           hint="split it into intermediate parameters or outputs")


def format_source_file(sf: SourceFile) -> str:
    """A readable dump of the AST (the `parse` pass)."""
    out = [f"# {sf.path}"]
    for m in sf.models:
        out.append(f"model {m.name}  @{m.loc}")
        for i in m.imports:
            out.append(f"  import {'.'.join(i.path)}{'.*' if i.wildcard else ''}")
        for p in m.params:
            out.append(f"  parameter {p.name} = {format_expr(p.default) if p.default else '?'}")
        for i in m.inputs:
            out.append(f"  input {i.name}")
        for t in m.tables:
            out.append(f"  table {t.name} [{len(t.rows)} rows]")
        for p in m.ports:
            out.append(f"  port {p.name}")
        for e in m.elements:
            args = ", ".join(f"{a.name}={format_expr(a.expr)}" for a in e.args)
            out.append(f"  {e.type_name} {e.name}({args})")
        for b in m.bonds:
            out.append(f"  bond {end_text(b.src)} -> {end_text(b.dst)}")
        for o in m.outputs:
            out.append(f"  output {o.name} = {format_expr(o.expr)}")
        if m.experiment:
            out.append("  experiment(" + ", ".join(f"{a.name}={format_expr(a.expr)}" for a in m.experiment.args) + ")")
        out.append(f"end {m.name}")
    return "\n".join(out)
