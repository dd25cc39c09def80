"""The element registry (bgc/elements.py): its entries are consistent, the passes read from it,
and a new kind is one entry."""
import ast as pyast
import dataclasses
from pathlib import Path

import pytest

from bgc.middle import elements
from bgc.middle.elements import JUNCTION, KINDS, ONE_PORT, TWO_PORT
from bgc.middle.equations import BUILDERS
from bgc.diagnostics import BgcError
from bgc.pipeline import run

MSD = """model M
  parameter c = 2.0;
  Se s(e = 1);
  1 j;
  I m(m = 1);
  {kind} d(r = 0.5);
  C k(c = c);
  bond s -> j;
  bond j -> m;
  bond j -> d;
  bond j -> k;
  output v = m.f;
end M;
"""


def test_the_kinds_in_the_order_hints_list_them():
    assert elements.names() == "Se Sf I C R TF GY MTF MGY 0 1"
    assert [k for k, e in KINDS.items() if e.ports == ONE_PORT] == ["Se", "Sf", "I", "C", "R"]
    assert [k for k, e in KINDS.items() if e.ports == TWO_PORT] == ["TF", "GY", "MTF", "MGY"]
    assert [k for k, e in KINDS.items() if e.ports == JUNCTION] == ["0", "1"]


@pytest.mark.parametrize("name", list(KINDS))
def test_each_entry_is_consistent(name):
    entry = KINDS[name]
    assert entry.name == name
    assert set(entry.laws) <= set(entry.attributes)
    assert set(entry.explicit_laws) <= set(entry.laws)
    assert set(entry.law_locals) == set(entry.explicit_laws)
    assert set(entry.law_causality) <= set(entry.explicit_laws)
    assert set(entry.parametric) <= set(entry.attributes)
    assert entry.builder in BUILDERS
    assert (entry.state is None) == (entry.start is None)
    if entry.state:
        assert entry.state in entry.variables
        assert entry.start in entry.attributes
    for pref in [entry.causality, *entry.law_causality.values()]:
        assert pref.sets in (elements.EFFORT, elements.FLOW)
        assert (pref.step == elements.PROPAGATE) == (entry.ports != ONE_PORT)
        assert pref.step == elements.PROPAGATE or "{name}" in pref.why


def test_preferences_of_the_scap_steps():
    assert KINDS["Se"].preference("linear") == elements.Preference(elements.SOURCE, elements.EFFORT,
                                                                   "source `{name}` sets the effort")
    assert KINDS["Sf"].preference("linear").sets == elements.FLOW
    assert (KINDS["R"].preference("f").step, KINDS["R"].preference("f").sets) == (elements.ONE_WAY, elements.FLOW)
    assert (KINDS["R"].preference("e").step, KINDS["R"].preference("e").sets) == (elements.ONE_WAY, elements.EFFORT)
    assert KINDS["R"].preference("linear").step == elements.ARBITRARY
    assert (KINDS["C"].preference("e").step, KINDS["C"].preference("e").sets) == (elements.STORAGE, elements.EFFORT)
    assert (KINDS["I"].preference("linear").step, KINDS["I"].preference("linear").sets) == (elements.STORAGE,
                                                                                             elements.FLOW)


def test_law_of_picks_the_explicit_law_given():
    assert KINDS["R"].law_of({"r": 1}) == "linear"
    assert KINDS["R"].law_of({"f": 1}) == "f"
    assert KINDS["R"].law_of({"e": 1}) == "e"
    assert KINDS["C"].law_of({"e": 1, "q0": 0}) == "e"
    assert KINDS["Se"].law_of({"e": 1}) == "linear"


def test_registry_imports_nothing_from_the_compiler():
    tree = pyast.parse(Path(elements.__file__).read_text())
    imported = [n.module or "" for n in pyast.walk(tree) if isinstance(n, pyast.ImportFrom)]
    imported += [a.name for n in pyast.walk(tree) if isinstance(n, pyast.Import) for a in n.names]
    assert imported == ["__future__", "dataclasses"]


def test_unknown_type_hint_lists_the_registry():
    with pytest.raises(BgcError) as err:
        run(source=MSD.format(kind="Damper"), until="flatten")
    assert err.value.message == "unknown element or model type `Damper`"
    assert err.value.hint == ("primitives are Se Sf I C R TF GY MTF MGY 0 1; "
                              "models come from this file or an `import`")


def test_attribute_hint_reads_the_registry():
    with pytest.raises(BgcError) as err:
        run(source=MSD.format(kind="R").replace("I m(m = 1)", "I m(m = 1, c = 2)"), until="flatten")
    assert err.value.message == "I element `m` has no attribute `c`"
    assert err.value.hint == "it takes: m, f, p0"


def test_a_new_kind_is_one_entry(monkeypatch):
    """A kind added to the registry only (a copy of R under another name) is accepted by the
    loader, flattened, given causality and equations exactly as R."""
    monkeypatch.setitem(KINDS, "Damper", dataclasses.replace(KINDS["R"], name="Damper"))
    assert "Damper" in elements.names()
    new = run(source=MSD.format(kind="Damper"), until="equations")
    old = run(source=MSD.format(kind="R"), until="equations")
    assert new.dump("equations") == old.dump("equations")
    assert new.dump("causality") == old.dump("causality")
    assert "Damper d(r=0.500000000000000)" in new.dump("flatten")
    with pytest.raises(BgcError) as err:
        run(source=MSD.format(kind="Damper").replace("bond j -> d;", ""), until="flatten")
    assert err.value.message == "Damper element `d` has 0 bond(s); it takes exactly 1"
