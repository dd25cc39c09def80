"""The source printer round-trips, and the AST edits make the models they say."""
import dataclasses
from pathlib import Path

import pytest

import bgc
from bgc.frontend import ast, edit
from bgc.diagnostics import Loc
from bgc.frontend.parser import parse_file, parse_source
from bgc.frontend.printer import format_expr, format_source

from ..conftest import ROOT

ALL_MODELS = sorted(p for p in ROOT.rglob("*.bg") if ".venv" not in p.parts and "build" not in p.parts)


def without_locations(node):
    """The tree as plain values, every Loc dropped: two parses of one model compare equal."""
    if isinstance(node, Loc):
        return None
    if dataclasses.is_dataclass(node):
        return (type(node).__name__,) + tuple(without_locations(getattr(node, f.name))
                                              for f in dataclasses.fields(node) if f.name not in ("loc", "path"))
    if isinstance(node, (list, tuple)):
        return tuple(without_locations(x) for x in node)
    return node


def test_every_model_file_is_found():
    assert len(ALL_MODELS) >= 20
    assert ROOT / "machines" / "excavator_hx60w.bg" in ALL_MODELS


@pytest.mark.parametrize("path", ALL_MODELS, ids=lambda p: str(p.relative_to(ROOT)))
def test_format_source_round_trips(path):
    tree = parse_file(path)
    text = format_source(tree)
    again = parse_source(text, "<printed>")
    assert without_locations(again) == without_locations(tree)
    assert format_source(again) == text               # printing is a fixed point


@pytest.mark.parametrize("source", [
    "a - (b - c)", "(a - b) - c", "a / (b * c)", "-a^2", "(-a)^2", "a^b^c", "(a^b)^c", "2^-x",
    "not (a < b) and c > d or e == f", "(a or b) and c", "a or b and c", "-(a + b)", "a * -b",
    "if a < b then (if c > d then 1 else 2) else 3", "(if a < 1 then 1 else 2) + 1",
    "f(a, b + 1, if x > 0 then 1 else 0)", "1e+20 * 2.5e-07", "a - -b",
])
def test_expressions_keep_their_tree(source):
    text = f"model A\n  output y = {source};\nend A;\n"
    tree = parse_source(text, "<e>")
    printed = format_expr(tree.models[0].outputs[0].expr)
    again = parse_source(f"model A\n  output y = {printed};\nend A;\n", "<e>")
    assert without_locations(again) == without_locations(tree)


def test_deep_expressions_print_without_recursion():
    e = ast.Ref(("x",), Loc("<t>"))
    for _ in range(5000):
        e = ast.BinOp("-", ast.Num(1.0, Loc("<t>")), e, Loc("<t>"))
    text = format_expr(e)
    assert text.count("(") == 4999 and text.startswith("1 - (1 - (")


BASE = """model Mass
  input F = 0;
  parameter m = 2.0 "kg";
  Se force(e = F);
  1 v;
  I mass(m = m);
  bond force -> v;
  bond v -> mass;
  output x = v.x "m";
end Mass;
"""


def test_edits_add_a_damper_and_replace_an_input():
    tree = parse_source(BASE, "<base>")
    m = edit.find_model(tree, "Mass")
    edit.add_param(m, "b", 4.0, "N s/m, added")
    edit.add_element(m, "R", "damper", {"r": "b"})
    edit.add_bond(m, "v", "damper")
    assert edit.replace_uses(m, "F", edit.call("max", edit.ref("F"), edit.number(0.5))) == 1
    edit.set_modifier(m, "mass", "m", 1.0)
    text = format_source(tree)
    assert "R damper(r = b);" in text and "bond v -> damper;" in text
    assert "Se force(e = max(F, 0.5));" in text and "input F = 0;" in text and "I mass(m = 1);" in text
    model = bgc.compile(source=text)
    r = model.simulate(t_end=1.0, dt=0.5, inputs={"F": 0.0}, rtol=1e-10, atol=1e-12)
    # m = 1, b = 4, force 0.5: v(t) = F/b (1 - exp(-b t / m))
    import math

    assert r["v.x"][-1] == pytest.approx(0.125 * (1.0 - (1 - math.exp(-4.0)) / 4.0), rel=1e-6)


def test_edits_refuse_a_name_that_is_taken():
    m = edit.find_model(parse_source(BASE, "<base>"), "Mass")
    with pytest.raises(bgc.BgcError, match="already declared"):
        edit.add_element(m, "C", "mass")


def test_an_edited_tree_compiles_as_it_is():
    """Issue 9.2: `compile(tree=...)` takes the edited tree (no text in between), bonds may name an
    instance's port (`fr.a`), and compiling leaves the tree as it was."""
    import math

    tree = parse_source(BASE, "<base>")
    m = edit.find_model(tree, "Mass")
    edit.add_element(m, "effects.ViscousFriction", "fr", {"b": 4.0})
    edit.add_bond(m, "v", "fr.a")
    edit.replace_uses(m, "F", edit.number(0.5))
    edit.set_modifier(m, "mass", "m", 1.0)
    before = without_locations(tree)
    model = bgc.compile(tree=tree)
    assert without_locations(tree) == before
    assert "fr.b" in model.parameters and model.parameters["fr.b"] == 4.0
    r = model.simulate(t_end=1.0, dt=0.5, rtol=1e-10, atol=1e-12)
    assert r["x"][-1] == pytest.approx(0.125 * (1.0 - (1 - math.exp(-4.0)) / 4.0), rel=1e-6)
    with pytest.raises(TypeError, match="exactly one"):
        bgc.compile(source=BASE, tree=tree)
    with pytest.raises(TypeError, match="SourceFile"):
        bgc.compile(tree=BASE)
