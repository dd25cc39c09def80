"""The pipeline's entry points (`pipeline.run`, `bgc.compile`): a path is a path, text is `source=`."""
import pytest

import bgc
from bgc.frontend.diagnostics import BgcError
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
