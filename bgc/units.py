"""Units for people: the SI unit a doc string names, and the display unit a declaration asks for.

bgc computes in SI.  A parameter's or output's doc string starts with its unit (`"Pa"`,
`"m^3/s, flow into the head side"`): the text before the first comma.  A declaration may add a
display unit (`output p = cyl.pa "Pa" display "bar";`): plots, tables and notebooks then show the
values converted to it, while CSV files and every API array stay SI.  The conversions are pint's
(https://pint.readthedocs.io): pint knows the units engineers write (bar, L/min, deg, rpm, degC) and
refuses to convert between different dimensions, which is the check a display unit needs.

pint is imported when a display unit is first checked or converted, not before: a model without
display units never loads it.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .diagnostics import BgcError, Loc


def doc_unit(doc: str) -> str:
    """The unit a doc string starts with: its text before the first comma, stripped ("" for none)."""
    return (doc or "").split(",", 1)[0].strip()


# The unit symbols a doc string may start with, for split_doc: what FMI and other tools that take a
# unit string without pint get (a description that merely starts with a word stays a description).
_UNIT_SYMBOLS = {"m", "g", "s", "N", "Pa", "W", "J", "V", "A", "K", "rad", "Hz", "L", "l", "bar", "deg", "mol",
                 "Ohm", "ohm", "min", "h", "rpm", "C", "F", "H", "T", "Wb", "S", "cd", "sr", "degC", "%", "1"}
_PREFIXES = ("p", "n", "u", "µ", "m", "c", "d", "k", "M", "G")


def _is_unit_symbol(word: str) -> bool:
    return word in _UNIT_SYMBOLS or (len(word) > 1 and word[0] in _PREFIXES and word[1:] in _UNIT_SYMBOLS)


def split_doc(doc: str) -> tuple[str | None, str]:
    """A doc string as (unit, description): `"m^2, tank cross-section"` -> ("m^2", "tank cross-section"),
    `"N s/m"` -> ("N s/m", ""), `"discharge coefficient"` -> (None, "discharge coefficient").  The unit is
    the text before the first comma when it is made of unit symbols (SI, with prefixes), exponents,
    products, quotients and parentheses only."""
    doc = (doc or "").strip()
    head, _, rest = doc.partition(",")
    head = head.strip()
    if head and re.fullmatch(r"[A-Za-zµ%1()^*/. \-0-9]+", head) and re.search(r"[A-Za-z%]", head):
        words = re.findall(r"[A-Za-zµ]+|%", head)
        if all(_is_unit_symbol(w) for w in words) and not re.search(r"[A-Za-z]\s*-", head):
            return head, rest.strip()
    return None, doc


@lru_cache(maxsize=1)
def registry():
    """pint's unit registry, made once (loading its definitions takes about half a second)."""
    import pint

    return pint.UnitRegistry()


@lru_cache(maxsize=4096)
def _units(text: str):
    """The pint unit of `text`, or None when pint does not know it (or `text` is empty)."""
    if not text.strip():
        return None
    try:
        return registry().parse_units(text)
    except Exception:   # noqa: BLE001 - pint's parser raises many kinds (tokenize.TokenError on "(..."): not a unit
        return None


def check_display(si: str, display: str, what: str, loc: Loc | None) -> None:
    """Refuse a display unit that cannot show a value of the SI unit `si` (a located BgcError with a
    hint): `si` missing, unknown or not coherent SI; `display` unknown or of another dimension."""
    problem = _display_problem(si, display)
    if problem is not None:
        message, hint = problem
        raise BgcError(f"{what}: {message}", loc, hint=hint)


@lru_cache(maxsize=4096)
def _display_problem(si: str, display: str) -> tuple[str, str] | None:
    """What is wrong with showing values of `si` in `display` (message, hint), or None.  Cached: a
    library module's outputs are checked once per instance."""
    reg = registry()
    if not si:
        return (f"the display unit `{display}` needs the SI unit at the start of the doc string",
                'start the doc string with the unit the value is computed in, e.g. "Pa" or "Pa, cap-side pressure"')
    si_unit = _units(si)
    if si_unit is None:
        return (f"`{si}`, the unit its doc string starts with, is not a unit pint knows",
                'write the SI unit before the first comma of the doc string, e.g. "m^3/s, flow"')
    base = reg.Quantity(1.0, si_unit).to_base_units()
    if not np.isclose(base.magnitude, 1.0, rtol=1e-12, atol=0.0):
        return (f"its doc string's unit `{si}` is not an SI unit (1 {si} = {base.magnitude:g} {base.units:~C})",
                f"bgc computes in SI: compute the value in SI units, start the doc string with the SI unit, "
                f'and write `display "{si}"` to see it in {si}')
    shown = _units(display)
    if shown is None:
        return (f"`{display}` is not a unit pint knows", "write a unit such as bar, MPa, L/min, deg, mm, kN, rpm")
    have, want = reg.Quantity(1.0, si_unit).dimensionality, reg.Quantity(1.0, shown).dimensionality
    if have != want:
        return (f"the display unit `{display}` ({want}) is not a unit of `{si}` ({have})",
                f"choose a unit of the same kind as {si}, or drop `display`")
    have_angle, want_angle = _angle_power(si_unit), _angle_power(shown)
    if have_angle != want_angle:
        return (f"the display unit `{display}` ({_angle_words(want_angle)}) is not a unit of `{si}` "
                f"({_angle_words(have_angle)}): pint counts a radian as 1 and would convert by a factor of 2 pi "
                f"or 180/pi", f"choose a unit with the same angle as {si} (rad/s: rpm or deg/s; rad: deg; "
                f"a ratio: %), or drop `display`")
    return None


def _angle_power(unit) -> int:
    """The power of radian in a unit's root units (rad/s: 1, rpm: 1, Hz: 0, N*m/rad: -1).  pint's
    dimensionality treats a radian as 1, so it alone does not tell an angle from a plain number."""
    return int(dict(registry().get_root_units(unit)[1]._units).get("radian", 0))


def _angle_words(power: int) -> str:
    return {0: "without radians", 1: "with radians"}.get(power, f"radians to the power {power}")


@dataclass(frozen=True)
class Unit:
    """How one column or parameter is shown: `si` (from its doc string; "" when unknown) and
    `display` (the declared display unit; "" to show the SI values)."""

    si: str = ""
    display: str = ""

    @property
    def shown(self) -> str:
        """The unit the values are shown in: the display unit, else the doc string's unit when pint
        knows it ("" when neither: a doc string of prose names no unit)."""
        return self.display or (self.si if is_unit(self.si) else "")

    def convert(self, values):
        """SI values (a number or an array) in the display unit; unchanged without one.  Offsets
        (K -> degC) are pint's."""
        if not self.display:
            return values
        reg = registry()
        return reg.Quantity(np.asarray(values, dtype=float), self.si).to(self.display).magnitude

    def label(self, name: str) -> str:
        """`name [unit]`, the axis label or column heading of a plot or table."""
        return f"{name} [{self.shown}]" if self.shown else name


def is_unit(text: str) -> bool:
    """Whether pint knows `text` as a unit."""
    return _units(text) is not None


def unit_of(doc: str, display: str = "") -> Unit:
    """The Unit of a declaration: the SI unit its doc string starts with, and its display unit.  A doc
    string that starts with prose ("twice k") has no unit only if it has no display unit either."""
    return Unit(doc_unit(doc), display or "")
