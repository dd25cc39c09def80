"""bgc/units.py: the check of a display unit against the SI unit of its doc string (the audit of session 19)."""
import math

import pytest

from bgc.diagnostics import BgcError, Loc
from bgc.units import Unit, check_display


@pytest.mark.parametrize("si, display", [
    ("Hz", "rpm"),      # pint: 1 Hz = 9.55 rpm (a radian is 1); a frequency in Hz is 60 rpm
    ("1/s", "rpm"),
    ("1", "deg"),       # a ratio shown as 57.3 deg
    ("rad", "%"),       # an angle shown as 100 times its radians
    ("rad/s", "Hz"),    # 1 rad/s is 0.159 Hz, pint says 1 Hz
])
def test_an_angle_and_a_plain_number_are_different_kinds(si, display):
    """pint counts a radian as 1, so it converts between angles and plain numbers (or a frequency and
    an angular speed) by a factor 2 pi or 180/pi off: such a display unit would plot wrong numbers."""
    with pytest.raises(BgcError) as exc:
        check_display(si, display, "output `w`", Loc("m.bg", 3, 5))
    e = exc.value
    assert "output `w`" in e.message and f"`{display}`" in e.message and "radians" in e.message
    assert e.loc.line == 3 and e.hint


@pytest.mark.parametrize("si, display, value, shown", [
    ("rad/s", "rpm", 2 * math.pi, 60.0),
    ("rad", "deg", math.pi, 180.0),
    ("Pa", "bar", 2.5e5, 2.5),
    ("m^3/s", "L/min", 1e-3, 60.0),
    ("K", "degC", 300.0, 300.0 - 273.15),
    ("1", "%", 0.25, 25.0),
])
def test_display_units_of_the_same_kind_convert(si, display, value, shown):
    check_display(si, display, "output `w`", None)
    assert math.isclose(Unit(si, display).convert(value), shown, rel_tol=1e-12)
