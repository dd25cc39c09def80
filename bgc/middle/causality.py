"""Causality: FlatGraph -> CausalGraph by the sequential causality assignment
procedure (Karnopp & Rosenberg).

For every bond we record which end sets its effort (`effort_by`); the other
end sets its flow.  Order: sources and one-way laws, then I and C in integral
causality, then the remaining R (arbitrary: each marks an algebraic loop), each
step propagated through junctions, TF and GY.  Which step an element belongs to and
what it wants is its kind's `Preference` in the registry (`elements.py`).

A storage whose integral causality conflicts at once is tried in derivative causality.  A conflict
that shows only later (a closed kinematic loop: a four-bar's last link finds its pin velocities
already set by the others) is traced back to the storages that took integral causality freely and
whose propagation came near it; the latest declared of them is put into derivative causality and the
assignment restarts (declaration order is the modeller's preference, as in SCAP itself).  Each restart takes one
integral storage away, so the procedure ends; a conflict no such choice explains (two sources on one
junction) is the user's error of the first attempt.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from . import elements
from .elements import ARBITRARY, EFFORT, ONE_WAY, SOURCE, STORAGE
from ..diagnostics import BgcError, Diagnostics, Note
from .graph import FlatBond, FlatGraph


@dataclass
class CausalGraph:
    graph: FlatGraph
    effort_by: dict[int, str]                      # bond id -> node that sets e
    derivative: list[str] = field(default_factory=list)   # storage in derivative causality
    arbitrary: list[str] = field(default_factory=list)    # R elements given arbitrary causality
    diagnostics: Diagnostics = field(default_factory=Diagnostics)
    inverted: list[str] = field(default_factory=list)     # one-way R laws solved for their input

    def sets_effort(self, node: str, bond: FlatBond) -> bool:
        return self.effort_by[bond.id] == node

    def format(self) -> str:
        """The flat graph with causal strokes: `|` marks the end that sets the flow... as
        in 20-sim, the stroke sits at the end that receives the effort."""
        out = [f"causal model {self.graph.name}"]
        groups: dict[str, list[FlatBond]] = {}
        for b in self.graph.bonds:
            if b.group:
                groups.setdefault(b.group, []).append(b)
        group = None
        for b in self.graph.bonds:
            if b.group != group and b.group:
                members = groups[b.group]
                out.append(f"  multibond {b.group} [{len(members)}]: " + " ".join(self._stroke(c) for c in members))
            group = b.group
            pad = "    " if b.group else "  "
            arrow = f"{b.src} {self._stroke(b)} {b.dst}"
            out.append(f"{pad}{b.name}: {arrow}    (effort set by {self.effort_by[b.id]})")
        for el in self.graph.elements.values():
            if elements.kind(el.kind).is_storage:
                kind = "derivative" if el.name in self.derivative else "integral"
                out.append(f"  {el.kind} {el.name}: {kind} causality")
        if self.arbitrary:
            out.append("  arbitrary causality (algebraic loop): " + ", ".join(self.arbitrary))
        if self.inverted:
            out.append("  one-way law solved for its input (Newton): " + ", ".join(self.inverted))
        return "\n".join(out)


    def _stroke(self, b: FlatBond) -> str:
        """`---|>` (the effort is set at the source end: the stroke at the destination) or `|--->`."""
        return "---|>" if self.effort_by[b.id] == b.src else "|--->"


class _Conflict(BgcError):
    """A causal conflict, with the nodes where it shows (to trace it back to a storage's choice)."""

    def __init__(self, nodes, message, loc, **kw):
        super().__init__(message, loc, **kw)
        self.nodes = [n for n in nodes if n is not None]


class _Assigner:
    def __init__(self, g: FlatGraph, bonds_at=None):
        self.g = g
        self.effort_by: dict[int, str | None] = {b.id: None for b in g.bonds}
        self.bonds_at = bonds_at or {n: g.bonds_of(n) for n in g.elements}
        self.reason: dict[int, str] = {}
        self.todo: list[str] = []        # nodes to constrain, the next one last (depth first)
        self.dirty: set[str] = set()     # nodes with a bond assigned since they were constrained
        self.journal: list[int] = []     # bonds in the order they were assigned (to undo a trial)

    def impose(self, bond: FlatBond, setter: str, why: str) -> None:
        """Assign one bond and propagate everything it forces; on a conflict nothing of it stays."""
        mark = len(self.journal)
        try:
            self.assign(bond, setter, why)
            self.settle()
        except _Conflict:
            self.undo(mark)
            raise

    def undo(self, mark: int) -> None:
        """Forget every bond assigned since `mark` (the journal's length then)."""
        for bid in self.journal[mark:]:
            self.effort_by[bid] = None
            self.reason.pop(bid, None)
        del self.journal[mark:]
        self.todo.clear()
        self.dirty.clear()

    def assign(self, bond: FlatBond, setter: str, why: str) -> None:
        current = self.effort_by[bond.id]
        if current is None:
            self.effort_by[bond.id] = setter
            self.reason[bond.id] = why
            self.journal.append(bond.id)
            self.propagate_from(bond)
        elif current != setter:
            self.conflict_on_bond(bond, setter, why)

    def settle(self) -> None:
        """Constrain the nodes whose bonds changed until nothing more is forced: a worklist, not
        recursion, so that a junction of thousands of bonds or a long chain propagates; a node
        is constrained again only after one of its bonds changed."""
        while self.todo:
            node = self.todo.pop()
            if node in self.dirty:
                self.dirty.discard(node)
                self.constrain(node)

    def conflict_on_bond(self, bond: FlatBond, setter: str, why: str) -> None:
        for j in (bond.src, bond.dst):
            if elements.kind(self.g.elements[j].kind).ports == elements.JUNCTION:
                self.junction_conflict(j, bond, bond.other(j))
        first = self.reason[bond.id]
        raise _Conflict(
            (bond.src, bond.dst),
            f"causal conflict on the bond between `{bond.src}` and `{bond.dst}`: {first}, but {why}",
            bond.loc, notes=[Note(self.g.elements[n].loc, f"`{n}` is declared here")
                             for n in (bond.src, bond.dst) if n in self.g.elements],
            hint="two sources impose the same variable; remove one or put an R or C between them")

    def imposes(self, node: str, b: FlatBond) -> bool:
        """Does bond `b` impose junction `node`'s common variable on it?  The effort of a 0-junction
        comes in on the bond whose other end sets it; the flow of a 1-junction on the bond whose
        effort the junction sets."""
        setter = self.effort_by[b.id]
        common_effort = elements.kind(self.g.elements[node].kind).causality.sets == EFFORT
        return setter is not None and ((setter != node) if common_effort else (setter == node))

    def junction_conflict(self, node: str, bond: FlatBond, newcomer: str) -> None:
        """A second element tries to impose a junction's common variable."""
        kind = self.g.elements[node].kind
        strong = [b for b in self.bonds_at[node] if b is not bond and self.imposes(node, b)]
        if not strong:
            return
        first = strong[0].other(node)
        what = elements.kind(kind).causality.sets
        raise _Conflict(
            (node,),
            f"causal conflict at {kind}-junction `{node}`: `{first}` and `{newcomer}` both impose its {what}",
            self.g.elements[node].loc,
            notes=[Note(self.g.elements[n].loc, f"`{n}` imposes the {what} here") for n in (first, newcomer)
                   if n in self.g.elements],
            hint=f"a {kind}-junction has one common {what}: only one element may set it")

    def propagate_from(self, bond: FlatBond) -> None:
        """Queue both ends of a newly assigned bond (the source end is constrained first)."""
        for node in (bond.dst, bond.src):
            self.dirty.add(node)
            self.todo.append(node)

    def constrain(self, node: str) -> None:
        el = self.g.elements[node]
        entry = elements.kind(el.kind)
        bonds = self.bonds_at[node]
        if entry.ports == elements.JUNCTION:
            self.junction(node, el.kind, bonds)
        elif entry.ports == elements.TWO_PORT:
            a, b = bonds
            passes_effort = entry.causality.sets == EFFORT
            if None not in (self.effort_by[a.id], self.effort_by[b.id]):
                consistent = ((self.effort_by[a.id] == node) != (self.effort_by[b.id] == node)) == passes_effort
                if not consistent:
                    raise _Conflict((node,), f"causal conflict at {el.kind} `{node}`: both sides impose the same variable",
                                   el.loc, hint="two sources drive this transformer/gyrator from both sides")
            for known, unknown in ((a, b), (b, a)):
                setter = self.effort_by[known.id]
                if setter is not None and self.effort_by[unknown.id] is None:
                    by_me = setter == node
                    want = unknown.other(node) if by_me == passes_effort else node
                    self.assign(unknown, want, f"`{node}` passes causality through")

    def junction(self, node: str, kind: str, bonds: list[FlatBond]) -> None:
        # 0: exactly one bond brings the effort in (set by the other end).
        # 1: exactly one bond brings the flow in, i.e. the junction sets its effort.
        strong = [b for b in bonds if self.imposes(node, b)]
        unknown = [b for b in bonds if self.effort_by[b.id] is None]
        what = elements.kind(kind).causality.sets
        common_effort = what == EFFORT
        if len(strong) > 1:
            names = [f"`{b.other(node)}`" for b in strong]
            raise _Conflict(
                (node,),
                f"causal conflict at {kind}-junction `{node}`: {names[0]} and {names[1]} both impose its {what}",
                self.g.elements[node].loc,
                notes=[Note(self.g.elements[b.other(node)].loc, f"`{b.other(node)}` imposes the {what} here")
                       for b in strong if b.other(node) in self.g.elements],
                hint=f"a {kind}-junction has one common {what}: only one element may set it")
        if strong:
            for b in unknown:
                self.assign(b, node if common_effort else b.other(node), f"{kind}-junction `{node}` distributes its {what}")
        elif len(unknown) == 1:
            b = unknown[0]
            self.assign(b, b.other(node) if common_effort else node, f"{kind}-junction `{node}` needs one {what} source")
        elif not unknown:
            raise _Conflict((node,), f"causal conflict at {kind}-junction `{node}`: no bond imposes its {what}",
                           self.g.elements[node].loc,
                           hint=f"every element at it takes its {what} as input; add a storage or source")


def _preference(el) -> elements.Preference:
    return elements.kind(el.kind).preference(el.law())


def _want(el, bond: FlatBond) -> str:
    """The end of its bond that an element wants to set the effort: itself when it prefers to set
    the effort, else the other end."""
    return el.name if _preference(el).sets == EFFORT else bond.other(el.name)


def _by_vector(names: list[str]) -> list[tuple[str, list[str]]]:
    """Consecutive components of one vector element (`b[0]`, `b[1]`: a multibond's storage) as
    (`b`, their names); any other name on its own."""
    groups: list[tuple[str, list[str]]] = []
    for name in names:
        base = name[:name.rindex("[")] if name.endswith("]") else name
        if groups and groups[-1][0] == base and base != name:
            groups[-1][1].append(name)
        else:
            groups.append((base, [name]))
    return groups


class _Unresolved(Exception):
    """A conflict that no local retry resolved, with the storages that took integral causality freely
    in this attempt: (name, start, end) of the journal entries their propagation assigned."""

    def __init__(self, conflict: _Conflict, free: list, journal: list[int]):
        self.conflict, self.free, self.journal = conflict, free, journal


def _attempt(g: FlatGraph, bonds_at, forced: set[str]):
    """One pass of the procedure with the storages in `forced` put into derivative causality.
    Returns (the assigner, inverted, derivative, arbitrary) or raises `_Unresolved`."""
    a = _Assigner(g, bonds_at)
    free: list[tuple[str, int, int]] = []
    elements_in = {step: [el for el in g.elements.values() if _preference(el).step == step]
                   for step in elements.STEPS}

    def impose(bond, setter, why):
        try:
            a.impose(bond, setter, why)
        except _Conflict as c:
            raise _Unresolved(c, free, a.journal) from None

    def either(bond, first, why, why_other):
        """Impose `first` as the effort's setter, or else the other end: True when `first` held."""
        try:
            a.impose(bond, first, why)
            return True
        except _Conflict as c:
            try:
                a.impose(bond, bond.other(first), why_other)
            except _Conflict:
                raise _Unresolved(c, free, a.journal) from None
            return False

    # 1. sources
    for el in elements_in[SOURCE]:
        (bond,) = a.bonds_at[el.name]
        impose(bond, _want(el, bond), _preference(el).why.format(name=el.name))
    # 1b. one-way laws take their causality unless the sources already decided otherwise
    #     (then the law is solved for its input by Newton iteration: an implicit algebraic loop)
    # 2. storage in integral causality, unless already decided otherwise or conflicting (derivative
    #    causality), or put into derivative causality by an earlier attempt
    inverted, derivative = [], []
    for step, against in ((ONE_WAY, inverted), (STORAGE, derivative)):
        for el in elements_in[step]:
            (bond,) = a.bonds_at[el.name]
            want = _want(el, bond)
            why = _preference(el).why.format(name=el.name)
            if a.effort_by[bond.id] is not None:
                if a.effort_by[bond.id] != want:
                    against.append(el.name)
            elif step == ONE_WAY:
                impose(bond, want, why)
            elif el.name in forced:
                impose(bond, bond.other(want), f"`{el.name}` is dependent (a closed loop of storage)")
                derivative.append(el.name)
            else:
                mark = len(a.journal)
                if either(bond, want, why, f"`{el.name}` cannot take integral causality"):
                    free.append((el.name, mark, len(a.journal)))
                else:
                    derivative.append(el.name)
    # 3. remaining R: arbitrary causality marks an algebraic loop
    arbitrary = []
    for el in elements_in[ARBITRARY]:
        (bond,) = a.bonds_at[el.name]
        if a.effort_by[bond.id] is None:
            arbitrary.append(el.name)
            why = _preference(el).why.format(name=el.name)
            either(bond, _want(el, bond), why, why)
    # 4. junction-only bonds left over (a loop of junctions): pick one end
    for bond in g.bonds:
        if a.effort_by[bond.id] is None:
            either(bond, bond.src, "arbitrary choice", "arbitrary choice")
    return a, inverted, derivative, arbitrary


#: how many bonds further from a conflict than the nearest one a storage's propagation may have come
#: and still count as a cause of it: the planar library's hop from a body's rotation to a pin is 3
NEAR_CONFLICT = 3


def _culprit(g: FlatGraph, bonds_at, unresolved: _Unresolved) -> str | None:
    """The storage whose free integral causality explains a later conflict.  Of the storages whose
    propagation came near the conflict's nodes (at most NEAR_CONFLICT bonds further than the nearest
    one), the latest declared: SCAP's order is the modeller's preference, so the storage declared
    first keeps integral causality (a four-bar's crank, a manipulator's boom).  None when the
    conflict reaches no such storage (two sources, not a closed loop)."""
    dist = {n: 0 for n in unresolved.conflict.nodes if n in bonds_at}
    frontier = list(dist)
    while frontier:
        nxt = []
        for n in frontier:
            for b in bonds_at[n]:
                m = b.other(n)
                if m not in dist:
                    dist[m] = dist[n] + 1
                    nxt.append(m)
        frontier = nxt
    reach = {}
    for index, (name, start, end) in enumerate(unresolved.free):
        touched = {name}
        for bid in unresolved.journal[start:end]:
            touched.update((g.bonds[bid].src, g.bonds[bid].dst))
        near = [dist[n] for n in touched if n in dist]
        if near:
            reach[index] = min(near)
    if not reach:
        return None
    nearest = min(reach.values())
    return unresolved.free[max(i for i, d in reach.items() if d <= nearest + NEAR_CONFLICT)][0]


def assign_causality(g: FlatGraph) -> CausalGraph:
    bonds_at = {n: g.bonds_of(n) for n in g.elements}
    forced: set[str] = set()
    first = None
    while True:
        try:
            a, inverted, derivative, arbitrary = _attempt(g, bonds_at, forced)
            break
        except _Unresolved as unresolved:
            first = first or unresolved.conflict
            culprit = _culprit(g, bonds_at, unresolved)
            if culprit is None:
                if forced:
                    first.hint = (f"{first.hint}; " if first.hint else "") + (
                        "putting " + ", ".join(f"`{n}`" for n in sorted(forced)) + " into derivative causality "
                        "did not resolve it")
                raise first from None
            forced.add(culprit)
    diags = Diagnostics()
    for base, names in _by_vector(derivative):
        el = g.elements[names[0]]
        if len(names) == 1:
            diags.warning(f"{el.kind} `{names[0]}` is forced into derivative causality; "
                          "its state depends on the others and is eliminated", el.loc)
        else:
            diags.warning(f"{el.kind} `{base}` (components {', '.join(n[len(base) + 1:-1] for n in names)}) is forced "
                          "into derivative causality; its states depend on the others and are eliminated", el.loc)
    for name in inverted:
        el = g.elements[name]
        law, solved = el.law(), elements.kind(el.kind).law_locals[el.law()]
        given = f"{law} = {law}({solved})"
        diags.warning(f"{el.kind} `{name}` is forced against its one-way law {given}; the law is solved for {solved} "
                      "by Newton iteration (singular where the law is flat, e.g. a shut valve)", el.loc)
    if arbitrary:
        diags.note("R elements with arbitrary causality (an algebraic loop): " + ", ".join(arbitrary),
                   g.elements[arbitrary[0]].loc)
    return CausalGraph(g, dict(a.effort_by), derivative, arbitrary, diags, inverted)
