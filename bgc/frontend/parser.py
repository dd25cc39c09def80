"""Parse .bg source text into the AST (`SourceFile`) with lark's LALR parser."""
from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import lark
from lark import Token, Transformer_NonRecursive, v_args

from ..resources import grammar_path
from . import ast
from .diagnostics import BgcError, Loc, register_source


_TOKEN_NAMES = {
    "SEMICOLON": "';'", "LPAR": "'('", "RPAR": "')'", "EQUAL": "'='", "NAME": "a name",
    "NUMBER": "a number", "STRING": "a doc string", "COMMA": "','", "__ANON_0": "'->'",
    "RSQB": "']'", "LSQB": "'['", "DOT": "'.'", "END": "'end'",
}


@lru_cache(maxsize=1)
def _parser() -> lark.Lark:
    return lark.Lark(grammar_path().read_text(), parser="lalr", propagate_positions=True,
                     maybe_placeholders=True)


def parse_file(path: str | Path) -> ast.SourceFile:
    """Read a .bg file as UTF-8 (a leading byte order mark is allowed) and parse it."""
    path = str(path)
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise BgcError(f"cannot read model file: {exc.strerror}", Loc(path)) from None
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise _not_utf8(path, data, exc) from None
    return parse_source(text, path)


def _not_utf8(path: str, data: bytes, exc: UnicodeDecodeError) -> BgcError:
    """The error for a file that is not UTF-8, at the line and column of the first bad byte."""
    line_start = data.rfind(b"\n", 0, exc.start) + 1
    line = data.count(b"\n", 0, exc.start) + 1
    col = len(data[line_start:exc.start].decode("utf-8", "replace")) + 1
    register_source(path, data.decode("utf-8", "replace"))   # so that the line can be quoted
    return BgcError(f"the file is not valid UTF-8 text: byte 0x{data[exc.start]:02x} cannot be decoded",
                    Loc(path, line, col), hint="save the file as UTF-8 (most editors have an encoding option)")


def parse_source(text: str, path: str = "<string>") -> ast.SourceFile:
    """Source text -> SourceFile; syntax errors become BgcError with a location."""
    register_source(path, text)
    try:
        tree = _parser().parse(text)
    except lark.UnexpectedCharacters as exc:
        raise BgcError(f"unexpected character {text[exc.pos_in_stream]!r}",
                       Loc(path, exc.line, exc.column)) from None
    except lark.UnexpectedToken as exc:
        tok = exc.token
        if tok.type == "$END":
            lines = text.splitlines() or [""]
            loc = Loc(path, len(lines), len(lines[-1]) + 1)
            raise BgcError("unexpected end of file", loc,
                           hint="is an `end NAME;` or a ';' missing?") from None
        expected = sorted(_TOKEN_NAMES.get(t, repr(t)) for t in exc.expected if not t.startswith("__"))
        hint = ("expected " + ", ".join(expected[:6])) if expected else None
        raise BgcError(f"unexpected {tok.value!r}", Loc(path, tok.line, tok.column), hint=hint) from None
    try:
        sf = _ToAst(path).transform(tree)
    except lark.exceptions.VisitError as exc:
        if isinstance(exc.orig_exc, BgcError):
            raise exc.orig_exc from None
        raise
    ast.check_nesting(sf)
    return sf


def _doc(tok) -> str:
    return tok[1:-1] if tok is not None else ""


@v_args(meta=True)
class _ToAst(Transformer_NonRecursive):
    """lark tree -> ast dataclasses, every node with its Loc.  Non-recursive: generated models
    nest expressions and chain sums far deeper than Python's recursion limit."""

    def __init__(self, path: str):
        super().__init__()
        self.path = path

    def _loc(self, meta) -> Loc:
        return Loc(self.path, getattr(meta, "line", 0), getattr(meta, "column", 0))

    def _tokloc(self, tok: Token) -> Loc:
        return Loc(self.path, tok.line, tok.column)

    # ---- expressions
    def number(self, meta, c):
        return ast.Num(float(c[0]), self._tokloc(c[0]))

    def ref(self, meta, c):
        return ast.Ref(tuple(str(t) for t in c), self._tokloc(c[0]))

    def call(self, meta, c):
        args = [a for a in c[1:] if a is not None]
        return ast.Call(str(c[0]), args, self._tokloc(c[0]))

    def binary(self, meta, c):
        node = c[0]
        for op, rhs in zip(c[1::2], c[2::2]):
            node = ast.BinOp(str(op), node, rhs, self._tokloc(op))
        return node

    def compare(self, meta, c):
        if len(c) == 1:
            return c[0]
        op = {"<>": "!="}.get(str(c[1]), str(c[1]))
        return ast.BinOp(op, c[0], c[2], self._tokloc(c[1]))

    def pow_op(self, meta, c):
        if len(c) == 1 or c[1] is None:
            return c[0]
        return ast.BinOp("^", c[0], c[1], self._loc(meta))

    def _logic(self, op, meta, c):
        node = c[0]
        for rhs in c[1:]:
            node = ast.BinOp(op, node, rhs, self._loc(meta))
        return node

    def or_op(self, meta, c):
        return self._logic("or", meta, c)

    def and_op(self, meta, c):
        return self._logic("and", meta, c)

    def not_op(self, meta, c):
        return ast.UnaryOp("not", c[0], self._loc(meta))

    def neg(self, meta, c):
        return ast.UnaryOp("-", c[0], self._loc(meta))

    def if_expr(self, meta, c):
        return ast.IfExpr(c[0], c[1], c[2], self._loc(meta))

    # ---- declarations
    def arg(self, meta, c):
        return ast.Arg(str(c[0]), c[1], self._tokloc(c[0]))

    def import_all(self, meta, c):
        return True

    def import_stmt(self, meta, c):
        wildcard = bool(c) and c[-1] is True
        names = tuple(str(t) for t in c if isinstance(t, Token))
        return ast.Import(names, wildcard, self._loc(meta))

    def param_decl(self, meta, c):
        return ast.Param(str(c[0]), c[1], _doc(c[2]), self._tokloc(c[0]))

    def input_decl(self, meta, c):
        return ast.Input(str(c[0]), c[1], _doc(c[2]), self._tokloc(c[0]))

    def signed_number(self, meta, c):
        value = float(c[1])
        return -value if c[0] == "-" else value

    def table_row(self, meta, c):
        return list(c)

    def table_decl(self, meta, c):
        rows = [r for r in c[1:-1] if isinstance(r, list)]
        return ast.Table(str(c[0]), rows, _doc(c[-1]), self._tokloc(c[0]))

    def port_decl(self, meta, c):
        doc = _doc(c[-1])
        return [ast.Port(str(t), doc, self._tokloc(t)) for t in c[:-1]]

    def output_decl(self, meta, c):
        return ast.Output(str(c[0]), c[1], _doc(c[2]), self._tokloc(c[0]))

    def bond_stmt(self, meta, c):
        return [ast.Bond(a, b, a.loc) for a, b in zip(c, c[1:])]

    def experiment_stmt(self, meta, c):
        return ast.Experiment([a for a in c if a is not None], self._loc(meta))

    def elem_type(self, meta, c):
        return (".".join(str(t) for t in c), self._tokloc(c[0]))

    def element_decl(self, meta, c):
        (type_name, loc), name = c[0], c[1]
        args = [a for a in c[2:] if isinstance(a, ast.Arg)]
        return ast.Element(type_name, str(name), args, _doc(c[-1]), loc)

    def model_def(self, meta, c):
        name, doc, items, end_name = c[0], c[1], c[2:-1], c[-1]
        loc = self._tokloc(name)
        if str(end_name) != str(name):
            raise BgcError(f"`end {end_name};` closes model `{name}`", self._tokloc(end_name),
                           hint=f"write `end {name};`")
        model = ast.ModelDef(str(name), _doc(doc), loc)
        for item in items:
            for node in (item if isinstance(item, list) else [item]):
                _add_item(model, node)
        return model

    def start(self, meta, c):
        return ast.SourceFile(self.path, list(c))


_ITEM_LISTS = {ast.Import: "imports", ast.Param: "params", ast.Input: "inputs", ast.Table: "tables",
               ast.Port: "ports", ast.Output: "outputs", ast.Bond: "bonds", ast.Element: "elements"}


def _add_item(model: ast.ModelDef, node) -> None:
    if node is None:
        return
    if isinstance(node, ast.Experiment):
        if model.experiment is not None:
            raise BgcError("a model has at most one experiment(...)", node.loc)
        model.experiment = node
        return
    getattr(model, _ITEM_LISTS[type(node)]).append(node)
