"""The library of candidate effects and where they may attach.

Every candidate is a bond graph fragment: an instance of a model of `libraries/effects/` bonded to
a junction of the model under calibration, or a change of how an input enters it (dead band, lag).
`augment` writes the model text with the fragment added, so the result is a plain .bg file.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from .. import elements
from ..elements import EFFORT, FLOW, JUNCTION, ONE_PORT
from ..graph import FlatGraph


@dataclass
class EffectParam:
    name: str          # parameter of the fragment (or of the transform)
    initial: float
    lo: float
    hi: float
    scale: float


@dataclass
class Candidate:
    effect: str                      # family, e.g. "coulomb_friction"
    location: str                    # junction name, "a->b", or input name
    params: list[EffectParam]
    declarations: list[str] = field(default_factory=list)   # lines to add to the top model
    input_replacement: tuple[str, str] | None = None       # (input name, expression replacing its uses)
    tag: str = ""

    def param_names(self) -> list[str]:
        return [f"{self.tag}.{p.name}" if self.declarations and not self.input_replacement else p.name
                for p in self.params]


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


def probe_outputs(g: FlatGraph) -> dict[str, str]:
    """Extra outputs that measure each top-level site: name -> expression."""
    probes = {}
    for name, el in g.elements.items():
        if "." in name:
            continue
        for var in _probed(elements.kind(el.kind)):
            probes[f"_probe_{name}_{var}"] = f"{name}.{var}"
    return probes


def candidates(g: FlatGraph, probe: dict[str, np.ndarray], inputs: dict[str, np.ndarray],
               t_span: float, families=None) -> list[Candidate]:
    """Every candidate effect at every admissible top-level place, with scales from the base run."""
    families = set(families or FAMILIES)
    out: list[Candidate] = []
    junctions = {n: el for n, el in g.elements.items() if "." not in n and _is_junction(elements.kind(el.kind))}

    def attached(j):
        return [b.other(j) for b in g.bonds_of(j) if "." not in b.other(j) and b.other(j) in g.elements]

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
                                     [f"effects.ViscousFriction {tag}_visc;", f"bond {j} -> {tag}_visc.a;"],
                                     tag=f"{tag}_visc"))
            if "coulomb_friction" in families:
                out.append(Candidate("coulomb_friction", j, [EffectParam("Fc", 0.0, 0.0, 10 * F, F)],
                                     [f"effects.CoulombFriction {tag}_coul(v_eps = {0.01 * v!r});",
                                      f"bond {j} -> {tag}_coul.a;"], tag=f"{tag}_coul"))
            if "stribeck_friction" in families:
                out.append(Candidate("stribeck_friction", j,
                                     [EffectParam("Fc", 0.0, 0.0, 10 * F, F), EffectParam("Fs", 0.0, 0.0, 20 * F, F),
                                      EffectParam("vs", 0.1 * v, 1e-3 * v, 10 * v, v)],
                                     [f"effects.StribeckFriction {tag}_strib(v_eps = {0.01 * v!r});",
                                      f"bond {j} -> {tag}_strib.a;"], tag=f"{tag}_strib"))
            if "end_stop" in families and x.size > 1 and np.ptp(x) > 0:
                span = float(np.ptp(x))
                out.append(Candidate("end_stop", j, [EffectParam("x_max", float(x.max()), float(x.min()),
                                                                 float(x.max()) + span, span),
                                                    EffectParam("k", 0.0, 0.0, 1e4 * F / span, F / span)],
                                     [f"effects.EndStop {tag}_stop(x = {j}.x);", f"bond {j} -> {tag}_stop.a;"],
                                     tag=f"{tag}_stop"))
        else:
            p = _rms(probe.get(f"_probe_{j}_e", [])) or 1.0
            Q = max([_rms(probe.get(f"_probe_{n}_f", [])) for n in near] + [0.0]) or 1.0
            e = np.asarray(probe.get(f"_probe_{j}_e", [0.0]), float)
            if "external_leakage" in families:
                out.append(Candidate("external_leakage", j, [EffectParam("G", 0.0, 0.0, 100 * Q / p, Q / p)],
                                     [f"effects.ExternalLeakage {tag}_leak;", f"bond {j} -> {tag}_leak.a;"],
                                     tag=f"{tag}_leak"))
            if "entrained_air" in families and _reaches_capacitance(g, j):
                V = max(1e-3 * Q * t_span, 1e-9)        # air volume scale: a fraction of what flows
                out.append(Candidate("entrained_air", j, [EffectParam("V_air", 0.0, 0.0, 1e3 * V, V)],
                                     [f"effects.EntrainedAir {tag}_air;", f"bond {j} -> {tag}_air.a;"],
                                     tag=f"{tag}_air"))
            if "overflow" in families and e.size > 1 and np.ptp(e) > 0:
                span = float(np.ptp(e))
                out.append(Candidate("overflow", j, [EffectParam("e_max", float(e.max()), float(e.min()),
                                                                 float(e.max()) + span, span),
                                                    EffectParam("k", 0.0, 0.0, 1e3 * Q / span, Q / span)],
                                     [f"effects.Overflow {tag}_spill(w = {1e-3 * span!r});",
                                      f"bond {j} -> {tag}_spill.a;"], tag=f"{tag}_spill"))
    zeros = [j for j, el in junctions.items() if _is_junction(elements.kind(el.kind), EFFORT)]
    if "internal_leakage" in families:
        for i, a in enumerate(zeros):
            for b in zeros[i + 1:]:
                p = max(_rms(probe.get(f"_probe_{a}_e", [])), _rms(probe.get(f"_probe_{b}_e", []))) or 1.0
                Q = max([_rms(probe.get(f"_probe_{n}_f", [])) for n in attached(a) + attached(b)] + [0.0]) or 1.0
                tag = f"cal_{a}_{b}"
                out.append(Candidate("internal_leakage", f"{a}->{b}", [EffectParam("G", 0.0, 0.0, 100 * Q / p, Q / p)],
                                     [f"effects.InternalLeakage {tag}_leak;", f"bond {a} -> {tag}_leak.a;",
                                      f"bond {tag}_leak.b -> {b};"], tag=f"{tag}_leak"))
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
                                     [f"effects.OverflowSplit {tag}(w = {1e-3 * span!r});", f"bond {a} -> {tag}.a;",
                                      f"bond {tag}.b -> {b};"], tag=tag))
    for u, values in inputs.items():
        span = float(np.ptp(values)) or 1.0
        if "dead_band" in families:
            d = f"cal_{u}_deadband"
            out.append(Candidate("dead_band", u, [EffectParam(d, 0.0, 0.0, span, 0.1 * span)],
                                 [f'parameter {d} = 0.0 "dead band of input {u}";'],
                                 input_replacement=(u, f"(if abs({u}) < {d} then 0 else {u} - {d}*sign({u}))"),
                                 tag=d))
        if "input_lag" in families:
            tau = f"cal_{u}_tau"
            u0 = float(values[0])
            decl = [f'parameter {tau} = {1e-3 * t_span!r} "s, lag of input {u}";',
                    f"Se cal_{u}_src(e = {u});", f"1 cal_{u}_lagj;", f"R cal_{u}_lagr(r = {tau});",
                    f"C cal_{u}_lag(c = 1.0, q0 = {u0!r});",
                    f"bond cal_{u}_src -> cal_{u}_lagj;", f"bond cal_{u}_lagj -> cal_{u}_lagr;",
                    f"bond cal_{u}_lagj -> cal_{u}_lag;"]
            out.append(Candidate("input_lag", u, [EffectParam(tau, 1e-3 * t_span, 1e-4 * t_span, 0.5 * t_span,
                                                              0.02 * t_span)],
                                 decl, input_replacement=(u, f"cal_{u}_lag.q"), tag=tau))
    return out


# ---- writing the augmented model ------------------------------------------------------------
_TOKEN = re.compile(r'"[^"\n]*"|//[^\n]*|/\*.*?\*/|[A-Za-z_][A-Za-z0-9_.]*|.', re.S)


def _replace_name(body: str, name: str, expr: str, skip_prefixes=()) -> str:
    """Replace uses of the bare name `name` in model text (not in strings or comments)."""
    out = []
    for m in _TOKEN.finditer(body):
        tok = m.group(0)
        out.append(expr if tok == name else tok)
    return "".join(out)


def model_span(text: str, name: str) -> tuple[int, int, int]:
    """(start of `model NAME`, end of its header line, start of `end NAME;`)."""
    start = re.search(rf"\bmodel\s+{re.escape(name)}\b", text)
    end = None
    for m in re.finditer(rf"\bend\s+{re.escape(name)}\s*;", text):
        end = m
    if not start or not end:
        raise ValueError(f"cannot find model {name} in the source text")
    header_end = text.index("\n", start.end()) + 1 if "\n" in text[start.end():end.start()] else start.end()
    return start.start(), header_end, end.start()


def augment(text: str, model: str, cands: list[Candidate], values: dict[str, float] | None = None) -> str:
    """The model text with the candidates' fragments added to the top model `model`."""
    values = values or {}
    start, header_end, end = model_span(text, model)
    body = text[header_end:end]
    added = []
    for c in cands:
        lines = list(c.declarations)
        if c.input_replacement:
            u, expr = c.input_replacement
            body = _replace_name_outside_decl(body, u, expr)
        for p in c.params:
            key = f"{c.tag}.{p.name}" if not c.input_replacement else p.name
            if key in values:
                lines = [_set_param(l, c, p, values[key]) for l in lines]
        added.append(f"  // added by bgc calibrate: {c.effect} at {c.location}")
        added += ["  " + l for l in lines]
    return text[:header_end] + body + "\n".join(added) + "\n" + text[end:]


def _replace_name_outside_decl(body: str, u: str, expr: str) -> str:
    """Replace uses of input u, keeping its own declaration `input u ...;`."""
    lines = body.split("\n")
    out = []
    for line in lines:
        if re.match(rf"\s*input\s+{re.escape(u)}\b", line):
            out.append(line)
        else:
            out.append(_replace_name(line, u, expr))
    return "\n".join(out)


def _set_param(line: str, c: Candidate, p: EffectParam, value: float) -> str:
    if c.input_replacement:
        return re.sub(rf"(parameter\s+{re.escape(p.name)}\s*=\s*)[^\s\"]+", rf"\g<1>{value!r}", line)
    m = re.match(rf"(effects\.\w+\s+{re.escape(c.tag)})(\((.*)\))?;", line)
    if not m:
        return line
    args = [a for a in (m.group(3) or "").split(",") if a.strip() and not a.strip().startswith(f"{p.name} ")
            and not a.strip().startswith(f"{p.name}=")]
    args.append(f"{p.name} = {value!r}")
    return f"{m.group(1)}({', '.join(a.strip() for a in args)});"
