"""The pipeline's entry points (`pipeline.run`, `bgc.compile`): a path is a path, text is `source=`."""
import pytest

import bgc
from bgc.diagnostics import BgcError
from bgc.pipeline import run

from .conftest import EXAMPLES, ROOT

TEXT = "model A\n  Se a(e = 1);\n  R r(r = 2);\n  bond a -> r;\n  output f = r.f;\nend A;\n"


def test_source_text_only_through_source(tmp_path, monkeypatch):
    """Issue 8.13: a positional string is always a path, even one that reads like a model."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "model A.bg").write_text(TEXT.replace("e = 1", "e = 3"))
    assert run("model A.bg", until="flatten")["flatten"].name == "A"
    assert run(source=TEXT, until="flatten").path == "<string>"
    assert bgc.compile(source=TEXT).simulate(t_end=1, dt=1)["f"][-1] == pytest.approx(0.5)
    assert bgc.compile("model A.bg").simulate(t_end=1, dt=1)["f"][-1] == pytest.approx(1.5)
    with pytest.raises(BgcError) as err:
        run("model A", until="parse")
    assert err.value.message.startswith("cannot read model file") and str(err.value.loc) == "model A"
    with pytest.raises(BgcError) as err:
        bgc.compile(TEXT)
    assert err.value.message == "cannot read model file `model A...`: no such file"
    assert "source=" in err.value.hint


def test_path_and_source_exclude_each_other():
    with pytest.raises(TypeError, match="exactly one"):
        run(EXAMPLES / "mass_spring_damper.bg", source=TEXT, until="parse")
    with pytest.raises(TypeError, match="exactly one"):
        bgc.compile()


def _is_submodule(name):
    return (ROOT / "bgc" / f"{name}.py").exists() or (ROOT / "bgc" / name / "__init__.py").exists()


def _imports_of_the_package_init(path):
    """The `from <package> import ...` statements of one module of bgc that import from bgc/__init__.py."""
    import ast

    parts = path.relative_to(ROOT).with_suffix("").parts
    package = parts[:-1]
    tree = ast.parse(path.read_text())
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                target = ".".join(base + ((node.module,) if node.module else ()))
            else:
                target = node.module
            names = [a.name for a in node.names if not _is_submodule(a.name)]
            if target == "bgc" and names and parts != ("bgc", "__init__"):
                found.append((".".join(parts), names))
    return found


def test_the_version_lives_below_the_package_init():
    """Issue 9.3: the passes read `__version__` from bgc/version.py, not upward from bgc/__init__.py;
    the package re-exports it and pyproject.toml reads it from there."""
    import tomllib

    from bgc.version import __version__

    upward = [hit for path in sorted((ROOT / "bgc").rglob("*.py")) for hit in _imports_of_the_package_init(path)]
    assert upward == []
    assert bgc.__version__ == __version__ == "0.1.0"
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "version" in project["project"]["dynamic"]
    assert project["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "bgc.version.__version__"}


# --- the pass table, its runner and the verifiers of each intermediate form (issue 9.3) -----------------

def test_one_table_drives_until_dump_and_timings():
    from bgc import pipeline

    assert pipeline.NAMES == ("parse", "elaborate", "flatten", "causality", "equations", "jacobian", "codegen",
                              "build")
    inputs = {"path", "source", "tree", "model", "loader", "out_dir", "key", "linear_solver", "sensitivities"}
    for i, p in enumerate(pipeline.PASSES):      # a pass takes only earlier results and the run's inputs
        assert set(p.takes) <= inputs | set(pipeline.NAMES[:i]), p.name
    for i, name in enumerate(pipeline.NAMES[:-1]):
        comp = run(source=TEXT, until=name)
        assert list(comp.results) == list(comp.timings) == list(pipeline.NAMES[:i + 1])
        assert isinstance(comp.dump(name), str) and comp.dump(name)
    assert run(source=TEXT, until="flatten").dump("flatten").splitlines()[0] == "flat model A"
    assert pipeline.later("equations", None) == "equations" == pipeline.later("equations", "flatten")
    assert pipeline.later("equations", "codegen") == "codegen"
    with pytest.raises(BgcError, match="no pass named `link`"):
        run(source=TEXT, until="link")


def test_the_verifiers_are_on_in_the_tests_and_off_by_default(monkeypatch):
    from bgc.pipeline import verifying

    assert verifying()
    monkeypatch.delenv("BGC_VERIFY")
    assert not verifying()
    monkeypatch.setenv("BGC_VERIFY", "0")
    assert not verifying()


def _flat():
    return run(source=TEXT, until="flatten")["flatten"]


def test_the_flat_graph_verifier_catches_a_broken_graph():
    import dataclasses

    from bgc.middle.graph import FlatBond
    from bgc.middle.verify import IRError, verify_flat

    verify_flat(_flat())
    g = _flat()
    g.bonds.append(FlatBond(1, "r", "ghost", g.bonds[0].loc))
    g.ports["a.p"] = (7, 1)
    with pytest.raises(IRError) as err:
        verify_flat(g)
    assert str(err.value) == ("flat graph of A: bond b#1 ends at `ghost`, which is no element; "
                              "port `a.p` names bond #7, which does not exist")
    g = _flat()
    g.bonds[0] = dataclasses.replace(g.bonds[0], id=3)
    g.displacements.append("r")
    with pytest.raises(IRError, match=r"bond b#3 is at position 0; displacement `r.x` is not a 1-junction's"):
        verify_flat(g)


def test_the_causal_graph_verifier_catches_a_bond_without_effort_setter():
    from bgc.middle.verify import IRError, verify_causal

    cg = run(source=TEXT, until="causality")["causality"]
    verify_causal(cg)
    cg.effort_by[0] = None
    with pytest.raises(IRError, match=r"causal graph of A: bond b#0 \(a -> r\) has no effort setter"):
        verify_causal(cg)
    cg.effort_by[0] = "elsewhere"
    cg.derivative.append("r")
    with pytest.raises(IRError) as err:
        verify_causal(cg)
    assert str(err.value) == ("causal graph of A: the effort of bond b#0 (a -> r) is set by `elsewhere`, "
                              "not an end; `r` in derivative causality is no I or C")


def test_the_equations_verifier_catches_a_symbol_read_before_it_is_defined():
    import sympy as sp

    from bgc.middle.equations import Assign, Parameter
    from bgc.middle.symbols import sym
    from bgc.middle.verify import IRError, verify_equations

    eq = run(source=TEXT, until="equations")["equations"]
    verify_equations(eq)
    first, rest = eq.blocks[0], eq.blocks[1:]
    eq.blocks = rest + [first]                        # the first definition moved to the end
    with pytest.raises(IRError, match=f"equations of A: .* reads {first.var} before it is defined"):
        verify_equations(eq)
    eq.blocks = [first, Assign(sym("stray"), sym("nowhere") + 1)] + rest
    with pytest.raises(IRError, match=r"equations of A: `stray` reads nowhere before it is defined"):
        verify_equations(eq)
    eq.blocks = [first] + rest
    eq.params.insert(0, Parameter("twice", sp.Symbol("r.r", real=True) * 2))
    with pytest.raises(IRError, match=r"the default of parameter `twice` reads r\.r, which is no earlier"):
        verify_equations(eq)


def test_the_runner_verifies_each_pass_result_when_asked(monkeypatch):
    from bgc import pipeline
    from bgc.middle.graph import FlatBond
    from bgc.middle.verify import IRError

    def broken_flatten(inst):
        g = pipeline.flatten(inst)
        g.bonds.append(FlatBond(len(g.bonds), "r", "ghost", g.bonds[0].loc))
        return g

    table = tuple(pipeline.Pass("flatten", broken_flatten, p.takes, p.gives, verify=p.verify)
                  if p.name == "flatten" else p for p in pipeline.PASSES)
    monkeypatch.setattr(pipeline, "PASSES", table)
    with pytest.raises(IRError) as err:
        run(source=TEXT, until="causality", verify=True)
    assert str(err.value) == "after the flatten pass: flat graph of A: bond b#1 ends at `ghost`, which is no element"
    assert run(source=TEXT, until="flatten", verify=False)["flatten"].bonds[-1].dst == "ghost"


TABLES = """model T
  parameter kk = 2 * k "twice k";
  parameter k = 3.0 "N/m";
  table curve = [0, 0; 1, 1; 2, 4];
  input u = 0.5 "N";
  input w;
  Se a(e = u + w);
  R r(f = kk * interp(curve, r.e));
  bond a -> r;
  output f = r.f;
end T;
"""


def test_code_generation_reads_only_the_equations():
    """Issue 9.3: the equations carry the parameters (in evaluation order, with defaults and docs), the
    inputs' defaults and the tables; code generation no longer reaches back into the flat graph."""
    import dataclasses

    from bgc.backend_c.emit import emit_c
    from bgc.middle.jacobian import jacobian

    eq = run(source=TABLES, until="equations")["equations"]
    assert [(p.name, str(p.default), p.doc) for p in eq.params] == [("k", "3", "N/m"),
                                                                     ("kk", "2*k", "twice k")]
    assert eq.inputs == ["u", "w"] and eq.input_defaults == [0.5, None]
    assert [(t.name, t.index, t.ys) for t in eq.tables] == [("curve", 0, [0.0, 1.0, 4.0])]
    jac = jacobian(eq)
    full = emit_c(eq, jac, "test")
    eq.graph = dataclasses.replace(eq.graph, params={}, inputs={}, tables={})   # nothing left to reach for
    bare = emit_c(eq, jac, "test")
    assert bare.source == full.source and "p[1] = 2.0*p[0];  /* kk */" in bare.source
    assert "bgc_t0y[] = {0.0, 1.0, 4.0}" in bare.source
    assert (bare.params, bare.param_docs, bare.input_defaults) == (["k", "kk"], ["N/m", "twice k"], [0.5, None])
