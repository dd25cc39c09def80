"""Inputs given as data: read linearly between samples (the default) or with a zero-order hold
(`--input u=u:zoh`, API `inputs={"u": "u:zoh"}`), as a D/A converter drives a pump or a valve."""
import numpy as np
import pytest

import bgc
from bgc.diagnostics import BgcError
from bgc.tools.calibrate import calibrate
from bgc.tools.calibrate.data import Dataset, hold_series
from bgc.tools.calibrate.fit import Problem
from bgc.tools.calibrate.loop import split_holds

INTEGRATOR = """model Integrator
  parameter kp = 1.0;
  input u = 0.0;
  Sf pump(f = kp*u);
  C tank(c = 1.0, q0 = 0.0);
  bond pump -> tank;
  output h = tank.e;
end Integrator;
"""
T = np.arange(0.0, 40.0, 4.0)                       # 4 s samples, as the Cascaded Tanks' record
U = np.array([0.0, 3.0, 1.0, 4.0, 4.0, 0.5, 2.0, 5.0, 1.0, 3.0])


def test_a_held_series_steps_at_each_sample():
    t, u = hold_series(T[:3], U[:3], "zoh")
    assert t.tolist() == [0.0, 4.0, 4.0, 8.0, 8.0] and u.tolist() == [0.0, 0.0, 3.0, 3.0, 1.0]
    t, u = hold_series(T, U, "linear")
    assert np.array_equal(t, T) and np.array_equal(u, U)


def test_an_integrator_of_a_held_input_gives_the_sums_of_the_samples():
    """h(t_k) = kp * sum_{j<k} u_j * Ts exactly with the hold; linear interpolation gives the trapezoids
    (here up to 6 V*s apart): the two readings of the same samples differ by half a sample."""
    model = bgc.compile(source=INTEGRATOR)
    data = Dataset("<synthetic>", T, {"u": U, "h": np.zeros_like(T)})
    held = Problem(model, data.with_holds({"u": "zoh"}), {"u": "u"}, {"h": "h"}).simulate({})["h"]
    linear = Problem(model, data, {"u": "u"}, {"h": "h"}).simulate({})["h"]
    exact_held = np.concatenate([[0.0], np.cumsum(U[:-1] * 4.0)])
    exact_linear = np.concatenate([[0.0], np.cumsum(0.5 * (U[:-1] + U[1:]) * 4.0)])
    assert np.max(np.abs(held - exact_held)) < 1e-6 * np.max(exact_held)
    assert np.max(np.abs(linear - exact_linear)) < 1e-6 * np.max(exact_linear)
    assert np.max(np.abs(exact_held - exact_linear)) > 5.0


def test_calibrate_reads_the_hold_from_the_input_mapping():
    """`u:zoh` in the mapping: the gain of a held input is recovered exactly; read linearly it is not."""
    model = bgc.compile(source=INTEGRATOR)
    truth = Problem(model, Dataset("<x>", T, {"u": U, "h": U}).with_holds({"u": "zoh"}), {"u": "u"}, {"h": "h"})
    h = truth.simulate({"kp": 0.7})["h"]
    data = Dataset("<synthetic>", T, {"u": U, "h": h})
    held = calibrate(None, data, inputs={"u": "u:zoh"}, outputs={"h": "h"}, fit=["kp=0.01:10"], source=INTEGRATOR)
    linear = calibrate(None, data, inputs={"u": "u"}, outputs={"h": "h"}, fit=["kp=0.01:10"], source=INTEGRATOR)
    assert held.after.fit.values["kp"] == pytest.approx(0.7, rel=1e-5)
    assert abs(linear.after.fit.values["kp"] / 0.7 - 1.0) > 0.01
    assert held.after.fit.errors["h"]["rmse"] < 1e-3 * linear.after.fit.errors["h"]["rmse"]


def test_the_hold_is_parsed_from_the_column_and_checked():
    assert split_holds({"u": "u:zoh", "v": "cmd", "w": "w:linear"}) == (
        {"u": "u", "v": "cmd", "w": "w"}, {"u": "zoh", "w": "linear"})
    assert split_holds({"u": "a:b"}) == ({"u": "a:b"}, {})        # not a hold: the column's own name
    data = Dataset("<x>", T, {"u": U})
    with pytest.raises(BgcError, match="not one of linear, zoh"):
        data.with_holds({"u": "cubic"})
    with pytest.raises(BgcError, match="no column `v`"):
        data.with_holds({"v": "zoh"})
    with pytest.raises(BgcError) as err:            # `u:cubic` is no hold: read as a column's name
        data.column(split_holds({"u": "u:cubic"})[0]["u"])
    assert "COLUMN:HOLD, HOLD one of linear, zoh" in err.value.hint
