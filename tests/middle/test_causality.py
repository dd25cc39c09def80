"""Causality (SCAP) on small graphs built in the test: each step, propagation through junctions and
two-ports, derivative causality, an arbitrary R, a law forced against its one way, and conflicts."""
import pytest

from bgc.middle.causality import assign_causality
from bgc.diagnostics import BgcError
from bgc.middle.symbols import sym
from tests.middle.small_graphs import graph


def test_effort_source_sets_its_effort_and_a_0_junction_distributes_it():
    cg = assign_causality(graph([("s", "Se", {"e": 1}), ("j", "0", {}), ("r", "R", {"r": 2})],
                                [("s", "j"), ("j", "r")]))
    assert cg.effort_by == {0: "s", 1: "j"}
    assert (cg.arbitrary, cg.derivative, cg.inverted) == ([], [], [])


def test_flow_source_lets_the_1_junction_set_the_effort_and_c_keeps_integral_causality():
    cg = assign_causality(graph([("s", "Sf", {"f": 1}), ("j", "1", {}), ("c", "C", {"c": 2})],
                                [("s", "j"), ("j", "c")]))
    assert cg.effort_by == {0: "j", 1: "c"}
    assert cg.derivative == []
    assert "C c: integral causality" in cg.format()


def test_one_way_law_takes_effort_in_causality_before_storage():
    g = graph([("s", "Se", {"e": 1}), ("j", "1", {}), ("r", "R", {"f": sym("r.e") ** 3}), ("c", "C", {"c": 2})],
              [("s", "j"), ("j", "r"), ("j", "c")])
    cg = assign_causality(g)
    # r's law f = f(e) wants e as input: the junction sets the effort on r's bond, so the
    # junction's flow comes from r and the C must set its own effort (integral causality)
    assert cg.effort_by == {0: "s", 1: "j", 2: "c"}
    assert (cg.inverted, cg.derivative, cg.arbitrary) == ([], [], [])


def test_one_way_law_forced_against_its_way_is_inverted_with_a_warning():
    g = graph([("s", "Sf", {"f": 1}), ("j", "1", {}), ("r", "R", {"f": sym("r.e") ** 3})],
              [("s", "j"), ("j", "r")])
    cg = assign_causality(g)
    assert cg.effort_by == {0: "j", 1: "r"}
    assert cg.inverted == ["r"]
    (kind, message, loc), = cg.diagnostics.items
    assert kind == "warning"
    assert message == ("R `r` is forced against its one-way law f = f(e); the law is solved for e by Newton "
                       "iteration (singular where the law is flat, e.g. a shut valve)")
    assert (loc.line, loc.col) == (3, 3)


def test_one_way_effort_law_forced_against_its_way_names_e_of_f():
    g = graph([("s", "Se", {"e": 1}), ("j", "0", {}), ("r", "R", {"e": sym("r.f") ** 3})],
              [("s", "j"), ("j", "r")])
    cg = assign_causality(g)
    assert cg.inverted == ["r"]
    assert cg.diagnostics.items[0][1].startswith("R `r` is forced against its one-way law e = e(f); "
                                                 "the law is solved for f by Newton")


def test_storage_takes_integral_causality_first_declared_first():
    g = graph([("s", "Se", {"e": 1}), ("j", "1", {}), ("m1", "I", {"m": 1}), ("m2", "I", {"m": 2})],
              [("s", "j"), ("j", "m1"), ("j", "m2")])
    cg = assign_causality(g)
    assert cg.effort_by == {0: "s", 1: "j", 2: "m2"}
    assert cg.derivative == ["m2"]
    assert cg.diagnostics.items == [("warning", "I `m2` is forced into derivative causality; its state depends "
                                     "on the others and is eliminated", g.elements["m2"].loc)]
    assert "I m1: integral causality" in cg.format() and "I m2: derivative causality" in cg.format()


def test_effort_source_on_a_capacitor_forces_derivative_causality():
    cg = assign_causality(graph([("s", "Se", {"e": 1}), ("j", "0", {}), ("c", "C", {"c": 2})],
                                [("s", "j"), ("j", "c")]))
    assert cg.effort_by == {0: "s", 1: "j"}
    assert cg.derivative == ["c"]


def test_transformer_passes_effort_and_gyrator_turns_it_into_flow():
    tf = assign_causality(graph([("s", "Se", {"e": 1}), ("t", "TF", {"r": 2}), ("c", "C", {"c": 2})],
                                [("s", "t"), ("t", "c")]))
    gy = assign_causality(graph([("s", "Se", {"e": 1}), ("t", "GY", {"r": 2}), ("c", "C", {"c": 2})],
                                [("s", "t"), ("t", "c")]))
    assert (tf.effort_by, tf.derivative) == ({0: "s", 1: "t"}, ["c"])
    assert (gy.effort_by, gy.derivative) == ({0: "s", 1: "c"}, [])


def test_remaining_linear_r_gets_arbitrary_causality_and_a_note():
    g = graph([("s", "Se", {"e": 1}), ("j", "1", {}), ("r1", "R", {"r": 1}), ("p", "0", {}), ("r2", "R", {"r": 2})],
              [("s", "j"), ("j", "r1"), ("j", "p"), ("p", "r2")])
    cg = assign_causality(g)
    # r1 sets its effort (arbitrary); the 1-junction then needs one flow source: it sets the
    # effort towards p, whose effort r2 receives
    assert cg.effort_by == {0: "s", 1: "r1", 2: "j", 3: "p"}
    assert cg.arbitrary == ["r1"]
    assert cg.diagnostics.items == [("note", "R elements with arbitrary causality (an algebraic loop): r1",
                                     g.elements["r1"].loc)]
    assert "arbitrary causality (algebraic loop): r1" in cg.format()


def test_two_effort_sources_on_a_0_junction_conflict():
    g = graph([("a", "Se", {"e": 1}), ("b", "Se", {"e": 2}), ("j", "0", {}), ("r", "R", {"r": 2})],
              [("a", "j"), ("b", "j"), ("j", "r")])
    with pytest.raises(BgcError) as err:
        assign_causality(g)
    assert err.value.message == "causal conflict at 0-junction `j`: `a` and `b` both impose its effort"
    assert err.value.loc == g.elements["j"].loc
    assert [n.message for n in err.value.notes] == ["`a` imposes the effort here", "`b` imposes the effort here"]
    assert err.value.hint == "a 0-junction has one common effort: only one element may set it"


def test_two_effort_sources_on_one_bond_conflict_with_both_reasons():
    g = graph([("a", "Se", {"e": 1}), ("b", "Se", {"e": 2})], [("a", "b")])
    with pytest.raises(BgcError) as err:
        assign_causality(g)
    assert err.value.message == ("causal conflict on the bond between `a` and `b`: source `a` sets the effort, "
                                 "but source `b` sets the effort")
    assert err.value.loc == g.bonds[0].loc


def test_two_flow_sources_on_a_0_junction_conflict_on_the_second_bond():
    g = graph([("a", "Sf", {"f": 1}), ("b", "Sf", {"f": 2}), ("j", "0", {})], [("a", "j"), ("b", "j")])
    with pytest.raises(BgcError) as err:
        assign_causality(g)
    assert err.value.message == ("causal conflict on the bond between `b` and `j`: 0-junction `j` needs one "
                                 "effort source, but source `b` sets the flow")
    assert err.value.loc == g.bonds[1].loc


def test_closed_four_bar_keeps_the_first_declared_rotation_integral():
    """A rigid four-bar (tests/libraries/four_bar.bg): the conflict shows only when the rocker's pins
    are already set by crank and coupler; it is traced back to the latest storage near it, which
    takes derivative causality, until one rotation (the crank's, declared first) is left."""
    from pathlib import Path
    from bgc import pipeline
    fixture = Path(__file__).resolve().parents[1] / "libraries" / "four_bar.bg"
    cg = pipeline.run(fixture, until="causality")["causality"]
    bodies = [f"{b}.body.{s}" for b in ("crank", "coupler", "rocker") for s in ("rotation", "mass_x", "mass_y")]
    assert cg.derivative == bodies[1:]
    assert "I crank.body.rotation: integral causality" in cg.format()
    assert all(cg.effort_by[b.id] is not None for b in cg.graph.bonds)


def test_over_constrained_four_bar_is_a_located_conflict():
    """Crank and rocker both driven at a given rate: ten velocity equations for nine velocities.  No
    storage's choice explains the conflict, so it is the user's error, at the coupler that both
    impose their motion on."""
    from pathlib import Path
    from bgc import pipeline
    fixture = (Path(__file__).resolve().parents[1] / "libraries" / "four_bar.bg").read_text()
    text = fixture.replace("  bond w -> b.w;\n", "  bond w -> b.w;\n  port w_in;\n  bond w_in -> w;\n", 1)
    text = text.replace("model FourBar\n", "model FourBar\n  Sf drive(f = 1);\n  Se free_b(e = 0);\n  Sf hold_c(f = 0);\n"
                        "  bond drive -> crank.w_in;\n  bond free_b -> coupler.w_in;\n  bond hold_c -> rocker.w_in;\n", 1)
    with pytest.raises(BgcError) as err:
        pipeline.run(source=text, until="causality")
    assert err.value.message == ("causal conflict at 1-junction `coupler.w`: `coupler.a.rot` and `coupler.b.rot` "
                                 "both impose its flow")
    assert err.value.loc.line == 15 and err.value.hint
