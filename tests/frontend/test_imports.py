"""Imports from libraries/ and $BGC_PATH; qualified types; a library model checked by numbers."""
import pytest

import bgc
from bgc.diagnostics import BgcError
from bgc.frontend.elaborate import elaborate
from bgc.frontend.loader import Loader
from bgc.frontend.parser import parse_source
from bgc.pipeline import run

CIRCUIT = """
model PumpToTank
  import hydraulics.*;
  parameter Qp = 1e-4 "m^3/s";
  Sf pump(f = Qp);
  0 outlet;
  Volume line(V = 2e-4, beta = 1e9);
  hydraulics.Orifice restriction(A = 2e-6);
  Tank tank;
  0 drain;
  bond pump -> outlet;
  bond outlet -> line.a;
  bond outlet -> restriction.a;
  bond restriction.b -> drain;
  bond tank.a -> drain;
  output p = line.p "Pa";
  output Q = restriction.Q "m^3/s";
  experiment(t_end = 0.5, dt = 0.01);
end PumpToTank;
"""


def test_library_models_reach_the_orifice_steady_state():
    model = bgc.compile(source=CIRCUIT)
    assert list(model.states) == ["line.oil.q"]
    r = model.simulate(rtol=1e-10, atol=1e-16)
    Cd, A, rho, Q = 0.62, 2e-6, 860.0, 1e-4
    dp = rho / 2 * (Q / (Cd * A)) ** 2          # Q = Cd A sqrt(2 dp / rho)
    assert r["p"][-1] == pytest.approx(dp, rel=2e-4)   # within the library's regularisation error
    assert r["Q"][-1] == pytest.approx(Q, rel=1e-6)


def test_single_import_and_missing_model():
    text = CIRCUIT.replace("import hydraulics.*;", "import hydraulics.Volume; import hydraulics.Tank;")
    assert run(source=text, until="flatten")["flatten"].elements["restriction.law"].kind == "R"
    with pytest.raises(BgcError) as err:
        run(source=CIRCUIT.replace("import hydraulics.*;", "import hydraulics.Nope;"), until="flatten")
    assert "package `hydraulics` has no model `Nope`" in err.value.message and "Orifice" in err.value.hint


def test_bgc_path(tmp_path, monkeypatch):
    (tmp_path / "mylib").mkdir()
    (tmp_path / "mylib" / "spring.bg").write_text(
        "model Spring\n  port a;\n  parameter k = 10;\n  C s(c = 1/k);\n  bond a -> s;\nend Spring;\n")
    monkeypatch.setenv("BGC_PATH", str(tmp_path))
    text = "model T\n  import mylib.*;\n  Se f(e = 2);\n  Spring sp(k = 4);\n  bond f -> sp.a;\nend T;\n"
    flat = run(source=text, until="flatten")["flatten"]
    assert str(flat.params["sp.k"].expr) == "4" and flat.bonds[0].src == "f" and flat.bonds[0].dst == "sp.s"


INNER_VALVE = "model Valve\n  port a;\n  parameter r = 2;\n  R law(r = r);\n  bond a -> law;\nend Valve;\n"


def test_model_named_like_the_one_it_instantiates_from_a_package(tmp_path, monkeypatch):
    """`Valve` holding an `inner.Valve` is two definitions, not a recursion (issue 8, item 12)."""
    (tmp_path / "inner").mkdir()
    (tmp_path / "inner" / "valve.bg").write_text(INNER_VALVE)
    monkeypatch.setenv("BGC_PATH", str(tmp_path))
    text = ("model Valve\n  Se src(e = 2);\n  inner.Valve v(r = 4);\n  bond src -> v.a;\n"
            "  output f = v.law.f;\nend Valve;\n")
    flat = run(source=text, until="flatten")["flatten"]
    assert flat.elements["v.law"].kind == "R" and str(flat.params["v.r"].expr) == "4"
    assert bgc.compile(source=text).simulate(t_end=0.1, dt=0.05)["f"][-1] == pytest.approx(0.5)


def test_real_recursion_names_the_chain():
    text = ("model A\n  port a;\n  B b;\n  bond a -> b.a;\nend A;\n"
            "model B\n  port a;\n  A inner;\n  bond a -> inner.a;\nend B;\n"
            "model Top\n  Se s(e = 1);\n  A x;\n  bond s -> x.a;\nend Top;\n")
    with pytest.raises(BgcError) as err:
        run(source=text, until="elaborate")
    assert err.value.message == "model `A` instantiates itself (via Top -> A -> B)"
    assert err.value.loc.line == 8      # `A inner;` in B


def _spring_package(folder, k):
    (folder / "mylib").mkdir(parents=True)
    (folder / "mylib" / "spring.bg").write_text(
        f"model Spring\n  port a;\n  parameter k = {k};\n  C s(c = 1/k);\n  bond a -> s;\nend Spring;\n")


SPRING_USER = "model T\n  import mylib.*;\n  Se f(e = 2);\n  Spring sp;\n  bond f -> sp.a;\nend T;\n"


def test_search_path_is_an_argument_not_the_environment(tmp_path, monkeypatch):
    """Issue 9.2: a caller names the folders imports are searched in; nothing has to be put in os.environ."""
    _spring_package(tmp_path / "first", 4)
    _spring_package(tmp_path / "second", 7)
    monkeypatch.delenv("BGC_PATH", raising=False)
    flat = run(source=SPRING_USER, until="flatten", search_path=[tmp_path / "first"])["flatten"]
    assert str(flat.params["sp.k"].expr) == "4"
    model = bgc.compile(source=SPRING_USER, search_path=[str(tmp_path / "second")])
    assert model.parameters["sp.k"] == 7.0
    # the explicit folders come before $BGC_PATH, which still reaches the loader (read at the entry)
    monkeypatch.setenv("BGC_PATH", str(tmp_path / "second"))
    flat = run(source=SPRING_USER, until="flatten", search_path=[tmp_path / "first"])["flatten"]
    assert str(flat.params["sp.k"].expr) == "4"
    assert str(run(source=SPRING_USER, until="flatten")["flatten"].params["sp.k"].expr) == "7"


def test_loader_reads_its_search_path_from_its_argument(tmp_path, monkeypatch):
    _spring_package(tmp_path, 4)
    monkeypatch.setenv("BGC_PATH", str(tmp_path))
    sf = parse_source(SPRING_USER)
    with pytest.raises(BgcError) as err:
        elaborate(sf, None, Loader())
    assert err.value.message == "cannot find package `mylib`" and str(tmp_path) not in err.value.hint
    inst = elaborate(sf, None, Loader(search_path=[tmp_path]))
    assert inst.children["sp"].model.name == "Spring"
    assert Loader(search_path=[tmp_path]).search_path(sf)[-1] == tmp_path
