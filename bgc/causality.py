"""Causality: FlatGraph -> CausalGraph by the sequential causality assignment
procedure (Karnopp & Rosenberg).

For every bond we record which end sets its effort (`effort_by`); the other
end sets its flow.  Order: sources and one-way laws, then I and C in integral
causality, then the remaining R (arbitrary: each marks an algebraic loop), each
step propagated through junctions, TF and GY.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from .frontend.diagnostics import BgcError, Diagnostics, Note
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
        for b in self.graph.bonds:
            stroke_at_dst = self.effort_by[b.id] == b.src
            arrow = f"{b.src} ---|> {b.dst}" if stroke_at_dst else f"{b.src} |---> {b.dst}"
            out.append(f"  {b.name}: {arrow}    (effort set by {self.effort_by[b.id]})")
        for el in self.graph.elements.values():
            if el.kind in ("I", "C"):
                kind = "derivative" if el.name in self.derivative else "integral"
                out.append(f"  {el.kind} {el.name}: {kind} causality")
        if self.arbitrary:
            out.append("  arbitrary causality (algebraic loop): " + ", ".join(self.arbitrary))
        if self.inverted:
            out.append("  one-way law solved for its input (Newton): " + ", ".join(self.inverted))
        return "\n".join(out)


class _Assigner:
    def __init__(self, g: FlatGraph):
        self.g = g
        self.effort_by: dict[int, str | None] = {b.id: None for b in g.bonds}
        self.bonds_at = {n: g.bonds_of(n) for n in g.elements}
        self.reason: dict[int, str] = {}
        self.todo: list[str] = []        # nodes to constrain, the next one last (depth first)
        self.dirty: set[str] = set()     # nodes with a bond assigned since they were constrained

    def impose(self, bond: FlatBond, setter: str, why: str) -> None:
        """Assign one bond and propagate everything it forces."""
        self.assign(bond, setter, why)
        self.settle()

    def assign(self, bond: FlatBond, setter: str, why: str) -> None:
        current = self.effort_by[bond.id]
        if current is None:
            self.effort_by[bond.id] = setter
            self.reason[bond.id] = why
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
            kind = self.g.elements[j].kind
            if kind in ("0", "1"):
                self.junction_conflict(j, kind, bond, bond.other(j))
        first = self.reason[bond.id]
        raise BgcError(
            f"causal conflict on the bond between `{bond.src}` and `{bond.dst}`: {first}, but {why}",
            bond.loc, notes=[Note(self.g.elements[n].loc, f"`{n}` is declared here")
                             for n in (bond.src, bond.dst) if n in self.g.elements],
            hint="two sources impose the same variable; remove one or put an R or C between them")

    def junction_conflict(self, node: str, kind: str, bond: FlatBond, newcomer: str) -> None:
        """A second element tries to impose a junction's common variable."""
        def imposes(b):
            setter = self.effort_by[b.id]
            return setter is not None and ((setter != node) if kind == "0" else (setter == node))

        strong = [b for b in self.bonds_at[node] if b is not bond and imposes(b)]
        if not strong:
            return
        first = strong[0].other(node)
        what = "effort" if kind == "0" else "flow"
        raise BgcError(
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
        bonds = self.bonds_at[node]
        if el.kind in ("0", "1"):
            self.junction(node, el.kind, bonds)
        elif el.kind in ("TF", "MTF", "GY", "MGY"):
            a, b = bonds
            passes_effort = el.kind in ("TF", "MTF")
            if None not in (self.effort_by[a.id], self.effort_by[b.id]):
                consistent = ((self.effort_by[a.id] == node) != (self.effort_by[b.id] == node)) == passes_effort
                if not consistent:
                    raise BgcError(f"causal conflict at {el.kind} `{node}`: both sides impose the same variable",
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
        def is_strong(b):
            setter = self.effort_by[b.id]
            return setter is not None and ((setter != node) if kind == "0" else (setter == node))

        strong = [b for b in bonds if is_strong(b)]
        unknown = [b for b in bonds if self.effort_by[b.id] is None]
        what = "effort" if kind == "0" else "flow"
        if len(strong) > 1:
            names = [f"`{b.other(node)}`" for b in strong]
            raise BgcError(
                f"causal conflict at {kind}-junction `{node}`: {names[0]} and {names[1]} both impose its {what}",
                self.g.elements[node].loc,
                notes=[Note(self.g.elements[b.other(node)].loc, f"`{b.other(node)}` imposes the {what} here")
                       for b in strong if b.other(node) in self.g.elements],
                hint=f"a {kind}-junction has one common {what}: only one element may set it")
        if strong:
            for b in unknown:
                self.assign(b, node if kind == "0" else b.other(node), f"{kind}-junction `{node}` distributes its {what}")
        elif len(unknown) == 1:
            b = unknown[0]
            self.assign(b, b.other(node) if kind == "0" else node, f"{kind}-junction `{node}` needs one {what} source")
        elif not unknown:
            raise BgcError(f"causal conflict at {kind}-junction `{node}`: no bond imposes its {what}",
                           self.g.elements[node].loc,
                           hint=f"every element at it takes its {what} as input; add a storage or source")


def assign_causality(g: FlatGraph) -> CausalGraph:
    a = _Assigner(g)
    diags = Diagnostics()
    elements = list(g.elements.values())
    # 1. sources
    for el in elements:
        (bond,) = a.bonds_at[el.name] if el.kind in ("Se", "Sf", "I", "C", "R") else (None,)
        if el.kind == "Se":
            a.impose(bond, el.name, f"source `{el.name}` sets the effort")
        elif el.kind == "Sf":
            a.impose(bond, bond.other(el.name), f"source `{el.name}` sets the flow")
    # 1b. one-way laws take their causality unless the sources already decided otherwise
    #     (then the law is solved for its input by Newton iteration: an implicit algebraic loop)
    inverted = []
    for el in elements:
        if el.kind == "R" and el.law() in ("e", "f"):
            (bond,) = a.bonds_at[el.name]
            want = bond.other(el.name) if el.law() == "f" else el.name
            if a.effort_by[bond.id] is None:
                a.impose(bond, want, f"`{el.name}` has a one-way law " +
                         ("f = f(e) and needs e as input" if el.law() == "f" else "e = e(f) and sets the effort"))
            elif a.effort_by[bond.id] != want:
                inverted.append(el.name)
    # 2. storage in integral causality
    derivative = []
    for el in elements:
        if el.kind in ("I", "C"):
            (bond,) = a.bonds_at[el.name]
            want = el.name if el.kind == "C" else bond.other(el.name)
            if a.effort_by[bond.id] is None:
                a.impose(bond, want, f"`{el.name}` takes integral causality")
            elif a.effort_by[bond.id] != want:
                derivative.append(el.name)
    # 3. remaining R: arbitrary causality marks an algebraic loop
    arbitrary = []
    for el in elements:
        if el.kind == "R":
            (bond,) = a.bonds_at[el.name]
            if a.effort_by[bond.id] is None:
                arbitrary.append(el.name)
                a.impose(bond, el.name, f"`{el.name}` was given arbitrary causality")
    # 4. junction-only bonds left over (a loop of junctions): pick one end
    for bond in g.bonds:
        if a.effort_by[bond.id] is None:
            a.impose(bond, bond.src, "arbitrary choice")
    for name in derivative:
        el = g.elements[name]
        diags.warning(f"{el.kind} `{name}` is forced into derivative causality; "
                      "its state depends on the others and is eliminated", el.loc)
    for name in inverted:
        el = g.elements[name]
        given, solved = ("f = f(e)", "e") if el.law() == "f" else ("e = e(f)", "f")
        diags.warning(f"R `{name}` is forced against its one-way law {given}; the law is solved for {solved} "
                      "by Newton iteration (singular where the law is flat, e.g. a shut valve)", el.loc)
    if arbitrary:
        diags.note("R elements with arbitrary causality (an algebraic loop): " + ", ".join(arbitrary),
                   g.elements[arbitrary[0]].loc)
    return CausalGraph(g, dict(a.effort_by), derivative, arbitrary, diags, inverted)
