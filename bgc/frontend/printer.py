"""Print an AST back as .bg source text: `format_source(parse(text))` parses to the same tree.

The printer is what lets tools (calibrate, future editors) change models as trees and write them out as
plain .bg files.  Expressions get the fewest parentheses the grammar needs to read back the same tree;
declarations come in a fixed order (imports, parameters, inputs, tables, ports, elements, bonds, outputs,
experiment).  Comments and the original layout are not part of the tree and are not kept.
"""
from __future__ import annotations

from . import ast

# Binding strength of each construct, as in grammar/bgc.lark (higher binds tighter).
_IF, _OR, _AND, _NOT, _COMPARE, _SUM, _PRODUCT, _UNARY, _POWER, _ATOM = range(10)
_BINARY = {"or": _OR, "and": _AND, "+": _SUM, "-": _SUM, "*": _PRODUCT, "/": _PRODUCT, "^": _POWER,
           "<": _COMPARE, "<=": _COMPARE, ">": _COMPARE, ">=": _COMPARE, "==": _COMPARE, "!=": _COMPARE}


def _number(value: float) -> str:
    text = repr(float(value))
    return text[:-2] if text.endswith(".0") and "e" not in text else text


def _level(e) -> int:
    if isinstance(e, ast.IfExpr):
        return _IF
    if isinstance(e, ast.BinOp):
        return _BINARY[e.op]
    if isinstance(e, ast.UnaryOp):
        return _NOT if e.op == "not" else _UNARY
    if isinstance(e, ast.Num) and e.value < 0:
        return _UNARY
    return _ATOM


def _operand_levels(e) -> tuple[int, int]:
    """The weakest construct each side of a binary operator may hold without parentheses."""
    level = _BINARY[e.op]
    if level == _COMPARE:
        return _SUM, _SUM                     # `a < b < c` does not parse
    if level == _POWER:
        return _ATOM, _UNARY                  # atom ^ unary: right-associative
    return level, level + 1                   # left-associative chains


def format_expr(e) -> str:
    """Source text of an expression (iterative, so that deep trees print too)."""
    out: list[str] = []
    # work items: ("node", expr, weakest level allowed here) or ("text", str)
    work: list[tuple] = [("node", e, _IF)]
    while work:
        kind, item, *rest = work.pop()
        if kind == "text":
            out.append(item)
            continue
        allowed = rest[0]
        parts = _parts(item)
        if _level(item) < allowed:
            parts = [("text", "(")] + parts + [("text", ")")]
        work.extend(reversed(parts))
    return "".join(out)


def _parts(e) -> list[tuple]:
    """The pieces of one node: fixed text and child nodes with the level each may hold."""
    if isinstance(e, ast.Num):
        return [("text", _number(e.value))]
    if isinstance(e, ast.Ref):
        return [("text", e.name)]
    if isinstance(e, ast.Index):
        return [("node", e.base, _ATOM), ("text", "["), ("node", e.index, _IF), ("text", "]")]
    if isinstance(e, ast.Matrix):
        parts = [("text", "[")]
        for r, row in enumerate(e.rows):
            if r:
                parts.append(("text", "; "))
            for i, a in enumerate(row):
                if i:
                    parts.append(("text", ", "))
                parts.append(("node", a, _IF))
        return parts + [("text", "]")]
    if isinstance(e, ast.Call):
        parts: list[tuple] = [("text", f"{e.func}(")]
        for i, a in enumerate(e.args):
            if i:
                parts.append(("text", ", "))
            parts.append(("node", a, _IF))
        return parts + [("text", ")")]
    if isinstance(e, ast.BinOp):
        left, right = _operand_levels(e)
        sep = "^" if e.op == "^" else f" {e.op} "
        return [("node", e.left, left), ("text", sep), ("node", e.right, right)]
    if isinstance(e, ast.UnaryOp):
        if e.op == "not":
            return [("text", "not "), ("node", e.operand, _NOT)]
        return [("text", "-"), ("node", e.operand, _UNARY)]
    if isinstance(e, ast.IfExpr):
        return [("text", "if "), ("node", e.cond, _IF), ("text", " then "), ("node", e.then, _IF),
                ("text", " else "), ("node", e.orelse, _IF)]
    raise TypeError(f"not an expression: {e!r}")


def _dims(dims) -> str:
    """`[3]`, `[3, 3]`, or nothing for a scalar."""
    return f"[{', '.join(map(str, dims))}]" if dims else ""


def _doc(doc: str) -> str:
    return f' "{doc}"' if doc else ""


def _display(decl) -> str:
    """` display "UNIT"` of a parameter or output that declares a display unit (inputs have none)."""
    display = getattr(decl, "display", "")
    return f' display "{display}"' if display else ""


def _args(args: list[ast.Arg]) -> str:
    return ", ".join(f"{a.name} = {format_expr(a.expr)}" for a in args)


def format_model(m: ast.ModelDef) -> str:
    lines = [f"model {m.name}{_doc(m.doc)}"]
    lines += [f"  import {'.'.join(i.path)}{'.*' if i.wildcard else ''};" for i in m.imports]
    for kind, decls in (("parameter", m.params), ("input", m.inputs)):
        for d in decls:
            value = f" = {format_expr(d.default)}" if d.default is not None else ""
            dims = _dims(getattr(d, "dims", ()))
            lines.append(f"  {kind} {d.name}{dims}{value}{_doc(d.doc)}{_display(d)};")
    for t in m.tables:
        rows = "; ".join(", ".join(_number(v) for v in row) for row in t.rows)
        lines.append(f"  table {t.name} = [{rows}]{_doc(t.doc)};")
    lines += [f"  port {p.name}{_dims((p.size,) if p.size != 1 else ())}{_doc(p.doc)};" for p in m.ports]
    for el in m.elements:
        args = f"({_args(el.args)})" if el.args else ""
        size = _dims((el.size,) if el.size is not None else ())
        lines.append(f"  {el.type_name} {el.name}{size}{args}{_doc(el.doc)};")
    lines += [f"  bond{_dims((b.size,) if b.size else ())} {format_expr(b.src)} -> {format_expr(b.dst)};"
              for b in m.bonds]
    lines += [f"  output {o.name} = {format_expr(o.expr)}{_doc(o.doc)}{_display(o)};" for o in m.outputs]
    if m.experiment is not None:
        lines.append(f"  experiment({_args(m.experiment.args)});")
    lines.append(f"end {m.name};")
    return "\n".join(lines)


def format_source(sf: ast.SourceFile) -> str:
    """The whole file as .bg text, one blank line between models."""
    return "\n\n".join(format_model(m) for m in sf.models) + "\n"
