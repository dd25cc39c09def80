"""The compiler as a declared list of passes, each from one plain data structure to the next:

    parse      source text      -> SourceFile (AST)
    elaborate  SourceFile       -> Instance tree (imports and instances resolved)
    flatten    Instance         -> FlatGraph
    causality  FlatGraph        -> CausalGraph
    equations  CausalGraph      -> Equations (sorted, loops solved)
    jacobian   Equations        -> Jacobian
    codegen    Equations+Jac    -> CModel (C source)
    build      CModel           -> library folder (cached)
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass, field

from . import __version__
from .backend_c.build import build_library, cache_key, cached, output_folder
from .backend_c.emit import emit_c
from .causality import assign_causality
from .equations import derive_equations
from .frontend.diagnostics import BgcError
from .frontend.elaborate import elaborate
from .frontend.flatten import flatten
from .frontend.ast import SourceFile
from .frontend.loader import Loader, environment_search_path
from .frontend.parser import parse_file, parse_source
from .jacobian import jacobian

PASSES = ["parse", "elaborate", "flatten", "causality", "equations", "jacobian", "codegen", "build"]


@dataclass
class Compilation:
    """What the passes produced so far, with their timings (seconds)."""

    path: str
    results: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)
    cache_hit: bool = False

    def __getitem__(self, name):
        return self.results[name]

    def dump(self, name: str) -> str:
        value = self.results[name]
        if name == "parse":
            from .frontend.ast import format_source_file
            return format_source_file(value)
        if name == "build":
            return str(value)
        return value.format()

    def report(self) -> str:
        """The `bgc check` summary: states, causality, loops, eliminated storage."""
        eq, cg = self.results["equations"], self.results["causality"]
        g = cg.graph
        kinds = {}
        for el in g.elements.values():
            kind = f"{el.kind}-junction" if el.kind in ("0", "1") else el.kind
            kinds[kind] = kinds.get(kind, 0) + 1
        lines = [f"model {g.name}: {len(eq.states)} states, {len(g.bonds)} bonds, "
                 + ", ".join(f"{n} {k}" for k, n in sorted(kinds.items())),
                 "states: " + (", ".join(s.name for s in eq.states) or "none")]
        integral = [n for n, e in g.elements.items() if e.kind in ("I", "C") and n not in cg.derivative]
        lines.append(f"causality: {len(integral)} storage in integral causality, "
                     f"{len(cg.derivative)} in derivative causality"
                     + (f" ({', '.join(cg.derivative)})" if cg.derivative else ""))
        if not eq.loops:
            lines.append("algebraic loops: none")
        for lp in eq.loops:
            what = ", ".join(lp.r_elements or lp.elements)
            if lp.derivative_causality and not lp.r_elements:
                how = {"linear": "symbolically", "linear-numeric": "as a linear system (mass matrix) in C",
                       "newton": "by Newton iteration in C"}[lp.method]
                lines.append(f"dependent storage eliminated: {', '.join(lp.derivative_causality)} "
                             f"(solved {how} for {', '.join(lp.tears)})")
            else:
                how = {"linear": "symbolically (linear)", "linear-numeric": "as a linear system in C",
                       "newton": "by Newton iteration in C"}[lp.method]
                lines.append(f"algebraic loop solved {how}: {what} (tear: {', '.join(lp.tears)})")
        for k, m, loc in cg.diagnostics.items + eq.diagnostics.items:
            if k == "warning":
                lines.append(f"{loc}: warning: {m}")
        if not self.results.get("jacobian", None) or self.results["jacobian"].analytic:
            lines.append("jacobian: analytic")
        else:
            lines.append("jacobian: difference quotients (Newton block too large for the analytic form)")
        return "\n".join(lines)


def _parse(path, source, tree):
    """The parse pass: `path` is always a file name, `source` always text, `tree` an already parsed
    SourceFile, used as it is (exactly one of the three)."""
    if sum(x is not None for x in (path, source, tree)) != 1:
        raise TypeError("pass exactly one of: a .bg file path, source text as source=..., "
                        "a parsed SourceFile as tree=...")
    if tree is not None:
        if not isinstance(tree, SourceFile):
            raise TypeError(f"tree= takes a parsed SourceFile, not {type(tree).__name__}")
        return tree
    if source is not None:
        return parse_source(str(source))
    if "\n" in str(path) and not os.path.exists(path):   # text where a path belongs: say how to pass text
        first = str(path).splitlines()[0]
        raise BgcError(f"cannot read model file `{first}...`: no such file",
                       hint="a positional argument is a file path; pass source text as source=...")
    return parse_file(path)


def _name_of(path, source, tree) -> str:
    """What the compilation is called: the file, `<string>` for text, the tree's own path."""
    if tree is not None and isinstance(tree, SourceFile):
        return tree.path
    return "<string>" if source is not None else str(path)


def run(path=None, *, source: str | None = None, tree: SourceFile | None = None, model: str | None = None,
        until: str = "build", out_dir=None, use_cache: bool = True, search_path=None) -> Compilation:
    """Run the passes up to and including `until` on the file `path`, the text `source` or the parsed
    (and perhaps edited) `tree` -- exactly one of them; a tree is read, never changed.

    A positional argument is always a path (a file named `model x.bg` is a file, not text).
    Imports are searched in the model file's folder, bgc's libraries, the folders of `search_path`,
    then those of $BGC_PATH (read here, once)."""
    if until not in PASSES:
        raise BgcError(f"no pass named `{until}`", None, hint="passes: " + ", ".join(PASSES))
    if until == "build" and out_dir is not None:
        out_dir = output_folder(out_dir)       # absolute, and refused before any work if unusable
    comp = Compilation(_name_of(path, source, tree))
    stop = PASSES.index(until)
    loader = Loader(search_path=[*(search_path or ()), *environment_search_path()])

    def step(name, fn, *args):
        t0 = time.perf_counter()
        comp.results[name] = fn(*args)
        comp.timings[name] = time.perf_counter() - t0
        return comp.results[name]

    sf = step("parse", _parse, path, source, tree)
    if stop < 1:
        return comp
    inst = step("elaborate", elaborate, sf, model, loader)
    if stop < 2:
        return comp
    flat = step("flatten", flatten, inst)
    if stop < 3:
        return comp
    key = cache_key(flat.format())
    hit = cached(key) if until == "build" and use_cache and out_dir is None else None
    if hit:
        comp.cache_hit = True
        comp.results["build"] = hit
        comp.timings["build"] = 0.0
        return comp
    cg = step("causality", assign_causality, flat)
    if stop < 4:
        return comp
    eq = step("equations", derive_equations, cg)
    if stop < 5:
        return comp
    jac = step("jacobian", jacobian, eq)
    if stop < 6:
        return comp
    cm = step("codegen", emit_c, eq, jac, __version__)
    if stop < 7:
        return comp
    meta = {"name": flat.name, "states": cm.states, "state_starts": cm.state_starts, "params": cm.params,
            "param_docs": cm.param_docs, "inputs": cm.inputs, "input_defaults": cm.input_defaults,
            "outputs": cm.outputs, "experiment": flat.experiment, "report": comp.report(),
            "analytic_jacobian": cm.analytic_jacobian, "newton_blocks": cm.info["newton_blocks"],
            "version": __version__}
    step("build", build_library, cm, key, meta, out_dir)
    return comp
