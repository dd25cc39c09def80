"""The pipeline's entry points (`pipeline.run`, `bgc.compile`): a path is a path, text is `source=`."""
import pytest

import bgc
from bgc.frontend.diagnostics import BgcError
from bgc.pipeline import run

from .conftest import EXAMPLES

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
