"""Machine-sized models: long sums, large junctions, deep nesting and long ladders go through
the whole pipeline without a RecursionError; nesting beyond the stated limit is a located error."""
import math
import os
import subprocess
import sys

import numpy as np
import pytest
import sympy as sp

import bgc
from bgc.frontend.ast import MAX_NESTING
from bgc.pipeline import run
from bgc.diagnostics import BgcError

from .conftest import ROOT, write

sys.path.insert(0, str(ROOT / "bench"))
from ladder import ladder_source  # noqa: E402

LIMIT = MAX_NESTING


def with_output(expr: str, name: str = "M") -> str:
    """A minimal model (one C, no flow) whose output `y` is `expr`."""
    return (f"model {name}\n  parameter a = 0.5;\n  C c(c = 1);\n  0 n;\n  bond n -> c;\n"
            f"  output y = {expr};\nend {name};\n")


def test_sum_of_10000_terms_checks_and_simulates():
    # a flow source charges c: q = t, and y = 1*q + 2*q + ... + n*q = n(n+1)/2 * t
    # (like terms, so that gcc is quick; 10 000 distinct terms compile too, in about 90 s of gcc)
    n = 10_000
    terms = " + ".join(f"{k}*c.q" for k in range(1, n + 1))
    source = f"model S\n  Sf s(f = 1);\n  0 n;\n  C c(c = 1);\n  bond s -> n -> c;\n  output y = {terms};\nend S;\n"
    r = bgc.compile(source=source).simulate(t_end=1.0, dt=0.25)
    assert np.allclose(r["y"], n * (n + 1) / 2 * r.time, rtol=1e-12, atol=1e-6)


def test_product_and_difference_chains_are_n_ary():
    # a - b - c ... and a / b / c ... at one level: one Add / one Mul, the values exact
    n = 3000
    flat = run(source=with_output(" - ".join(["a"] * n) + " + " + " / ".join(["2"] * 40)), until="flatten")["flatten"]
    y = flat.outputs["y"].expr
    assert y == sp.Integer(-(n - 2)) * sp.Symbol("a", real=True) + sp.Rational(1, 2 ** 38)


def test_junction_of_5000_bonds_checks_and_simulates():
    # a 1-junction: effort source, a mass, and N dampers in series: m dv/dt = E - N r v
    n, E, m, r_ = 5000, 2.0, 3.0, 1e-3
    lines = ["model J", f"  Se s(e = {E});", "  1 j;", f"  I mass(m = {m});", "  bond s -> j -> mass;"]
    for k in range(n):
        lines += [f"  R r{k}(r = {r_});", f"  bond j -> r{k};"]
    source = "\n".join(lines + ["  output v = mass.f;", "end J;"]) + "\n"
    comp = run(source=source, until="equations")
    assert len(comp["flatten"].bonds) == n + 2 and [s.name for s in comp["equations"].states] == ["mass.p"]
    res = bgc.compile(source=source).simulate(t_end=1.0, dt=0.25)
    k = n * r_ / m
    assert np.allclose(res["v"], E / (n * r_) * (1 - np.exp(-k * res.time)), rtol=1e-5, atol=1e-9)


def test_ladder_of_10000_bonds_checks():
    comp = run(source=ladder_source(2499), until="equations")
    assert len(comp["flatten"].bonds) == 9996
    assert len(comp["equations"].states) == 2499 and comp["equations"].loops == []


# ---- deep nesting: each kind at the limit works, one level more is a located error ----------
# Each kind(n) gives an expression nested exactly n levels deep, its value at a = 0.5, and where
# the n-th level sits: the `nth` occurrence (0-based) of `token`, shifted by `shift` columns.
def parens(n):        # 1 + (1 + (1 + ... )): each parenthesis nests a sum
    return dict(expr="1 + (" * (n - 1) + "1 + 1" + ")" * (n - 1), value=n + 1, token="+", nth=n - 1)


def minus(n):
    return dict(expr="-" * n + "a", value=(-1) ** n * 0.5, token="-", nth=n - 1)


def power(n):         # a^1^1^...: right-associative, each ^ one level, located at its base
    return dict(expr="a" + "^1" * n, value=0.5, token="^", nth=n - 1, shift=-1)


def if_chain(n):      # n - 1 nested ifs; the condition of the innermost is the n-th level
    return dict(expr="if t > 5 then 0 else " * (n - 1) + "a", value=0.5, token=">", nth=n - 2)


def calls(n):
    value = 0.5
    for _ in range(n):
        value = math.sin(value)
    return dict(expr="sin(" * n + "a" + ")" * n, value=value, token="sin", nth=n - 1)


KINDS = [parens, minus, power, if_chain, calls]


@pytest.mark.parametrize("kind", KINDS, ids=lambda k: k.__name__)
def test_nesting_at_the_limit_simulates(kind):
    case = kind(LIMIT)
    r = bgc.compile(source=with_output(case["expr"])).simulate(t_end=0.1, dt=0.1)
    assert r["y"] == pytest.approx([case["value"]] * 2, rel=1e-12)


@pytest.mark.parametrize("kind", KINDS, ids=lambda k: k.__name__)
def test_nesting_over_the_limit_is_a_located_error(kind):
    case = kind(LIMIT + 1)
    source = with_output(case["expr"])
    with pytest.raises(bgc.BgcError) as exc:
        run(source=source, until="parse")
    e = exc.value
    assert e.message == f"expression nested deeper than {LIMIT} levels"
    assert "split it into intermediate parameters or outputs" in e.hint
    # the caret is on the construct that crosses the limit
    line = source.splitlines()[e.loc.line - 1]
    assert e.loc.line == 6 and line.startswith("  output y = ")
    starts = [i + 1 for i in range(len(line)) if line.startswith(case["token"], i)]
    assert e.loc.col == starts[case["nth"]] + case.get("shift", 0)


def test_long_chains_do_not_count_as_nesting():
    # 5000 terms of products and sums at two levels, plus parentheses that nest nothing
    expr = " + ".join(["2*a*a"] * 5000) + " + " + "(" * 500 + "a" + ")" * 500
    flat = run(source=with_output(expr), until="flatten")["flatten"]
    assert str(flat.outputs["y"].expr) == "10000*a**2 + a"


def test_cli_check_of_huge_and_too_deep_models(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    big = write(tmp_path, with_output(" + ".join(f"c.q^{k}" for k in range(1, 10_001))), "big.bg")
    r = subprocess.run([sys.executable, "-m", "bgc", "check", "--dump", "parse", big],
                       capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    # the dump runs every pass of `check` and prints the 10 000-term chain
    assert "  output y = " + "(" * 9999 + "(c.q ^ 1.0) + (c.q ^ 2.0)) + (c.q ^ 3.0))" in r.stdout
    assert r.stdout.rstrip().endswith("+ (c.q ^ 10000.0))\nend M")
    deep = write(tmp_path, with_output("-" * (LIMIT + 1) + "a"), "deep.bg")
    r = subprocess.run([sys.executable, "-m", "bgc", "check", deep], capture_output=True, text=True,
                       env=env, timeout=300)
    assert r.returncode == 1 and "Traceback" not in r.stderr
    assert f"deep.bg:6:{14 + LIMIT}: error: expression nested deeper than {LIMIT} levels" in r.stderr
    assert "hint: split it into intermediate parameters or outputs" in r.stderr


def test_chain_of_2000_outputs_flattens_each_once():
    # o_k = o_{k-1} + k*q: each output uses the one before; y = o_n = n(n+1)/2 * q + a
    n = 2000
    lines = ["model O", "  parameter a = 0.5;", "  Sf s(f = 1);", "  0 n;", "  C c(c = 1);",
             "  bond s -> n -> c;", "  output o0 = a;"]
    lines += [f"  output o{k} = o{k - 1} + {k}*c.q;" for k in range(1, n + 1)]
    flat = run(source="\n".join(lines + ["end O;"]) + "\n", until="flatten")["flatten"]
    q, a = sp.Symbol("c.q", real=True), sp.Symbol("a", real=True)
    assert flat.outputs[f"o{n}"].expr == n * (n + 1) // 2 * q + a


def _output_chain(n: int, law: str) -> str:
    lines = ["model O", f"  Se s(e = o{n - 1});", "  C c(c = 1);", "  R r(r = 1);", "  1 j;", "  bond s -> j;",
             "  bond j -> c;", "  bond j -> r;", "  output o0 = 0.5 + 0.1*t;"]
    lines += [f"  output o{k} = " + law.format(p=k - 1) + ";" for k in range(1, n)]
    return "\n".join(lines + ["end O;"]) + "\n"


def test_a_deep_chain_of_outputs_compiles_and_simulates():
    """Outputs substituted into each other nest deeper than any one expression may be written: 300 levels
    of sin(...) compile (the passes run with a raised recursion limit) and give sin^299(0.5 + 0.1 t)."""
    r = bgc.compile(source=_output_chain(300, "sin(o{p})")).simulate(t_end=0.1, dt=0.1, rtol=1e-10, atol=1e-12)
    v = 0.5 + 0.1 * 0.1
    for _ in range(299):
        v = math.sin(v)
    assert r["o299"][-1] == pytest.approx(v, rel=1e-12)


def test_a_chain_of_outputs_too_deep_is_a_located_error():
    source = _output_chain(1100, "sin(o{p})")
    with pytest.raises(BgcError) as err:
        run(source=source, until="flatten")
    # the source's attribute that reads the deepest output is the first place the depth is known
    assert err.value.message.startswith("attribute `e` of Se `s` is nested 1102 levels deep")
    assert "limit is 1000" in err.value.message and (err.value.loc.line, err.value.loc.col) == (2, 8)
