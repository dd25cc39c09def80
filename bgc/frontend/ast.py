"""The abstract syntax tree of a .bg file: plain dataclasses, one per construct.

Expressions are kept as small tuples-like dataclasses so that the elaborator can
resolve names in the scope of the model they were written in.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from .diagnostics import Loc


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


@dataclass
class Input:
    name: str
    default: object | None
    doc: str
    loc: Loc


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


@dataclass
class Output:
    name: str
    expr: object
    doc: str
    loc: Loc


@dataclass
class Bond:
    """`bond a -> b;` (a chain is split into single bonds by the parser)."""

    src: Ref
    dst: Ref
    loc: Loc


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


def format_expr(e) -> str:
    """Source-like text of an expression (for dumps and messages)."""
    if isinstance(e, Num):
        return repr(e.value)
    if isinstance(e, Ref):
        return e.name
    if isinstance(e, Call):
        return f"{e.func}({', '.join(format_expr(a) for a in e.args)})"
    if isinstance(e, BinOp):
        return f"({format_expr(e.left)} {e.op} {format_expr(e.right)})"
    if isinstance(e, UnaryOp):
        return f"({e.op} {format_expr(e.operand)})" if e.op == "not" else f"(-{format_expr(e.operand)})"
    if isinstance(e, IfExpr):
        return f"(if {format_expr(e.cond)} then {format_expr(e.then)} else {format_expr(e.orelse)})"
    return str(e)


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
            out.append(f"  bond {b.src.name} -> {b.dst.name}")
        for o in m.outputs:
            out.append(f"  output {o.name} = {format_expr(o.expr)}")
        if m.experiment:
            out.append("  experiment(" + ", ".join(f"{a.name}={format_expr(a.expr)}" for a in m.experiment.args) + ")")
        out.append(f"end {m.name}")
    return "\n".join(out)
