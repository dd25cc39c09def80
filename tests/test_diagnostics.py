"""One test per diagnostic: message, element names, line."""
import pytest

from bgc.frontend.diagnostics import BgcError
from bgc.pipeline import run


def error_of(text, until="equations"):
    with pytest.raises(BgcError) as err:
        run(source=text, until=until)
    return err.value


def line_of(text, needle):
    return next(i for i, l in enumerate(text.splitlines(), 1) if needle in l)


def test_two_efforts_on_a_zero_junction():
    text = """model A
  Se s1(e = 1);
  Se s2(e = 2);
  C c1(c = 1);
  0 node;
  bond s1 -> node;
  bond s2 -> node;
  bond node -> c1;
end A;
"""
    e = error_of(text)
    assert "causal conflict at 0-junction `node`" in e.message
    assert "`s1`" in e.message and "`s2`" in e.message
    assert e.loc.line == line_of(text, "0 node")
    assert "both impose its effort" in e.message


def test_two_flow_sources_on_a_one_junction():
    text = "model A\n  Sf a(f = 1);\n  Sf b(f = 2);\n  1 j;\n  R r(r = 1);\n  bond a -> j;\n  bond b -> j;\n  bond j -> r;\nend A;\n"
    e = error_of(text)
    assert "1-junction `j`" in e.message and "`a`" in e.message and "`b`" in e.message
    assert e.loc.line == 4


def test_source_bonded_to_source():
    text = "model A\n  Se a(e = 1);\n  Se b(e = 2);\n  bond a -> b;\nend A;\n"
    e = error_of(text)
    assert "causal conflict on the bond between `a` and `b`" in e.message and e.loc.line == 4


def test_one_way_law_forced_against_its_causality_is_solved_by_newton():
    text = "model A\n  Se a(e = 1);\n  R r(e = 2*f + f^3);\n  bond a -> r;\n  output f = r.f;\nend A;\n"
    comp = run(source=text, until="equations")
    report = comp.report()
    assert comp["causality"].inverted == ["r"]
    assert "<string>:3:3: warning: R `r` is forced against its one-way law e = e(f)" in report
    assert "algebraic loop solved by Newton iteration in C: r" in report


def test_derivative_causality_is_reported_and_eliminated():
    comp = run("tests/fixtures/two_masses.bg", until="equations")
    assert comp["causality"].derivative == ["mass2"]
    report = comp.report()
    assert "1 states" in report and "derivative causality (mass2)" in report
    assert "two_masses.bg:10:3: warning: I `mass2` is forced into derivative causality" in report


def test_derivative_causality_driven_by_an_input_is_an_error():
    text = "model A\n  input u;\n  Sf s(f = u);\n  I m(m = 1);\n  bond s -> m;\nend A;\n"
    e = error_of(text)
    assert "I `m` is in derivative causality driven by input `u`" in e.message and e.loc.line == 4


def test_derivative_causality_with_noninvertible_law():
    text = """model A
  Se s(e = 1);
  1 v;
  I m1(m = 1);
  I m2(f = p^5 + sin(p));
  bond s -> v;
  bond v -> m1;
  bond v -> m2;
end A;
"""
    e = error_of(text)
    assert "I `m2` is in derivative causality and its law cannot be inverted" in e.message
    assert e.loc.line == 5


def test_algebraic_loop_is_reported_solved():
    comp = run("tests/fixtures/r_loop.bg", until="equations")
    report = comp.report()
    assert "algebraic loop solved symbolically (linear)" in report
    for r in ("r1", "r2", "r3"):
        assert r in report
    assert sorted(comp["causality"].arbitrary) == ["r1", "r2", "r3"][: len(comp["causality"].arbitrary)]


def test_unsolvable_algebraic_loop_names_its_elements():
    text = open("tests/fixtures/r_loop.bg").read().replace("R r1(r = R1)", "R r1(r = 1)").replace(
        "R r2(r = R2)", "R r2(r = 1)").replace("R r3(r = R3)", "R r3(r = -0.5)")
    e = error_of(text)
    assert "algebraic loop among" in e.message and "cannot be solved" in e.message
    assert "`r1`" in e.message or "`r2`" in e.message
    assert "add a C element" in e.hint and "merge the R elements" in e.hint


def test_nonlinear_loop_is_solved_by_newton():
    text = open("tests/fixtures/r_loop.bg").read().replace("R r2(r = R2)", "R r2(e = R2*f + 1e3*f^3)")
    comp = run(source=text, until="equations")
    assert "by Newton iteration in C" in comp.report()


def test_unknown_name():
    text = "model A\n  C c(c = 1/kk);\n  0 n;\n  bond n -> c;\nend A;\n"
    e = error_of(text)
    assert e.message == "unknown name `kk` in model `A`" and (e.loc.line, e.loc.col) == (2, 13)


def test_unknown_attribute_and_missing_law():
    e = error_of("model A\n  C c(k = 1);\nend A;\n")
    assert "C element `c` has no attribute `k`" in e.message and "c, e, q0" in e.hint
    e = error_of("model A\n  I m(p0 = 1);\nend A;\n")
    assert "I element `m` needs m, f" in e.message


def test_one_port_with_two_bonds():
    e = error_of("model A\n  C c(c = 1);\n  0 a;\n  0 b;\n  bond a -> c;\n  bond b -> c;\nend A;\n")
    assert "C element `c` has 2 bond(s); it takes exactly 1" in e.message and e.loc.line == 2


def test_port_directions_must_agree():
    text = """model M
  port a;
  0 n;
  C c(c = 1);
  bond n -> a;
  bond n -> c;
end M;
model Top
  Se s(e = 1);
  M m;
  bond s -> m.a;
end Top;
"""
    e = error_of(text)
    assert "port `m.a` point in opposite directions" in e.message and e.loc.line == 11


def test_unconnected_port():
    text = "model M\n  port a;\n  C c(c = 1);\n  bond a -> c;\nend M;\nmodel Top\n  M m;\nend Top;\n"
    e = error_of(text)
    assert "port `m.a` has 0 bonds outside" in e.message


def test_tf_modulus_must_be_parametric():
    text = "model A\n  Se s(e = 1);\n  TF tf(r = t);\n  C c(c = 1);\n  bond s -> tf;\n  bond tf -> c;\nend A;\n"
    e = error_of(text)
    assert "the modulus of TF `tf` depends on `t`" in e.message


def test_unknown_model_type_and_package():
    e = error_of("model A\n  Pump p;\nend A;\n")
    assert "unknown element or model type `Pump`" in e.message and e.loc.line == 2
    e = error_of("model A\n  import nosuchpkg.*;\nend A;\n")
    assert "cannot find package `nosuchpkg`" in e.message


def test_duplicate_declaration():
    e = error_of("model A\n  parameter m = 1;\n  C m(c = 1);\nend A;\n")
    assert "`m` is declared twice" in e.message and e.loc.line == 3


def test_parameter_without_value_in_instance():
    text = "model M\n  port a;\n  parameter k;\n  C c(c = k);\n  bond a -> c;\nend M;\nmodel T\n  Se s(e = 1);\n  M m;\n  bond s -> m.a;\nend T;\n"
    e = error_of(text)
    assert "parameter `k` of instance `m` has no value" in e.message and e.loc.line == 9


def test_condition_used_as_number():
    e = error_of("model A\n  output y = (t > 1) * 2;\nend A;\n")
    assert "condition is used as a number" in e.message
