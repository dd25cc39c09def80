"""The parser accepts the language of the core issue exactly as written."""
import pytest

from bgc.frontend import ast
from bgc.diagnostics import BgcError
from bgc.frontend.parser import parse_source

ISSUE_EXAMPLE = '''
// line comment; /* block comment */
model MassSpringDamper "doc string"
  import hydraulics.*;            // or: import hydraulics.Cylinder;  (search path: the file's folder, libraries/, $BGC_PATH)
  parameter m = 2.0 "kg";
  parameter k = 200.0 "N/m";
  parameter b = 3.0 "N s/m";
  input F "N";                     // supplied at run time: constant or sampled time series
  table pq = [0, 1e-3; 2e7, 0.9e-3];   // rows x, y; interp(pq, x) interpolates linearly, clamps at the ends

  Se force(e = F);
  I  mass(m = m);                  // linear: f = p/m;  nonlinear: I name(f = EXPR)  (EXPR of p)
  C  spring(c = 1/k, q0 = 0.0);    // linear: e = q/c;  nonlinear: C name(e = EXPR)  (EXPR of q)
  R  damper(r = b);                // linear: e = r*f, either causality
  1  v(x0 = 0.0);                  // 1-junction (common flow); 0 name; is a 0-junction (common effort)

  bond force -> v;                 // power direction; chains allowed: bond a -> b -> c;
  bond v -> mass;
  bond v -> spring;
  bond v -> damper;

  output x = spring.q;             // any expression of parameters, inputs, t, and el.e el.f el.q el.p
  output pos = v.x;                // v.x: the displacement of a 1-junction, the integral of its flow
                                   // (a state added only when referenced; x0 sets its start value)
  output vel = mass.f;
  experiment(t_end = 10, dt = 0.01);   // defaults for simulate
end MassSpringDamper;
'''


def test_issue_example_parses_exactly():
    sf = parse_source(ISSUE_EXAMPLE, "issue.bg")
    (m,) = sf.models
    assert m.name == "MassSpringDamper" and m.doc == "doc string"
    assert [i.path for i in m.imports] == [("hydraulics",)] and m.imports[0].wildcard
    assert [p.name for p in m.params] == ["m", "k", "b"]
    assert m.params[1].default.value == 200.0 and m.params[1].doc == "N/m"
    assert m.tables[0].rows == [[0.0, 1e-3], [2e7, 0.9e-3]]
    assert [(e.type_name, e.name) for e in m.elements] == [
        ("Se", "force"), ("I", "mass"), ("C", "spring"), ("R", "damper"), ("1", "v")]
    assert [(b.src.name, b.dst.name) for b in m.bonds] == [
        ("force", "v"), ("v", "mass"), ("v", "spring"), ("v", "damper")]
    assert [o.name for o in m.outputs] == ["x", "pos", "vel"]
    assert {a.name: a.expr.value for a in m.experiment.args} == {"t_end": 10.0, "dt": 0.01}
    assert m.elements[1].loc.line == 12 and m.elements[1].loc.col == 3


def test_bond_chain_and_precedence():
    sf = parse_source("model A 0 a; 1 b; 0 c; bond a -> b -> c; output y = -2^2 + 3*4/2 - 1; end A;")
    m = sf.models[0]
    assert [(b.src.name, b.dst.name) for b in m.bonds] == [("a", "b"), ("b", "c")]
    y = m.outputs[0].expr
    assert ast.format_expr(y) == "(((-(2.0 ^ 2.0)) + ((3.0 * 4.0) / 2.0)) - 1.0)"


def test_if_and_logic():
    sf = parse_source("model A output y = if t > 1 and not t >= 3 or t == 0 then 1 else 0; end A;")
    assert ast.format_expr(sf.models[0].outputs[0].expr).startswith("(if (((t > 1.0) and (not (t >= 3.0))) or")


def test_import_single_model():
    sf = parse_source("model A import hydraulics.Orifice; end A;")
    imp = sf.models[0].imports[0]
    assert imp.path == ("hydraulics", "Orifice") and not imp.wildcard


def test_syntax_error_has_location():
    with pytest.raises(BgcError) as err:
        parse_source("model A\n  parameter m = 2.0\n  I mass(m = m);\nend A;\n", "bad.bg")
    e = err.value
    assert (e.loc.file, e.loc.line, e.loc.col) == ("bad.bg", 3, 3)
    text = e.format()
    assert text.startswith("bad.bg:3:3: error: unexpected 'I'")
    assert "    3 |   I mass(m = m);" in text and "\n      |   ^" in text


def test_end_name_must_match():
    with pytest.raises(BgcError) as err:
        parse_source("model A\nend B;\n", "x.bg")
    assert err.value.loc.line == 2 and "closes model `A`" in err.value.message


def test_unexpected_end_of_file():
    with pytest.raises(BgcError) as err:
        parse_source("model A\n  0 a;\n", "x.bg")
    assert "unexpected end of file" in err.value.message and err.value.loc.line == 2


def test_a_unicode_name_is_an_error_with_a_hint():
    """`parameter kä = 2;` stopped at `unexpected character 'ä'` with no word on what names may hold."""
    with pytest.raises(BgcError) as err:
        parse_source('model A "Behälter"\n  parameter kä = 2.0 "N/m";\nend A;\n', "x.bg")
    e = err.value
    assert e.message == "unexpected character 'ä'" and (e.loc.line, e.loc.col) == (2, 14)
    assert "ASCII" in e.hint and "doc strings" in e.hint
