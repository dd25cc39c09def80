"""Imports from libraries/ and $BGC_PATH; qualified types; a library model checked by numbers."""
import pytest

import bgc
from bgc.frontend.diagnostics import BgcError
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
