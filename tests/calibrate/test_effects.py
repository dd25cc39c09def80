"""The effect library: where each candidate may attach, and that each fragment is neutral at its
"no effect" values (the augmented model simulates exactly like the base model)."""
import numpy as np
import pytest

import bgc
from bgc.calibrate.effects import FAMILIES, augment, candidates
from bgc.pipeline import run

from .synthetic import FIXTURES

BASE = (FIXTURES / "valve_cylinder.bg").read_text()


def test_candidate_places_follow_the_structure():
    flat = run(source=BASE, until="flatten")["flatten"]
    t = np.linspace(0, 6, 50)
    cands = candidates(flat, {}, {"u": np.sin(t)}, 6.0)
    places = {(c.effect, c.location) for c in cands}
    assert {("coulomb_friction", "load"), ("viscous_friction", "load"), ("stribeck_friction", "load")} <= places
    assert {("external_leakage", "cap"), ("internal_leakage", "cap->rod_side"), ("dead_band", "u"),
            ("input_lag", "u")} <= places
    assert ("coulomb_friction", "cap") not in places          # friction only on 1-junctions
    assert {c.effect for c in cands} <= set(FAMILIES)


@pytest.mark.parametrize("family", ["viscous_friction", "coulomb_friction", "stribeck_friction",
                                    "external_leakage", "internal_leakage", "entrained_air",
                                    "dead_band", "input_lag"])
def test_fragment_is_neutral_without_the_effect(family):
    flat = run(source=BASE, until="flatten")["flatten"]
    t = np.linspace(0, 2, 101)
    u = 0.6 * np.sin(2 * np.pi * t / 2)
    probe = {"_probe_cap_e": 1e6 * np.ones(3), "_probe_load_f": 0.01 * np.ones(3)}
    cand = next(c for c in candidates(flat, probe, {"u": u}, 2.0) if c.effect == family)
    text = augment(BASE, "ValveCylinder", [cand])
    assert f"// added by bgc calibrate: {family}" in text
    model = bgc.compile(source=text)
    neutral = {name: (0.0 if family != "input_lag" else 1e-6) for name in cand.param_names()[:1]}
    if family == "stribeck_friction":
        neutral.update({cand.param_names()[1]: 0.0})
    r = model.simulate(times=t, inputs={"u": (t, u)}, params=neutral, rtol=1e-10, atol=1e-14)
    r0 = bgc.compile(source=BASE).simulate(times=t, inputs={"u": (t, u)}, rtol=1e-10, atol=1e-14)
    tol = 1e-3 if family == "input_lag" else 1e-7            # a 1 us lag is not exactly none
    assert np.max(np.abs(r["x"] - r0["x"])) <= tol * np.ptp(r0["x"])
