"""Equations on small graphs built in the test: the sorting (Tarjan's components), the tearing of
algebraic loops, and each kind's defining equations (the builders named by the registry)."""
import sympy as sp

from bgc.middle.causality import assign_causality
from bgc.middle.equations import BUILDERS, NewtonBlock, _sccs, _tear, derive_equations
from bgc.diagnostics import Loc
from bgc.middle.graph import FlatOutput
from bgc.middle.symbols import sym
from tests.middle.small_graphs import graph


def _acyclic_in_order(order: list, deps: dict, tears: list) -> bool:
    """Does every variable of `order` come after the non-torn variables it depends on?"""
    seen = set()
    for v in order:
        if any(w in order and w not in seen and w not in tears for w in deps[v]):
            return False
        seen.add(v)
    return True


# ---- _sccs --------------------------------------------------------------------------------
def test_sccs_gives_components_dependencies_first():
    deps = {"a": ["b"], "b": ["c"], "c": ["a", "d"], "d": [], "e": ["d", "a"], "f": ["f"]}
    assert _sccs(list(deps), deps) == [["d"], ["a", "b", "c"], ["e"], ["f"]]


def test_sccs_of_an_acyclic_chain_is_its_reverse_order_one_by_one():
    deps = {"x3": ["x2"], "x2": ["x1"], "x1": ["x0"], "x0": []}
    assert _sccs(list(deps), deps) == [["x0"], ["x1"], ["x2"], ["x3"]]


def test_sccs_of_two_cycles_joined_one_way():
    deps = {"a": ["b"], "b": ["a", "c"], "c": ["d"], "d": ["c"]}
    assert _sccs(list(deps), deps) == [["c", "d"], ["a", "b"]]


def test_sccs_handles_a_long_chain_without_recursion():
    n = 20000
    deps = {i: [i - 1] if i else [] for i in range(n)}
    comps = _sccs(list(reversed(range(n))), deps)
    assert comps == [[i] for i in range(n)]


# ---- _tear --------------------------------------------------------------------------------
def test_tear_of_a_three_cycle_tears_one_variable():
    deps = {"x": ["y"], "y": ["z"], "z": ["x"]}
    tears, order = _tear(["x", "y", "z"], deps)
    assert (tears, order) == (["x"], ["z", "y"])
    assert _acyclic_in_order(order, deps, tears)


def test_tear_of_a_complete_triangle_needs_two_tears():
    deps = {"x": ["y", "z"], "y": ["x", "z"], "z": ["x", "y"]}
    tears, order = _tear(["x", "y", "z"], deps)
    assert (tears, order) == (["x", "y"], ["z"])


def test_tear_of_a_chain_of_mutual_pairs_leaves_the_rest_acyclic():
    deps = {"a": ["b"], "b": ["a", "c"], "c": ["b", "d"], "d": ["c"]}
    tears, order = _tear(list(deps), deps)
    assert (tears, order) == (["b", "c"], ["a", "d"])
    assert sorted(tears + order) == ["a", "b", "c", "d"]
    assert _acyclic_in_order(order, deps, tears)


def test_tear_prefers_the_variable_on_most_cycles():
    # y is on both cycles x-y and y-z: tearing it alone breaks both
    deps = {"x": ["y"], "y": ["x", "z"], "z": ["y"]}
    tears, order = _tear(["x", "y", "z"], deps)
    assert tears == ["y"]
    assert _acyclic_in_order(order, deps, tears)


# ---- the builders of each kind ------------------------------------------------------------
def test_every_builder_used_by_the_registry_exists():
    from bgc.middle.elements import KINDS
    assert {k.builder for k in KINDS.values()} == set(BUILDERS)


def test_mass_spring_damper_equations_and_states():
    g = graph([("s", "Se", {"e": sym("F")}), ("j", "1", {}), ("m", "I", {"m": sym("M")}),
               ("k", "C", {"c": sym("K")}), ("d", "R", {"r": sym("B")})],
              [("s", "j"), ("j", "m"), ("j", "k"), ("j", "d")], displacements=("j",))
    eq = derive_equations(assign_causality(g))
    assert [(s.name, s.start, s.element) for s in eq.states] == [("j.x", "j.x0", "j"), ("m.p", "m.p0", "m"),
                                                                 ("k.q", "k.q0", "k")]
    F, M, K, B, p, q = (sym(n) for n in ("F", "M", "K", "B", "m.p", "k.q"))
    assert dict(eq.explicit()) == {"der(j.x)": p / M, "der(m.p)": F - B * p / M - q / K, "der(k.q)": p / M}
    assert eq.loops == []


def test_flow_source_and_gyrator_equations():
    g = graph([("s", "Se", {"e": 6}), ("t", "GY", {"r": 2}), ("c", "C", {"c": 3})], [("s", "t"), ("t", "c")])
    eq = derive_equations(assign_causality(g))
    assert eq.explicit() == [("der(c.q)", sp.Integer(3))]
    g = graph([("s", "Sf", {"f": 5}), ("t", "TF", {"r": 2}), ("c", "C", {"c": 3})], [("s", "t"), ("t", "c")])
    assert derive_equations(assign_causality(g)).explicit() == [("der(c.q)", sp.Integer(10))]


def test_derivative_causality_eliminates_the_dependent_inertia():
    g = graph([("s", "Se", {"e": sym("F")}), ("j", "1", {}), ("m1", "I", {"m": 2}), ("m2", "I", {"m": 3})],
              [("s", "j"), ("j", "m1"), ("j", "m2")])
    eq = derive_equations(assign_causality(g))
    assert [s.name for s in eq.states] == ["m1.p"]
    assert eq.eliminated == ["m2"]
    assert eq.explicit() == [("der(m1.p)", 2 * sym("F") / 5)]       # the masses add up: F / (2 + 3) * 2
    assert [(lp.elements, lp.method, lp.tears) for lp in eq.loops] == [(["j", "m2", "m1"], "linear", ["b#1.e"])]


def test_linear_resistor_loop_is_solved_symbolically():
    g = graph([("s", "Se", {"e": 1}), ("j", "1", {}), ("r1", "R", {"r": 1}), ("p", "0", {}), ("r2", "R", {"r": 2}),
               ("c", "C", {"c": 5})], [("s", "j"), ("j", "r1"), ("j", "p"), ("p", "r2"), ("p", "c")])
    eq = derive_equations(assign_causality(g))
    assert eq.explicit() == [("der(c.q)", 1 - 3 * sym("c.q") / 10)]


def test_one_way_law_forced_against_its_way_becomes_a_newton_block():
    e = sym("r.e")
    g = graph([("s", "Sf", {"f": 2}), ("j", "1", {}), ("r", "R", {"f": e ** 3 + e})], [("s", "j"), ("j", "r")])
    g.outputs["er"] = FlatOutput("er", e, "", Loc("small.bg", 9, 1))
    eq = derive_equations(assign_causality(g))
    (block,) = [b for b in eq.blocks if isinstance(b, NewtonBlock)]
    assert block.unknowns == [sym("b#1.e")]
    assert [lp.method for lp in eq.loops] == ["newton"]
    (residual,) = block.residuals
    E = sym("b#1.e")
    assert residual == E ** 3 + E - sym("r.f")            # e is the root of f(e) - r.f = 0


# ---- quotients by a varying modulus inside a loop ---------------------------------------------
def test_quotient_is_a_division_by_something_that_varies():
    from bgc.middle.equations import _quotient
    f, x, a = sym("f"), sym("x"), sym("a")
    assert _quotient(f / (a * sp.sin(x)), {a}) == (f, a * sp.sin(x))
    assert _quotient(f / a, {a}) is None                 # a parameter: constant in time
    assert _quotient(f * sp.sin(x), {a}) is None


def test_loop_through_a_quotient_is_solved_without_dividing_by_the_modulus():
    """y = u/sin(x) (an MTF driven backwards), u = 1 - y: y = 1/(1 + sin x), finite at x = 0 where the
    modulus vanishes.  The quotient is a tear with the residual sin(x)*y - u multiplied out."""
    from types import SimpleNamespace
    from bgc.middle.equations import Assign, _solve_component
    x, y, u = sym("x"), sym("y"), sym("u")
    defs = {y: u / sp.sin(x), u: 1 - y}
    deps = {y: [u], u: [y]}
    loops: list = []
    blocks = _solve_component([y, u], defs, deps, {}, SimpleNamespace(elements={}), loops, [], set())
    block = blocks[0]
    assert isinstance(block, NewtonBlock) and block.linear and block.unknowns == [y]
    (residual,) = block.residuals
    assert not any(p.is_Pow and p.exp.is_negative for p in sp.preorder_traversal(residual))
    assert sp.simplify(residual - ((1 + sp.sin(x)) * y - 1)) == 0
    assert sp.solve(residual.subs(x, 0), y) == [1]           # where y - u/sin(x) would be infinite
    assert isinstance(blocks[1], Assign) and blocks[1].var == u and loops[0].method == "linear-numeric"


def test_closed_loop_driven_by_an_input_is_a_located_error():
    """A four-bar whose crank turns at an input's rate: every inertia is dependent, and the rates of
    the dependent velocities need the input's derivative."""
    import pytest
    from pathlib import Path
    from bgc import pipeline
    from bgc.diagnostics import BgcError
    fixture = (Path(__file__).resolve().parents[1] / "libraries" / "four_bar.bg").read_text()
    text = fixture.replace("  bond w -> b.w;\n", "  bond w -> b.w;\n  port w_in;\n  bond w_in -> w;\n", 1)
    text = text.replace("model FourBar\n", "model FourBar\n  input u = 1.0;\n  Sf drive(f = u);\n  Se still_b(e = 0);\n"
                        "  Se still_c(e = 0);\n  bond drive -> crank.w_in;\n  bond still_b -> coupler.w_in;\n"
                        "  bond still_c -> rocker.w_in;\n", 1)
    with pytest.raises(BgcError) as err:
        pipeline.run(source=text, until="equations")
    assert "derivative causality" in err.value.message and "input `u`" in err.value.message
    assert err.value.loc is not None and err.value.hint


def test_four_bar_equations_divide_by_no_modulus():
    """The rigid four-bar's dependent links drive LinkPoint MTFs backwards (f_in = f_out/r(theta)); their
    quotients are tears of the two loops (velocities, and their rates with the forces), solved in C, so
    no assignment or residual divides by anything but parameters: the coupler passing the vertical and
    the rocker the horizontal (tests/libraries/test_mechanics.py) find no zero denominator."""
    from pathlib import Path
    from bgc import pipeline
    from bgc.middle.equations import Assign
    fixture = Path(__file__).resolve().parents[1] / "libraries" / "four_bar.bg"
    eq = pipeline.run(fixture, until="equations")["equations"]
    constants = {sym(p.name) for p in eq.params}

    def varying_denominators(expr):
        return [a for a in sp.preorder_traversal(expr) if a.is_Pow and a.exp.is_negative
                and a.base.free_symbols - constants]
    exprs = [b.expr for b in eq.blocks if isinstance(b, Assign)]
    exprs += [r for b in eq.blocks if isinstance(b, NewtonBlock) for r in b.residuals]
    assert not any(varying_denominators(e) for e in exprs)
    assert [(lp.method, len(lp.tears)) for lp in eq.loops] == [("linear-numeric", 2), ("linear-numeric", 5)]
