"""The analytic Jacobian (bgc/jacobian.py) of tiny graphs built in the test, against closed forms
and against central differences of the sorted equations (a Newton block included)."""
import sympy as sp

from bgc.middle.causality import assign_causality
from bgc.middle.equations import Assign, NewtonBlock, derive_equations
from bgc.middle.jacobian import jacobian
from bgc.middle.symbols import sym
from tests.middle.small_graphs import graph


def _evaluate(blocks, env: dict) -> dict:
    """Numbers for every variable of the blocks (Newton blocks solved by sympy's nsolve)."""
    env = dict(env)
    for b in blocks:
        if isinstance(b, Assign):
            env[b.var] = sp.Float(b.expr.xreplace(env))
        else:
            assert isinstance(b, NewtonBlock)
            residuals = [r.xreplace(env) for r in b.residuals]
            roots = sp.nsolve(residuals, b.unknowns, [1.0] * len(b.unknowns))
            env.update({u: sp.Float(v) for u, v in zip(b.unknowns, roots)})
    return env


def _rates(eq, env: dict) -> list[float]:
    values = _evaluate(eq.blocks, env)
    return [float(d.xreplace(values)) for d in eq.derivatives]


def _analytic(eq, env: dict) -> dict:
    values = _evaluate(eq.blocks, env)
    jac = jacobian(eq)
    values = _evaluate(jac.blocks, values)
    return {ij: float(e.xreplace(values)) for ij, e in jac.entries.items()}


def _mass_spring_damper():
    return graph([("s", "Se", {"e": sym("F")}), ("j", "1", {}), ("m", "I", {"m": sym("M")}),
                  ("k", "C", {"c": sym("K")}), ("d", "R", {"r": sym("B")})],
                 [("s", "j"), ("j", "m"), ("j", "k"), ("j", "d")])


def test_mass_spring_damper_jacobian_is_the_closed_form():
    eq = derive_equations(assign_causality(_mass_spring_damper()))
    assert [s.name for s in eq.states] == ["m.p", "k.q"]
    M, K, B = sym("M"), sym("K"), sym("B")
    jac = jacobian(eq)
    env = {}
    for b in jac.blocks:
        env[b.var] = b.expr.xreplace(env)
    entries = {ij: sp.simplify(e.xreplace(env)) for ij, e in jac.entries.items()}
    # der(m.p) = F - B p/M - q/K, der(k.q) = p/M
    assert entries == {(0, 0): -B / M, (0, 1): -1 / K, (1, 0): 1 / M}


def _newton_loop():
    """An R law f = e^3 + e forced into flow-in causality by a flow source driven by the state
    k.q: its effort is the root of e^3 + e = q, solved by Newton; it drives the capacitor k
    through the resistor r2:  der(k.q) = (r.e - k.q/c) / r2."""
    e = sym("r.e")
    return graph([("s", "Sf", {"f": sym("k.q")}), ("j", "1", {}), ("r", "R", {"f": e ** 3 + e}),
                  ("s2", "Se", {"e": e}), ("j2", "1", {}), ("k", "C", {"c": 2}), ("r2", "R", {"r": 4})],
                 [("s", "j"), ("j", "r"), ("s2", "j2"), ("j2", "k"), ("j2", "r2")])


def test_newton_block_jacobian_matches_the_implicit_function_theorem_and_differences():
    eq = derive_equations(assign_causality(_newton_loop()))
    assert [s.name for s in eq.states] == ["k.q"]
    assert [type(b).__name__ for b in eq.blocks].count("NewtonBlock") == 1
    q = 0.7
    state = {sym("k.q"): sp.Float(q)}
    (rate,) = _rates(eq, state)
    e = float(sp.nsolve(sym("x") ** 3 + sym("x") - q, sym("x"), 1.0))
    assert abs(rate - (e - q / 2) / 4) < 1e-12
    (entry,) = _analytic(eq, state).items()
    closed = (1 / (3 * e ** 2 + 1) - 1 / 2) / 4          # d/dq of (e(q) - q/2)/4
    assert entry[0] == (0, 0)
    assert abs(entry[1] - closed) < 1e-12
    h = 1e-6
    (up,), (down,) = _rates(eq, {sym("k.q"): sp.Float(q + h)}), _rates(eq, {sym("k.q"): sp.Float(q - h)})
    assert abs(entry[1] - (up - down) / (2 * h)) < 1e-7


def test_two_state_nonlinear_jacobian_matches_central_differences():
    """Nonlinear storage laws (C e = q + q^3, I f = p^3/3 + p) on the mass-spring-damper."""
    g = graph([("s", "Se", {"e": 1}), ("j", "1", {}), ("m", "I", {"f": sym("m.p") ** 3 / 3 + sym("m.p")}),
               ("k", "C", {"e": sym("k.q") + sym("k.q") ** 3}), ("d", "R", {"r": sym("k.q") ** 2 + 1})],
              [("s", "j"), ("j", "m"), ("j", "k"), ("j", "d")])
    eq = derive_equations(assign_causality(g))
    x = {sym("m.p"): 0.3, sym("k.q"): -0.4}
    analytic = _analytic(eq, {s: sp.Float(v) for s, v in x.items()})
    h = 1e-6
    for j, s in enumerate(eq.state_symbols()):
        up = _rates(eq, {t: sp.Float(v + (h if t == s else 0)) for t, v in x.items()})
        down = _rates(eq, {t: sp.Float(v - (h if t == s else 0)) for t, v in x.items()})
        for i in range(len(eq.states)):
            assert abs(analytic.get((i, j), 0.0) - (up[i] - down[i]) / (2 * h)) < 1e-6
    assert set(analytic) == {(0, 0), (0, 1), (1, 0)}
