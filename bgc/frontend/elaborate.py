"""Elaborate: resolve the top model and every instance below it into a tree.

`elaborate(source_file, model) -> Instance`: each node knows its model
definition, its dotted prefix and the modifiers its parent gave it.  Nothing is
flattened yet; the tree is what `bgc check --dump elaborate` prints.

Each declaration is checked on its own (a duplicate name, a bad modifier, an unknown or
recursive model type): all their errors are raised together, and an instance whose type could
not be resolved is left out of the tree, which is then not flattened.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from ..middle import elements
from . import ast
from ..diagnostics import BgcError, ErrorCollector, Loc
from .loader import Loader, ModelRef, select_model


@dataclass
class Instance:
    name: str                      # "" for the top model
    prefix: str                    # "" or "boom_cyl." or "a.b."
    ref: ModelRef
    loc: Loc
    modifiers: dict[str, ast.Arg] = field(default_factory=dict)
    parent: "Instance | None" = None
    children: dict[str, "Instance"] = field(default_factory=dict)
    names: dict[str, tuple[str, object]] = field(default_factory=dict)  # local name -> (kind, decl)

    @property
    def model(self) -> ast.ModelDef:
        return self.ref.model

    def format(self, indent: int = 0) -> str:
        pad = "  " * indent
        mods = ", ".join(f"{k}={ast.format_expr(a.expr)}" for k, a in self.modifiers.items())
        head = f"{pad}{self.name or '<top>'}: {self.model.name}({mods})  [{self.ref.file.path}]"
        return "\n".join([head] + [c.format(indent + 1) for c in self.children.values()])


def elaborate(sf: ast.SourceFile, model: str | None = None, loader: Loader | None = None) -> Instance:
    loader = loader or Loader()
    loader.add_source(sf)
    top = ModelRef(select_model(sf, model), sf)
    errors = ErrorCollector()
    inst = _build(top, "", "", top.model.loc, {}, None, loader, [top], errors)
    errors.raise_if_any()
    return inst


def _local_names(m: ast.ModelDef, errors: ErrorCollector) -> dict[str, tuple[str, object]]:
    """Local name -> (kind, declaration); each name declared twice is an error (the first stays)."""
    names: dict[str, tuple[str, object]] = {}
    decls = [("param", d) for d in m.params] + [("input", d) for d in m.inputs] + \
            [("table", d) for d in m.tables] + [("port", d) for d in m.ports] + \
            [("element", d) for d in m.elements] + [("output", d) for d in m.outputs]
    for kind, d in decls:
        if d.name in names:
            first = names[d.name][1]
            errors.add(BgcError(f"`{d.name}` is declared twice in model `{m.name}`", d.loc,
                                hint=f"the first declaration is at {first.loc}; rename one"))
            continue
        if d.name in ("t", "pi", "g") and kind != "output":
            pass  # a local declaration shadows the built-in name
        names[d.name] = (kind, d)
    return names


def _build(ref: ModelRef, name: str, prefix: str, loc: Loc, modifiers: dict, parent,
           loader: Loader, stack: list[ModelRef], errors: ErrorCollector) -> Instance:
    """The instance of `ref` and, recursively, its children; errors go to `errors`.  `stack`
    holds the definitions being built above it: a definition met again there is a recursion.
    Definitions are compared by identity (the loader parses each file once), not by name, so
    `Valve` may hold an `inner.Valve`."""
    inst = Instance(name, prefix, ref, loc, modifiers, parent)
    inst.names = _local_names(ref.model, errors)
    with errors.checking():
        loader.visible_models(ref)  # resolve every import now, so a bad one is reported
    for arg in modifiers.values():
        with errors.checking():
            _check_modifier(inst, arg)
    for el in ref.model.elements:
        if not elements.is_primitive(el.type_name):
            with errors.checking():
                _build_child(inst, el, loader, stack, errors)
    return inst


def _check_modifier(inst: Instance, arg: ast.Arg) -> None:
    """A modifier names a parameter, input or table of the instance's model."""
    kind = inst.names.get(arg.name, (None,))[0]
    if kind not in ("param", "input", "table"):
        declared = [n for n, (k, _) in inst.names.items() if k in ("param", "input", "table")]
        raise BgcError(f"model `{inst.model.name}` has no parameter, input or table `{arg.name}`", arg.loc,
                       hint="it has: " + (", ".join(declared) or "none"))


def _build_child(inst: Instance, el: ast.Element, loader: Loader, stack: list[ModelRef],
                 errors: ErrorCollector) -> None:
    """The child instance declared by `el`, added to `inst` (left out when its type is bad)."""
    child_ref = loader.resolve_type(inst.ref, el.type_name, el.loc)
    if any(r.model is child_ref.model for r in stack):
        chain = " -> ".join(r.model.name for r in stack)
        raise BgcError(f"model `{child_ref.model.name}` instantiates itself (via {chain})", el.loc)
    mods: dict[str, ast.Arg] = {}
    for a in el.args:
        if a.name in mods:
            errors.add(BgcError(f"modifier `{a.name}` given twice", a.loc))
            continue
        mods[a.name] = a
    inst.names[el.name] = ("instance", el)
    inst.children[el.name] = _build(child_ref, el.name, f"{inst.prefix}{el.name}.", el.loc, mods, inst,
                                    loader, stack + [child_ref], errors)
