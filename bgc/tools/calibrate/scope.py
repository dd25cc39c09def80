"""Places inside module instances: how calibrate edits ONE instance of a model.

A junction `a.b.j` (junction `j` of the model of instance `b`, itself inside the model of instance `a`)
cannot be reached by a bond from the top model, and editing the model of `b` would change every
instance of it.  So an edit at scope `a.b` is written into private copies: the models along the path
are copied under new names (`Circuit_cal`, `Boom_cal`), the instances on the path are retargeted to
the copies, and the edit is made in the innermost copy.  Each copy's doc string says which instance it
was made for; a later edit of the same path finds it there and reuses it, so every effect and value
of one path shares one set of copies.

A fitted value of a deep name `a.b.x` (a parameter `x` of the model of `b`, or `a.b.el.attr`, a
modifier of element `el`) is written as a modifier of the declaration that holds it: `x` on the
declaration of `b` in the model of `a` (`Boom b(x = 3.0)`), which needs only the path `a` localised;
the model of `b` is copied only when an element inside it carries the value.

Only models of the file being calibrated can be copied: an instance of a library model
(`hydraulics.Cylinder cyl`) is left alone, and its junctions are not places.
"""
from __future__ import annotations

import dataclasses

from ...diagnostics import BgcError
from ...frontend import ast, edit
from ...middle import elements
from ...middle.graph import FlatGraph


def split(name: str) -> tuple[str, str]:
    """A flat name as (instance path, local name): `a.b.j` -> (`a.b`, `j`), `j` -> (``, `j`)."""
    scope, _, local = name.rpartition(".")
    return scope, local


def is_place(g: FlatGraph, name: str) -> bool:
    """May a candidate attach at element `name` of the flat graph?  A top-level element may (the effects
    library decides which ones it takes), one inside an instance only when it was written in the file
    being calibrated (so that the models on its path can be copied): not inside a library model, not in
    a fragment that calibrate added (those are located at `<added by bgc calibrate ...>`)."""
    if "." not in name:
        return True
    return g.elements[name].loc.file == g.source_file


def marker(top: str, path: str) -> str:
    """The words in a copy's doc string that say which instance it was made for."""
    return f"made by bgc calibrate for instance `{path}` of model `{top}`"


def localise(sf: ast.SourceFile, top: str, path: str) -> ast.ModelDef:
    """The model of instance `path` of `top` in `sf`, made private to that instance: each model along the
    path is copied once (reused when a copy for that instance is there already) and the instance
    retargeted to its copy.  `path` "" is the top model itself.  Edits `sf` in place."""
    m = edit.find_model(sf, top)
    done: list[str] = []
    for part in path.split(".") if path else []:
        done.append(part)
        here = ".".join(done)
        target = _model_of(sf, m, part, here)
        if marker(top, here) not in target.doc:
            name = edit.free_model_name(sf, f"{target.name}_cal")
            doc = f"a copy of {target.name} {marker(top, here)}" + (f"; {target.doc}" if target.doc else "")
            target = edit.copy_model(sf, target.name, name, doc, before=top)
            edit.set_type(m, part, name)
        m = target
    return m


def _model_of(sf: ast.SourceFile, parent: ast.ModelDef, name: str, path: str) -> ast.ModelDef:
    """The model definition (in `sf`) that the element `name` of `parent` is an instance of."""
    el = next((e for e in parent.elements if e.name == name), None)
    if el is None:
        raise BgcError(f"model `{parent.name}` has no instance `{name}` (on the path `{path}`)", parent.loc)
    if elements.is_primitive(el.type_name):
        raise BgcError(f"`{path}` is a {el.type_name} element, not an instance of a model", el.loc)
    model = next((m for m in sf.models if m.name == el.type_name), None)
    if model is None or "." in el.type_name:
        raise BgcError(f"instance `{path}` is an instance of `{el.type_name}`, a model of another file", el.loc,
                       hint="calibrate copies only models of the file it calibrates; copy the model into "
                            "that file to calibrate inside its instances")
    return model


def set_deep_value(sf: ast.SourceFile, top: str, name: str, value: float) -> None:
    """Write the value of a dotted flat name (`a.k`, `a.b.x`, `a.b.el.attr`) as a modifier of the declaration
    that holds it (`a`, `b`, `el`), in the model of the path above it: the top model for `a.k` (no copy),
    else the private copy that `localise` makes or finds."""
    parts = name.split(".")
    holder = localise(sf, top, ".".join(parts[:-2]))
    edit.set_modifier(holder, parts[-2], parts[-1], value)


# ---- candidates inside instances --------------------------------------------------------------------
def scoped(c):
    """The candidate `c` (built with flat names: places `a.b.j`, fragment names `cal_a_b_j_coul`) written
    for the model of its places' instance: `scope` is that instance's path, the fragment's bonds name the
    local junctions and its declarations get local names (`cal_j_coul`).  A candidate whose places lie in
    different instances cannot be one fragment (no bond reaches into an instance): None."""
    frag = c.fragment
    declared = {name for _, name, _ in frag.elements} | {name for name, _, _ in frag.params}
    places = [n for bond in frag.bonds for n in bond if _declared_head(n, declared) is None]
    if not places and "->" not in c.location and c.input_replacement is None:
        places = [c.location]                         # a fragment without bonds: the element it changes
    scopes = {split(p)[0] for p in places}
    if len(scopes) > 1:
        return None
    scope = scopes.pop() if scopes else ""
    if not scope:
        return c
    if c.input_replacement is not None:
        return None                                   # inputs are the top model's
    tagged = scope.replace(".", "_") + "_"          # the place's path inside a fragment name: cal_a_b_j_coul
    renamed = {d: d.replace(f"{scope}.", "").replace(tagged, "", 1).replace(".", "_") for d in declared}

    def local(name: str) -> str:
        head = _declared_head(name, declared)
        if head is not None:
            return renamed[head] + name[len(head):]
        if name.startswith(f"{scope}."):
            return name[len(scope) + 1:]
        if "." not in name:
            return name                               # a built-in or law variable (`t`, `f`)
        raise _Outside(name)

    try:
        fragment = dataclasses.replace(
            frag, params=[(local(n), default, doc) for n, default, doc in frag.params],
            elements=[(t, local(n), {k: _local_value(v, local) for k, v in args.items()})
                      for t, n, args in frag.elements],
            bonds=[(local(a), local(b)) for a, b in frag.bonds])
    except _Outside:
        return None                                   # the fragment reads something outside the instance
    params = c.params if c.instance else [dataclasses.replace(p, name=local(p.name)) for p in c.params]
    return dataclasses.replace(c, fragment=fragment, params=params, scope=scope,
                               instance=local(c.instance) if c.instance else None)


def _declared_head(name: str, declared: set[str]) -> str | None:
    """The fragment's declaration that `name` is or names a member of (`cal_a.j_coul.a`), or None."""
    heads = [d for d in declared if name == d or name.startswith(f"{d}.")]
    return max(heads, key=len) if heads else None


class _Outside(Exception):
    """A fragment name that is neither the fragment's own nor inside the candidate's instance."""


def _local_value(value, local):
    """A modifier value with its names made local: a name (str), an expression (its Refs), a number."""
    if isinstance(value, str):
        return local(value)
    if isinstance(value, (int, float)):
        return value
    out = edit.copy_tree(value)
    todo = [out]
    while todo:
        node = todo.pop()
        if isinstance(node, ast.Ref):
            node.parts = tuple(local(node.name).split("."))
        todo.extend(ast.children(node))
    return out

