"""Candidates and fitted values inside module instances (issue 11 §3): an edit at `rig.s2` is written into
private copies of the models on that path, so the other instance of the same model is unchanged."""
import numpy as np
import pytest

import bgc
from bgc.frontend.parser import parse_source
from bgc.frontend.printer import format_source
from bgc.pipeline import run
from bgc.tools.calibrate import calibrate
from bgc.tools.calibrate.effects import (Candidate, EffectParam, Fragment, augment, candidates, probe_outputs,
                                         with_probes, with_values)
from bgc.tools.calibrate.scope import scoped

from .synthetic import FIXTURES, Case, make_data

RIG = FIXTURES / "two_stage_rig.bg"
FAMILIES = ["coulomb_friction", "viscous_friction"]


def rig_tree():
    return parse_source(RIG.read_text(), str(RIG))


def rig_candidates(families=FAMILIES):
    flat = run(tree=rig_tree(), model="RigTop", until="flatten")["flatten"]
    return {(c.effect, c.location): c for c in candidates(flat, {}, {"u": np.ones(3)}, 6.0, families)}


def simulate(model, params=None):
    t = np.linspace(0.0, 3.0, 151)
    r = model.simulate(times=t, params=params or {}, inputs={"u": (t, 0.8 * np.sin(2.0 * t))}, rtol=1e-10, atol=1e-12)
    return {o: np.asarray(r[o]) for o in ("x1", "x2")}


def models_of(tree):
    return {m.name: m for m in tree.models}


def test_candidates_reach_junctions_inside_instances_with_local_names():
    cands = rig_candidates()
    # the stages' damper is viscous friction already: that family is not offered again there
    assert set(cands) == {(f, f"rig.{s}.j") for f in FAMILIES if f != "viscous_friction" for s in ("s1", "s2")}
    c = cands[("coulomb_friction", "rig.s2.j")]
    assert c.scope == "rig.s2" and c.instance == "cal_j_coul"
    assert c.param_names() == ["rig.s2.cal_j_coul.Fc"]
    assert c.fragment.bonds == [("j", "cal_j_coul.a")]
    assert [name for _, name, _ in c.fragment.elements] == ["cal_j_coul"]


def test_a_deep_candidate_reads_its_probes_and_local_variables():
    """The probe outputs of a deep place (`_probe_rig__s2__j_x`) give its scales, and a modifier naming a
    variable of the place (the end stop's `x = j.x`) names it locally."""
    flat = run(tree=rig_tree(), model="RigTop", until="flatten")["flatten"]
    probe = {"_probe_rig__s2__j_x": np.array([0.0, 0.05, 0.2]), "_probe_rig__s2__j_f": np.array([3.0, -3.0])}
    stop = next(c for c in candidates(flat, probe, {}, 6.0, ["end_stop"]) if c.location == "rig.s2.j")
    assert stop.fragment.elements == [("effects.EndStop", "cal_j_stop", {"x": "j.x"})]
    assert stop.params[0].initial == pytest.approx(0.2) and stop.params[0].scale == pytest.approx(0.2)
    coul = next(c for c in candidates(flat, probe, {}, 6.0, ["coulomb_friction"]) if c.location == "rig.s2.j")
    assert coul.params[0].scale == pytest.approx(1.0)            # F: no effort probed (1)
    assert coul.fragment.elements[0][2]["v_eps"] == pytest.approx(0.03)   # 1 % of the probed v = 3
    model = bgc.compile(tree=augment(rig_tree(), "RigTop", [stop]), model="RigTop")
    assert {"rig.s2.cal_j_stop.x_max", "rig.s2.cal_j_stop.k"} <= set(model.parameters)


def test_an_effect_in_one_instance_leaves_the_other_instance_of_its_model_unchanged():
    c = rig_candidates()[("coulomb_friction", "rig.s2.j")]
    tree = rig_tree()
    augmented = augment(tree, "RigTop", [c])
    models = models_of(augmented)
    assert [m.name for m in augmented.models] == ["Stage", "Rig", "Rig_cal", "Stage_cal", "RigTop"]
    assert "for instance `rig` of model `RigTop`" in models["Rig_cal"].doc
    assert "for instance `rig.s2` of model `RigTop`" in models["Stage_cal"].doc
    assert {e.name: e.type_name for e in models["Rig_cal"].elements if e.name in ("s1", "s2")} == \
        {"s1": "Stage", "s2": "Stage_cal"}
    assert next(e for e in models["RigTop"].elements if e.name == "rig").type_name == "Rig_cal"
    assert "cal_j_coul" in {e.name for e in models["Stage_cal"].elements}
    assert "cal_j_coul" not in {e.name for e in models["Stage"].elements}     # the shared model is kept
    assert [m.name for m in tree.models] == ["Stage", "Rig", "RigTop"]        # and the input tree
    base, with_fc = bgc.compile(tree=tree, model="RigTop"), bgc.compile(tree=augmented, model="RigTop")
    assert "rig.s2.cal_j_coul.Fc" in with_fc.parameters and "rig.s1.cal_j_coul.Fc" not in with_fc.parameters
    plain, rubbing, neutral = simulate(base), simulate(with_fc, {"rig.s2.cal_j_coul.Fc": 3.0}), \
        simulate(with_fc, {"rig.s2.cal_j_coul.Fc": 0.0})
    np.testing.assert_allclose(rubbing["x1"], plain["x1"], rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(neutral["x2"], plain["x2"], rtol=1e-6, atol=1e-8)
    assert np.max(np.abs(rubbing["x2"] - plain["x2"])) > 0.2 * np.max(np.abs(plain["x2"]))


def test_effects_and_values_of_one_path_share_one_set_of_copies():
    cands = rig_candidates(["coulomb_friction", "stribeck_friction"])
    tree = augment(rig_tree(), "RigTop", [cands[("coulomb_friction", "rig.s2.j")]])
    tree = augment(tree, "RigTop", [cands[("stribeck_friction", "rig.s2.j")]])
    tree = with_values(tree, "RigTop", {"rig.s2.spring.q0": 0.01, "rig.s2.cal_j_coul.Fc": 1.5})
    models = models_of(tree)
    assert sorted(models) == ["Rig", "RigTop", "Rig_cal", "Stage", "Stage_cal"]
    added = {e.name: {a.name for a in e.args} for e in models["Stage_cal"].elements}
    assert added["cal_j_coul"] >= {"Fc"} and "cal_j_strib" in added and "q0" in added["spring"]


def test_a_copy_gets_a_name_no_model_of_the_file_has():
    text = RIG.read_text() + '\nmodel Stage_cal "taken"\n  parameter q = 1.0;\nend Stage_cal;\n'
    tree = parse_source(text, "<clash>")
    c = rig_candidates()[("coulomb_friction", "rig.s1.j")]
    out = augment(tree, "RigTop", [c])
    assert [m.name for m in out.models] == ["Stage", "Rig", "Rig_cal", "Stage_cal2", "RigTop", "Stage_cal"]
    assert models_of(out)["Stage_cal"].doc == "taken"
    assert next(e for e in models_of(out)["Rig_cal"].elements if e.name == "s1").type_name == "Stage_cal2"


def test_deep_values_are_modifiers_of_the_declaration_that_holds_them():
    """`rig.s1.m` is `Stage s1(m = ...)` in the copy of Rig (Stage itself is not copied); `rig.s1.spring.q0`
    needs the copy of Stage for rig.s1; the printed file simulates as the in-memory tree with those values."""
    tree = rig_tree()
    values = {"k": 90.0, "rig.s1.m": 1.3}
    only_modifier = with_values(tree, "RigTop", values)
    text = format_source(only_modifier)
    assert "Stage s1(k = k, m = 1.3);" in text and "Stage_cal" not in text and "Rig_cal rig(k = k);" in text
    values["rig.s1.spring.q0"] = 0.02
    written = with_values(tree, "RigTop", values)
    text = format_source(written)
    assert "Stage_cal s1(k = k, m = 1.3);" in text and "C spring(c = 1 / k, q0 = 0.02);" in text
    printed = bgc.compile(source=text, model="RigTop")
    in_memory = simulate(bgc.compile(tree=tree, model="RigTop"), values)
    for o, y in simulate(printed).items():
        np.testing.assert_allclose(y, in_memory[o], rtol=1e-9, atol=1e-12)
    assert in_memory["x1"][0] == pytest.approx(0.02) and in_memory["x2"][0] == 0.0


def test_a_value_inside_a_library_model_cannot_be_written_and_its_junctions_are_no_places():
    path = FIXTURES / "valve_cylinder.bg"
    tree = parse_source(path.read_text(), str(path))
    flat = run(tree=tree, model="ValveCylinder", until="flatten")["flatten"]
    assert any(n.startswith("cyl.") for n in flat.elements)
    locations = {c.location for c in candidates(flat, {}, {"u": np.ones(3)}, 6.0)}
    assert "load" in locations and not any(loc.startswith("cyl.") for loc in locations)
    assert not any(e.startswith("cyl.") for e in probe_outputs(flat).values())
    with pytest.raises(bgc.BgcError) as err:
        with_values(tree, "ValveCylinder", {"cyl.chamber.q0": 1.0})
    assert "a model of another file" in err.value.hint


def test_probes_read_variables_inside_instances():
    tree = rig_tree()
    flat = run(tree=tree, model="RigTop", until="flatten")["flatten"]
    probes = probe_outputs(flat)
    assert probes["_probe_rig__s2__j_f"] == "rig.s2.j.f" and probes["_probe_rig__s1__spring_e"] == "rig.s1.spring.e"
    model = bgc.compile(tree=with_probes(tree, "RigTop", probes), model="RigTop")
    t = np.linspace(0.0, 1.0, 11)
    r = model.simulate(times=t, inputs={"u": (t, np.ones_like(t))}, params={"k": 100.0})
    np.testing.assert_allclose(r["_probe_rig__s1__spring_e"], 100.0 * np.asarray(r["x1"]), rtol=1e-9, atol=1e-12)


def leak(a, b):
    frag = Fragment(elements=[("effects.InternalLeakage", f"cal_{a}_{b}_leak", {})],
                    bonds=[(a, f"cal_{a}_{b}_leak.a"), (f"cal_{a}_{b}_leak.b", b)])
    return Candidate("internal_leakage", f"{a}->{b}", [EffectParam("G", 0.0, 0.0, 1.0, 1.0)], frag,
                     instance=f"cal_{a}_{b}_leak")


def test_a_fragment_between_two_instances_is_no_candidate():
    assert scoped(leak("a.p", "b.q")) is None
    assert scoped(leak("a.p", "q")) is None
    inside = scoped(leak("a.b.p", "a.b.q"))
    assert inside.scope == "a.b" and inside.fragment.bonds == [("p", "cal_p_q_leak.a"), ("cal_p_q_leak.b", "q")]
    assert inside.param_names() == ["a.b.cal_p_q_leak.G"]
    cubic = Candidate("hardening_spring", "a.b.spring", [EffectParam("cal_a.b.spring_k3", 0.0, 0.0, 1.0, 1.0)],
                      Fragment(params=[("cal_a.b.spring_k3", 0.0, "N/m^3")]))
    inside = scoped(cubic)                            # no bonds: its scope is its location's
    assert inside.scope == "a.b" and inside.param_names() == ["a.b.cal_spring_k3"]
    assert inside.fragment.params == [("cal_spring_k3", 0.0, "N/m^3")]
    top = leak("p", "q")
    assert scoped(top) is top and top.param_names() == ["cal_p_q_leak.G"]


@pytest.mark.slow
def test_the_loop_finds_friction_inside_one_instance_of_a_two_level_model(tmp_path):
    """The truth has Coulomb friction (Fc = 2 N) on stage s2 only; the loop, given the base model, ranks it
    first at `rig.s2.j`, recovers Fc, and writes a calibrated file that reproduces the fit."""
    case = Case("two_stage_rig_truth.bg", "RigTop", "", {"k": 100.0}, ["x1", "x2"], 6.0, n=301)
    est, val = tmp_path / "est.csv", tmp_path / "val.csv"
    make_data(case, "valve_est", est, seed=31)
    make_data(case, "valve_val", val, seed=32)
    outputs = {"x1": "meas_x1", "x2": "meas_x2"}
    cal = calibrate(RIG, est, inputs={"u": "cmd"}, outputs=outputs, fit=["k=10:1000"], validate=val,
                    diagnose=True, max_effects=1, families=FAMILIES)
    top = cal.rounds[0][0]
    assert (top["effect"], top["location"]) == ("coulomb_friction", "rig.s2.j"), cal.rounds[0]
    assert [(c.effect, c.location) for c in cal.after.effects] == [("coulomb_friction", "rig.s2.j")]
    assert cal.after.fit.values["rig.s2.cal_j_coul.Fc"] == pytest.approx(2.0, rel=0.10)
    assert cal.after.fit.values["k"] == pytest.approx(100.0, rel=0.02)
    assert cal.after.fit.errors["x2"]["rmse"] < 0.2 * cal.before.fit.errors["x2"]["rmse"]
    assert cal.validation["after"]["x2"]["rmse"] < 0.2 * cal.validation["before"]["x2"]["rmse"]
    written = bgc.compile(source=cal.after.source, model="RigTop")
    assert set(written.parameters) >= {"rig.s2.cal_j_coul.Fc"} and "rig.s1.cal_j_coul.Fc" not in written.parameters
    data = cal.after.fit.simulated
    t = np.loadtxt(est, delimiter=",", skiprows=1, usecols=(0, 1))
    r = written.simulate(times=t[:, 0], inputs={"u": (t[:, 0], t[:, 1])})
    for o in outputs:
        np.testing.assert_allclose(np.asarray(r[o]), data[o], rtol=1e-5, atol=1e-3 * np.ptp(data[o]))
