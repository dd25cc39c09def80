"""No module imports from a layer above it: the package's layers, lowest first (docs/compiler.md)."""
import ast as pyast
from pathlib import Path

from .conftest import ROOT

LAYERS = [
    ("base", ["bgc.version", "bgc.resources", "bgc.diagnostics", "bgc.units"]),
    ("ir", ["bgc.middle.symbols", "bgc.middle.elements", "bgc.middle.graph", "bgc.middle.finite"]),
    ("frontend", ["bgc.frontend"]),
    ("middle", ["bgc.middle"]),
    ("backend", ["bgc.backend_c"]),
    ("pipeline", ["bgc.pipeline", "bgc"]),
    ("tools", ["bgc.tools", "bgc.cli", "bgc.output_paths", "bgc.__main__"]),
]

# The one upward import allowed, stated rather than hidden: the package's facade re-exports the sweep
# tool as bgc.sweep (imported on first use inside the function; nothing below the facade calls it).
ALLOWED_UPWARD = {("bgc", "bgc.tools.sweep")}


def layer_of(module: str) -> int:
    """The layer of a module: the most specific prefix in LAYERS."""
    best, level = -1, None
    for i, (_, prefixes) in enumerate(LAYERS):
        for p in prefixes:
            if (module == p or module.startswith(p + ".")) and len(p) > best:
                best, level = len(p), i
    assert level is not None, module
    return level


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports_of(path: Path, module: str):
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in pyast.walk(pyast.parse(path.read_text())):
        if isinstance(node, pyast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.startswith("bgc"):
                for alias in node.names:     # `from . import x` imports the module bgc.x
                    sub = f"{target}.{alias.name}"
                    yield sub if (ROOT / Path(*sub.split("."))).with_suffix(".py").exists() else target
        elif isinstance(node, pyast.Import):
            yield from (a.name for a in node.names if a.name.startswith("bgc"))


def test_no_module_imports_from_a_layer_above_it():
    upward = []
    for path in sorted((ROOT / "bgc").rglob("*.py")):
        module = module_name(path)
        for target in imports_of(path, module):
            if layer_of(target) > layer_of(module) and (module, target) not in ALLOWED_UPWARD:
                upward.append(f"{module} ({LAYERS[layer_of(module)][0]}) imports {target} "
                              f"({LAYERS[layer_of(target)][0]})")
    assert not upward, "\n".join(upward)


def test_the_layer_check_sees_an_upward_import(tmp_path):
    assert layer_of("bgc.frontend.flatten") < layer_of("bgc.middle.causality") < layer_of("bgc.backend_c.emit")
    assert layer_of("bgc.middle.graph") < layer_of("bgc.frontend.parser")
    fake = tmp_path / "fake.py"
    fake.write_text("from ..backend_c import emit\nfrom .graph import FlatGraph\nfrom ..frontend.ast import Ref\n")
    targets = list(imports_of(fake, "bgc.middle.fake"))
    assert targets == ["bgc.backend_c.emit", "bgc.middle.graph", "bgc.frontend.ast"]
    assert [layer_of(t) > layer_of("bgc.middle.graph") for t in targets] == [True, False, True]
