"""The library of candidate effects and where they may attach.

Every candidate is a bond graph fragment: an instance of a model of `libraries/effects/` bonded to
a junction of the model under calibration, or a change of how an input enters it (dead band, lag).
`augment` adds the fragments to a copy of the parsed model (bgc/frontend/edit.py), never to its
text; the printer (bgc/frontend/printer.py) writes the result as a plain .bg file.  A place inside a
module instance (`a.b.j`) gets its fragment in a private copy of that instance's model (scope.py).
"""
from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np

from ...middle import elements
from ...middle.elements import EFFORT, FLOW, JUNCTION, ONE_PORT
from ...frontend import ast, edit
from ...diagnostics import BgcError, Loc
from ...middle.graph import FlatGraph
from . import scope


@dataclass
class EffectParam:
    name: str          # parameter of the fragment (or of the transform)
    initial: float
    lo: float
    hi: float
    scale: float


@dataclass
class Fragment:
    """What a candidate adds to the top model: parameters (name, default, doc), elements (type, name,
    modifiers: numbers, names or expression nodes) and bonds (`src`, `dst`; `inst.port` names a port
    of an instance)."""

    params: list[tuple[str, float, str]] = field(default_factory=list)
    elements: list[tuple[str, str, dict]] = field(default_factory=list)
    bonds: list[tuple[str, str]] = field(default_factory=list)


@dataclass
class Candidate:
    effect: str                      # family, e.g. "coulomb_friction"
    location: str                    # junction name, "a->b", or input name
    params: list[EffectParam]
    fragment: Fragment = field(default_factory=Fragment)
    input_replacement: tuple[str, object] | None = None    # (input name, expression node replacing its uses)
    instance: str | None = None      # the effect instance whose modifiers `params` are; None: parameters
    scope: str = ""                  # the instance path the fragment is written in (`a.b`); "": the top model

    def param_names(self) -> list[str]:
        """The model's names of the candidate's parameters (`cal_load_coul.Fc`, `cal_u_tau`; inside
        instance `a.b`: `a.b.cal_j_coul.Fc`)."""
        prefix = f"{self.scope}." if self.scope else ""
        return [f"{prefix}{self.instance}.{p.name}" if self.instance else prefix + p.name for p in self.params]


FAMILIES = {
    "viscous_friction": "viscous friction F = b*v on a mechanical 1-junction (effects.ViscousFriction)",
    "coulomb_friction": "Coulomb friction F = Fc*tanh(v/v_eps) on a mechanical 1-junction (effects.CoulombFriction)",
    "stribeck_friction": "Stribeck friction (Fc + (Fs - Fc) exp(-(v/vs)^2)) tanh(v/v_eps) on a 1-junction (effects.StribeckFriction)",
    "end_stop": "contact with an end stop at x_max on a 1-junction (effects.EndStop)",
    "external_leakage": "leakage Q = G*p from a 0-junction to tank (effects.ExternalLeakage)",
    "internal_leakage": "leakage Q = G*(p_a - p_b) between two 0-junctions (effects.InternalLeakage)",
    "overflow": "a store spills above e_max: Q = k*(e - e_max) at a 0-junction (effects.Overflow)",
    "entrained_air": "free air in the oil at a 0-junction: pressure-dependent compliance (effects.EntrainedAir)",
    "overflow_split": "a store spills above e_max and a fraction frac reaches another store (effects.OverflowSplit)",
    "dead_band": "dead band of width d on an input: u -> 0 for |u| < d, u - d*sign(u) beyond",
    "input_lag": "first-order lag tau on an input: tau*du_eff/dt = u - u_eff (Se-1-R-C fragment)",
}


def _rms(x) -> float:
    x = np.asarray(x, float)
    return float(np.sqrt(np.mean(x ** 2))) if x.size else 0.0


def _reaches_capacitance(g: FlatGraph, start: str) -> bool:
    """Is a C on the same common-effort node as `start` (through 0-junctions, nested ones too)?"""
    seen, todo = {start}, [start]
    while todo:
        node = todo.pop()
        for b in g.bonds_of(node):
            other = b.other(node)
            entry = elements.kind(g.elements[other].kind) if other in g.elements else None
            if entry is None:
                continue
            if _is_capacitance(entry):
                return True
            if _is_junction(entry, EFFORT) and other not in seen:
                seen.add(other)
                todo.append(other)
    return False


def _is_capacitance(entry: elements.ElementKind) -> bool:
    """A storage element whose law gives the effort (a C)."""
    return entry.is_storage and entry.causality.sets == EFFORT


def _is_junction(entry: elements.ElementKind, common: str | None = None) -> bool:
    """A junction (of common `common`, EFFORT for a 0-junction, FLOW for a 1-junction)."""
    return entry.ports == JUNCTION and common in (None, entry.causality.sets)


def _probed(entry: elements.ElementKind) -> tuple[str, ...]:
    """The variables probed at an element: a junction's own variables, a one-port's e and f."""
    if entry.ports == JUNCTION:
        return entry.variables
    return ("e", "f") if entry.ports == ONE_PORT else ()


def _probe_name(name: str, var: str) -> str:
    """The output that probes `name.var` (an output name has no dots: `a.b.j` -> `a__b__j`)."""
    return f"_probe_{name.replace('.', '__')}_{var}"


def probe_outputs(g: FlatGraph) -> dict[str, str]:
    """Extra outputs that measure each place (top-level or inside an instance): name -> expression.
    An output of the top model reads a variable deep down by its path (`a.b.j.f`)."""
    probes = {}
    for name, el in g.elements.items():
        if not scope.is_place(g, name):
            continue
        for var in _probed(elements.kind(el.kind)):
            probes.setdefault(_probe_name(name, var), f"{name}.{var}")
    return probes


def _by_place(g: FlatGraph, probe: dict) -> dict:
    """The probed signals also under the flat names of their places (`_probe_a.b.j_f`)."""
    out = dict(probe)
    for name, el in g.elements.items():
        for var in _probed(elements.kind(el.kind)) if "." in name else ():
            if _probe_name(name, var) in probe:
                out[f"_probe_{name}_{var}"] = probe[_probe_name(name, var)]
    return out


def candidates(g: FlatGraph, probe: dict[str, np.ndarray], inputs: dict[str, np.ndarray],
               t_span: float, families=None) -> list[Candidate]:
    """Every candidate effect at every admissible place, with scales from the base run.  A place inside an
    instance (`a.b.j`) gives a candidate written in that instance (`scope.scoped`)."""
    families = set(families or FAMILIES)
    probe = _by_place(g, probe)
    out: list[Candidate] = []
    junctions = {n: el for n, el in g.elements.items() if scope.is_place(g, n) and _is_junction(elements.kind(el.kind))}

    def attached(j):
        return [b.other(j) for b in g.bonds_of(j) if b.other(j) in g.elements]

    k = 0
    for j, el in junctions.items():
        k += 1
        tag = f"cal_{j}"
        near = attached(j)
        if _is_junction(elements.kind(el.kind), FLOW):
            v = _rms(probe.get(f"_probe_{j}_f", [])) or 1.0
            F = max([_rms(probe.get(f"_probe_{n}_e", [])) for n in near] + [0.0]) or 1.0
            x = np.asarray(probe.get(f"_probe_{j}_x", [0.0]), float)
            if "viscous_friction" in families:
                out.append(Candidate("viscous_friction", j, [EffectParam("b", 0.0, 0.0, 1e3 * F / v, F / v)],
                                     **_instance("effects.ViscousFriction", f"{tag}_visc", {}, j)))
            if "coulomb_friction" in families:
                out.append(Candidate("coulomb_friction", j, [EffectParam("Fc", 0.0, 0.0, 10 * F, F)],
                                     **_instance("effects.CoulombFriction", f"{tag}_coul", {"v_eps": 0.01 * v}, j)))
            if "stribeck_friction" in families:
                out.append(Candidate("stribeck_friction", j,
                                     [EffectParam("Fc", 0.0, 0.0, 10 * F, F), EffectParam("Fs", 0.0, 0.0, 20 * F, F),
                                      EffectParam("vs", 0.1 * v, 1e-3 * v, 10 * v, v)],
                                     **_instance("effects.StribeckFriction", f"{tag}_strib", {"v_eps": 0.01 * v}, j)))
            if "end_stop" in families and x.size > 1 and np.ptp(x) > 0:
                span = float(np.ptp(x))
                out.append(Candidate("end_stop", j, [EffectParam("x_max", float(x.max()), float(x.min()),
                                                                 float(x.max()) + span, span),
                                                    EffectParam("k", 0.0, 0.0, 1e4 * F / span, F / span)],
                                     **_instance("effects.EndStop", f"{tag}_stop", {"x": f"{j}.x"}, j)))
        else:
            p = _rms(probe.get(f"_probe_{j}_e", [])) or 1.0
            Q = max([_rms(probe.get(f"_probe_{n}_f", [])) for n in near] + [0.0]) or 1.0
            e = np.asarray(probe.get(f"_probe_{j}_e", [0.0]), float)
            if "external_leakage" in families:
                out.append(Candidate("external_leakage", j, [EffectParam("G", 0.0, 0.0, 100 * Q / p, Q / p)],
                                     **_instance("effects.ExternalLeakage", f"{tag}_leak", {}, j)))
            if "entrained_air" in families and _reaches_capacitance(g, j):
                V = max(1e-3 * Q * t_span, 1e-9)        # air volume scale: a fraction of what flows
                out.append(Candidate("entrained_air", j, [EffectParam("V_air", 0.0, 0.0, 1e3 * V, V)],
                                     **_instance("effects.EntrainedAir", f"{tag}_air", {}, j)))
            if "overflow" in families and e.size > 1 and np.ptp(e) > 0:
                span = float(np.ptp(e))
                out.append(Candidate("overflow", j, [EffectParam("e_max", float(e.max()), float(e.min()),
                                                                 float(e.max()) + span, span),
                                                    EffectParam("k", 0.0, 0.0, 1e3 * Q / span, Q / span)],
                                     **_instance("effects.Overflow", f"{tag}_spill", {"w": 1e-3 * span}, j)))
    zeros = [j for j, el in junctions.items() if _is_junction(elements.kind(el.kind), EFFORT)]
    if "internal_leakage" in families:
        for i, a in enumerate(zeros):
            for b in zeros[i + 1:]:
                p = max(_rms(probe.get(f"_probe_{a}_e", [])), _rms(probe.get(f"_probe_{b}_e", []))) or 1.0
                Q = max([_rms(probe.get(f"_probe_{n}_f", [])) for n in attached(a) + attached(b)] + [0.0]) or 1.0
                tag = f"cal_{a}_{b}"
                out.append(Candidate("internal_leakage", f"{a}->{b}", [EffectParam("G", 0.0, 0.0, 100 * Q / p, Q / p)],
                                     **_instance("effects.InternalLeakage", f"{tag}_leak", {}, a, b)))
    if "overflow_split" in families:
        for a in zeros:
            e = np.asarray(probe.get(f"_probe_{a}_e", [0.0]), float)
            if e.size < 2 or np.ptp(e) <= 0:
                continue
            span = float(np.ptp(e))
            Q = max([_rms(probe.get(f"_probe_{n}_f", [])) for n in attached(a)] + [0.0]) or 1.0
            for b in zeros:
                if b == a:
                    continue
                tag = f"cal_{a}_{b}_split"
                out.append(Candidate("overflow_split", f"{a}->{b}",
                                     [EffectParam("e_max", float(e.max()), float(e.min()), float(e.max()) + span, span),
                                      EffectParam("k", 0.0, 0.0, 1e3 * Q / span, Q / span),
                                      EffectParam("frac", 0.5, 0.0, 1.0, 1.0)],
                                     **_instance("effects.OverflowSplit", tag, {"w": 1e-3 * span}, a, b)))
    for u, values in inputs.items():
        span = float(np.ptp(values)) or 1.0
        if "dead_band" in families:
            d = f"cal_{u}_deadband"
            out.append(Candidate("dead_band", u, [EffectParam(d, 0.0, 0.0, span, 0.1 * span)],
                                 Fragment(params=[(d, 0.0, f"dead band of input {u}")]),
                                 input_replacement=(u, _dead_band(u, d))))
        if "input_lag" in families:
            out.append(_input_lag(u, float(values[0]), t_span))
    return [c for c in map(scope.scoped, out) if c is not None]


def _instance(type_name: str, name: str, args: dict, a: str, b: str | None = None) -> dict:
    """The Candidate fields of an effect instance `name` bonded from junction `a` to its port `a`
    (and from its port `b` to junction `b`): its fragment, and that its parameters are its modifiers."""
    bonds = [(a, f"{name}.a")] + ([(f"{name}.b", b)] if b else [])
    return {"fragment": Fragment(elements=[(type_name, name, args)], bonds=bonds), "instance": name}


def _dead_band(u: str, d: str):
    """`if abs(u) < d then 0 else u - d*sign(u)`."""
    return edit.if_expr(edit.binop("<", edit.call("abs", edit.ref(u)), d), 0.0,
                        edit.binop("-", u, edit.binop("*", d, edit.call("sign", edit.ref(u)))))


def _input_lag(u: str, u0: float, t_span: float) -> Candidate:
    """A first-order lag of input u: Se(u) - 1 - R(tau), C(1) starting at u's first value; the
    input's uses become the C's state."""
    tau = f"cal_{u}_tau"
    src, j, r, c = f"cal_{u}_src", f"cal_{u}_lagj", f"cal_{u}_lagr", f"cal_{u}_lag"
    fragment = Fragment(params=[(tau, 1e-3 * t_span, f"s, lag of input {u}")],
                        elements=[("Se", src, {"e": u}), ("1", j, {}), ("R", r, {"r": tau}),
                                  ("C", c, {"c": 1.0, "q0": u0})],
                        bonds=[(src, j), (j, r), (j, c)])
    return Candidate("input_lag", u, [EffectParam(tau, 1e-3 * t_span, 1e-4 * t_span, 0.5 * t_span, 0.02 * t_span)],
                     fragment, input_replacement=(u, edit.ref(f"{c}.q")))


# ---- writing the augmented model (as a tree) ------------------------------------------------------
def augment(tree: ast.SourceFile, model: str, cands: list[Candidate]) -> ast.SourceFile:
    """A copy of `tree` with the candidates' fragments added to its model `model`, or for a candidate
    inside an instance to that instance's private copy of its model (scope.localise); `tree` is kept."""
    out = copy.deepcopy(tree)
    for c in cands:
        attach(scope.localise(out, model, c.scope), c)
    return out


def attach(m: ast.ModelDef, c: Candidate) -> None:
    """Add one candidate to the model `m`: first the input's uses are replaced (so that the fragment's
    own use of the raw input stays), then its parameters, elements and bonds are declared.  Each added
    declaration says in its doc string that calibrate added it, and its location names the effect."""
    note = f"added by bgc calibrate: {c.effect} at {c.location}"
    loc = Loc(f"<{note}>")
    if c.input_replacement:
        u, expr = c.input_replacement
        edit.replace_uses(m, u, expr)
    for name, default, doc in c.fragment.params:
        edit.add_param(m, name, edit.number(default, loc), f"{doc}; {note}" if doc else note, loc)
    for type_name, name, args in c.fragment.elements:
        edit.add_element(m, type_name, name, args, note, loc)
    for src, dst in c.fragment.bonds:
        edit.add_bond(m, src, dst, loc)


def set_value(tree: ast.SourceFile, model: str, name: str, value: float) -> None:
    """Write a fitted value into `tree` (in place): `k` is the default of a parameter of the top model
    `model`, `tank.q0` or `cal_load_coul.Fc` a modifier of its element.  A deeper name is a modifier of the
    declaration that holds it, in the private copy of the model above it (scope.set_deep_value):
    `a.b.k` is `b(k = ...)` in the copy of the model of `a`, so other instances keep their values."""
    if "." not in name:
        edit.set_param_default(edit.find_model(tree, model), name, value)
        return
    try:
        scope.set_deep_value(tree, model, name, value)
    except BgcError as err:
        raise BgcError(f"the fitted value of `{name}` cannot be written into model `{model}`", None,
                       hint=f"{err.message}; {err.hint}" if err.hint else err.message) from None


def with_values(tree: ast.SourceFile, model: str, values: dict[str, float]) -> ast.SourceFile:
    """A copy of `tree` whose model `model` (and the copies of models inside it that calibrate made, or
    makes now, for one instance) carries `values` (fitted parameters, base and effects)."""
    out = copy.deepcopy(tree)
    for name, value in values.items():
        if not name.startswith("@"):          # data-side settings are not model parameters
            set_value(out, model, name, value)
    return out


def with_probes(tree: ast.SourceFile, model: str, probes: dict[str, str]) -> ast.SourceFile:
    """A copy of `tree` with an output per probe (name -> measured variable, `cap.e`)."""
    out = copy.deepcopy(tree)
    m = edit.find_model(out, model)
    for name, variable in probes.items():
        edit.add_output(m, name, edit.ref(variable))
    return out
