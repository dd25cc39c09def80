"""The registry of primitive element kinds: everything the compiler knows about Se, Sf, I, C, R,
TF, GY, MTF, MGY, 0 and 1, in one place.

Flatten validates attributes, laws, readable variables and bond counts against it; causality
reads each kind's SCAP preference; equations look up the kind's equation builder by name;
the loader's hint and the calibration probes list its kinds.  This module is the lowest layer
(beside `graph.py` and `symbols.py`): it imports nothing from the compiler.

To add an element kind, add one `ElementKind` to `KINDS` (and its tests).  An entry needs:
  - `name`: the type name written in a .bg file;
  - `ports`: ONE_PORT (exactly one bond), TWO_PORT (one bond in, one out) or JUNCTION (any
    number of bonds, at least one);
  - `attributes`: every attribute it accepts, in the order the hint lists them;
  - `laws`: the attributes of which exactly one is required (the first is the linear
    coefficient where `explicit_laws` names the others);
  - `explicit_laws`: the laws written as an expression of the element's own variable (`C
    c(e = q^2)`): `FlatElement.law()` returns the one given, or 'linear';
  - `law_locals`: per law attribute the element variable its expression may name unprefixed
    (`q` in a C law `e = ...`);
  - `variables`: the `el.VAR` an expression may read;
  - `state`, `start`: the state variable and the parameter of its start value; a JUNCTION's
    state (a 1-junction's `x`) exists only when an expression reads it (`state_if_read`);
  - `parametric`: attributes that may use parameters only (a TF's modulus);
  - `causality`: its SCAP preference, a `Preference(step, sets, why)`, with `law_causality`
    overriding it per explicit law.  Junctions and two-ports only propagate (step PROPAGATE):
    their `sets` is a junction's common variable (EFFORT for a 0-junction), and for a two-port
    what an effort on one side gives on the other (EFFORT for a transformer, FLOW for a
    gyrator);
  - `builder`: the name of its equation builder in `bgc.middle.equations.BUILDERS`.

Vector elements (`I body[3]`, docs/language.md "Vector bonds") are expanded by the frontend into
scalar elements of these kinds (`bgc/frontend/multibond.py`).  A component of a coupled (full
matrix) I or C carries one attribute no .bg file can write: `inverse`, its state in terms of the
variables its law gives (p_k = (M f)_k), which derivative causality uses instead of solving the law.
"""
from __future__ import annotations

from dataclasses import dataclass, field

ONE_PORT, TWO_PORT, JUNCTION = "one-port", "two-port", "junction"

# SCAP steps, in the order causality assigns them
SOURCE = "source"          # 1: sources impose their variable
ONE_WAY = "one-way law"    # 1b: a law given one way (R f = f(e)) takes its causality if still free
STORAGE = "storage"        # 2: I and C take integral causality if still free
ARBITRARY = "arbitrary"    # 3: what remains (a linear R) is chosen: each marks an algebraic loop
PROPAGATE = "propagate"    # junctions and two-ports only pass causality on
STEPS = (SOURCE, ONE_WAY, STORAGE, ARBITRARY)

EFFORT, FLOW = "effort", "flow"


@dataclass(frozen=True)
class Preference:
    """What SCAP step an element belongs to and what it wants to set on its bond: EFFORT (it
    sets the bond's effort) or FLOW (the other end sets the effort); for junctions and
    two-ports see the module docstring.  `why` is the reason a conflict message gives, with
    `{name}` for the element."""

    step: str
    sets: str
    why: str = ""


@dataclass(frozen=True)
class ElementKind:
    name: str
    ports: str
    doc: str
    builder: str
    causality: Preference
    attributes: tuple[str, ...] = ()
    laws: tuple[str, ...] = ()
    explicit_laws: tuple[str, ...] = ()
    law_locals: dict[str, str] = field(default_factory=dict)
    variables: tuple[str, ...] = ()
    state: str | None = None
    start: str | None = None
    state_if_read: bool = False
    parametric: tuple[str, ...] = ()
    law_causality: dict[str, Preference] = field(default_factory=dict)

    def preference(self, law: str) -> Preference:
        """The SCAP preference of an element of this kind whose law is `law` ('linear' or the
        explicit law attribute given)."""
        return self.law_causality.get(law, self.causality)

    def law_of(self, attrs) -> str:
        """Which law an element with these attributes uses: 'linear', or the explicit law given."""
        return next((a for a in self.explicit_laws if a in attrs), "linear")

    @property
    def is_storage(self) -> bool:
        """An I or C: an element whose state is always a state (in integral causality)."""
        return self.state is not None and not self.state_if_read


_INTEGRAL = "`{name}` takes integral causality"

KINDS: dict[str, ElementKind] = {k.name: k for k in (
    ElementKind("Se", ONE_PORT, "effort source, e = EXPR", "source",
                Preference(SOURCE, EFFORT, "source `{name}` sets the effort"),
                attributes=("e",), laws=("e",), variables=("e", "f")),
    ElementKind("Sf", ONE_PORT, "flow source, f = EXPR", "source",
                Preference(SOURCE, FLOW, "source `{name}` sets the flow"),
                attributes=("f",), laws=("f",), variables=("e", "f")),
    ElementKind("I", ONE_PORT, "inertia: f = p/m or f = EXPR(p); state p, start p0", "storage",
                Preference(STORAGE, FLOW, _INTEGRAL),
                attributes=("m", "f", "p0"), laws=("m", "f"), explicit_laws=("f",), law_locals={"f": "p"},
                variables=("e", "f", "p"), state="p", start="p0"),
    ElementKind("C", ONE_PORT, "compliance: e = q/c or e = EXPR(q); state q, start q0", "storage",
                Preference(STORAGE, EFFORT, _INTEGRAL),
                attributes=("c", "e", "q0"), laws=("c", "e"), explicit_laws=("e",), law_locals={"e": "q"},
                variables=("e", "f", "q"), state="q", start="q0"),
    ElementKind("R", ONE_PORT, "resistor: e = r*f in either causality, or one-way f = EXPR(e) / e = EXPR(f)",
                "resistor", Preference(ARBITRARY, EFFORT, "`{name}` was given arbitrary causality"),
                attributes=("r", "e", "f"), laws=("r", "e", "f"), explicit_laws=("e", "f"),
                law_locals={"f": "e", "e": "f"}, variables=("e", "f"),
                law_causality={"f": Preference(ONE_WAY, FLOW, "`{name}` has a one-way law f = f(e) and needs e as input"),
                               "e": Preference(ONE_WAY, EFFORT, "`{name}` has a one-way law e = e(f) and sets the effort")}),
    ElementKind("TF", TWO_PORT, "transformer: e_in = r*e_out, f_out = r*f_in (r: parameters only)", "two_port",
                Preference(PROPAGATE, EFFORT), attributes=("r",), laws=("r",), parametric=("r",)),
    ElementKind("GY", TWO_PORT, "gyrator: e_in = r*f_out, e_out = r*f_in (r: parameters only)", "two_port",
                Preference(PROPAGATE, FLOW), attributes=("r",), laws=("r",), parametric=("r",)),
    ElementKind("MTF", TWO_PORT, "modulated transformer (r: any expression)", "two_port",
                Preference(PROPAGATE, EFFORT), attributes=("r",), laws=("r",)),
    ElementKind("MGY", TWO_PORT, "modulated gyrator (r: any expression)", "two_port",
                Preference(PROPAGATE, FLOW), attributes=("r",), laws=("r",)),
    ElementKind("0", JUNCTION, "common effort; flows sum to zero", "junction",
                Preference(PROPAGATE, EFFORT), variables=("e",)),
    ElementKind("1", JUNCTION, "common flow; efforts sum to zero; x is the integral of the flow", "junction",
                Preference(PROPAGATE, FLOW), attributes=("x0",), variables=("f", "x"),
                state="x", start="x0", state_if_read=True),
)}


def is_primitive(type_name: str) -> bool:
    """Is `type_name` a primitive element kind (not a model)?"""
    return type_name in KINDS


def kind(name: str) -> ElementKind:
    """The registry entry of a primitive kind."""
    return KINDS[name]


def names() -> str:
    """The primitive kinds as the loader's hint lists them: `Se Sf I C R TF GY MTF MGY 0 1`."""
    return " ".join(KINDS)
