"""Type check of the expressions of a model on the AST: each is a number or a condition.

The language reference (docs/language.md) keeps the two apart: a comparison is not a number.
Parameters, inputs, attributes, modifiers, outputs and experiment settings take numbers, and so
do arithmetic, comparisons and function arguments; `if` and `and`/`or`/`not` take conditions,
which only comparisons and `and`/`or`/`not` give.  A mix-up is one located error here, before
sympy sees it (sympy turned `1 < 2` into the number 1, and `C c(c = 1 < 2)` into a TypeError).
Number literals too large for a double (`1e400` reads as infinity) are refused here as well.
Every ill-typed expression of a model is reported, each at its first mix-up.

The walk uses an explicit stack, so deeply nested expressions need no Python recursion.
"""
from __future__ import annotations

import math

from ..middle.elements import KINDS
from . import ast
from ..diagnostics import BgcError, ErrorCollector, source_line

NUMBER, CONDITION = "number", "condition"
_COMPARISONS = ("<", "<=", ">", ">=", "==", "!=")
_LOGIC = ("and", "or")
_AS_NUMBER_HINT = "a comparison gives true/false, not a number: write `if C then A else B`"
_AS_CONDITION_HINT = "compare it to get a condition, e.g. `x > 0` or `x != 0`"


def check_model(m: ast.ModelDef) -> None:
    """Check every expression of a model definition; raise all mix-ups (one `BgcErrors` for several)."""
    errors = ErrorCollector()
    for _, found in declaration_errors(m):
        for e in found:
            errors.add(e)
    errors.raise_if_any()


def declaration_errors(m: ast.ModelDef) -> list[tuple[object, list[BgcError]]]:
    """(expression, its errors) for each ill-typed expression of a model definition, in the
    order of the declarations.  Every ill-typed expression is reported, each once, at its first
    mix-up: the mix-ups within one expression usually are one mistake (`not 3` used as a number
    is a number under `not` and a condition used as a number)."""
    found = []
    for expr, context in _expressions(m):
        error = expression_error(expr, context)
        if error is not None:
            found.append((expr, [error]))
    return found


def _expressions(m: ast.ModelDef):
    """(expression, what it is) for every expression of a model definition that must be a number."""
    for p in m.params:
        if p.default is not None:
            yield p.default, f"parameter `{p.name}`"
    for i in m.inputs:
        if i.default is not None:
            yield i.default, f"the default of input `{i.name}`"
    for el in m.elements:
        for a in el.args:
            what = f"attribute `{a.name}` of {el.type_name} `{el.name}`" if el.type_name in KINDS \
                else f"modifier `{a.name}` of `{el.name}`"
            yield a.expr, what
    for o in m.outputs:
        yield o.expr, f"output `{o.name}`"
    for a in (m.experiment.args if m.experiment else []):
        yield a.expr, f"experiment setting `{a.name}`"


def check_number(expr, context: str) -> None:
    """Raise a located BgcError unless `expr` is a number made of well-typed parts."""
    error = expression_error(expr, context)
    if error is not None:
        raise error


def expression_error(expr, context: str) -> BgcError | None:
    """The located error of an expression that must be a number, None if it is well-typed: the
    first part that is a condition where a number belongs or the other way round, or a literal
    too large for a double.

    `context` names what the expression is ("parameter `k`"), for the message.  Operands are
    checked before their operator (`not 3` is reported at the 3), left before right."""
    stack = [(expr, NUMBER, context, False)]
    while stack:
        node, need, where, operands_checked = stack.pop()
        if not operands_checked:
            stack.append((node, need, where, True))
            stack.extend((op, op_need, op_where, False) for op, op_need, op_where in reversed(_operands(node)))
            continue
        if kind_of(node) != need:
            return _mismatch(node, need, where)
        if isinstance(node, ast.Num) and not math.isfinite(node.value):
            return BgcError(f"the number `{_literal_text(node)}` is too large for a double", node.loc,
                            hint="doubles end at about 1.8e308; rescale the model's units")
    return None


def kind_of(e) -> str:
    """NUMBER or CONDITION: what an expression gives, from its top node alone."""
    if isinstance(e, ast.BinOp) and (e.op in _COMPARISONS or e.op in _LOGIC):
        return CONDITION
    if isinstance(e, ast.UnaryOp) and e.op == "not":
        return CONDITION
    return NUMBER


def _operands(e) -> list[tuple[object, str, str]]:
    """(operand, what it must be, where it stands) for each operand of a node."""
    if isinstance(e, ast.BinOp):
        need = CONDITION if e.op in _LOGIC else NUMBER
        where = f"`{e.op}`" if e.op in _LOGIC else f"an operand of `{e.op}`"
        return [(e.left, need, where), (e.right, need, where)]
    if isinstance(e, ast.UnaryOp):
        if e.op == "not":
            return [(e.operand, CONDITION, "`not`")]
        return [(e.operand, NUMBER, f"an operand of `{e.op}`")]
    if isinstance(e, ast.IfExpr):
        return [(e.cond, CONDITION, "`if`"), (e.then, NUMBER, "a branch of `if`"),
                (e.orelse, NUMBER, "a branch of `if`")]
    if isinstance(e, ast.Call):
        return [(a, NUMBER, f"an argument of `{e.func}`") for a in e.args]
    if isinstance(e, ast.Index):
        return [(e.base, NUMBER, "an indexed value"), (e.index, NUMBER, "an index")]
    if isinstance(e, ast.Matrix):
        return [(a, NUMBER, "an entry of a vector or matrix") for row in e.rows for a in row]
    return []


def _mismatch(node, need: str, where: str) -> BgcError:
    if need == NUMBER:
        return BgcError(f"a condition is used as a number in {where}: `{node.op}` gives true or false",
                        node.loc, hint=_AS_NUMBER_HINT)
    return BgcError(f"{_describe(node)} is a number, but {where} needs a condition", node.loc,
                    hint=_AS_CONDITION_HINT)


def _describe(node) -> str:
    """A short name of a number expression for a message (the whole text may be huge)."""
    if isinstance(node, ast.Num):
        return f"`{_literal_text(node)}`"
    if isinstance(node, ast.Ref):
        return f"`{node.name}`"
    if isinstance(node, ast.Call):
        return f"`{node.func}(...)`"
    if isinstance(node, ast.Index):
        return f"`{ast.format_expr(node)}`"
    if isinstance(node, ast.Matrix):
        return "a vector or matrix literal"
    if isinstance(node, ast.IfExpr):
        return "the result of `if`"
    return f"the result of `{node.op}`"


def _literal_text(num: ast.Num) -> str:
    """The literal as written in the source (its float value may be inf)."""
    line = source_line(num.loc) if num.loc.line else None
    if line is None:
        return repr(num.value)
    start = end = max(num.loc.col - 1, 0)
    while end < len(line) and (line[end].isdigit() or line[end] in ".eE"
                               or (line[end] in "+-" and end > start and line[end - 1] in "eE")):
        end += 1
    return line[start:end] or repr(num.value)
