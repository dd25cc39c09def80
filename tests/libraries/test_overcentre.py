"""The overcentre (load-holding) valve against hand calculations of its poppet force balance.

The valve of the T164 lift cylinder (shared/seeds/002, Table 3): pilot ratio 4:1, setting 275 bar,
spring chamber drained to atmosphere, so the poppet opens when p_load + 4*p_pilot > 275 bar.  Its
opening then rises by 1/p_full per Pa of excess (40 bar to full opening, rounded over w = 2 bar at
both ends) and the flow follows the regularised orifice law.  The sources are constant, so after
50 poppet time constants the opening is its static value to 1e-20.
"""
import math

import pytest

import bgc

RHO = 875.0
CQ = 0.62 * math.sqrt(2 / RHO)
P_TR = 1e4
BAR = 1e5
A_MAX, A_CHECK = 2e-5, 4e-5
P_SET, RATIO, P_FULL, W = 275 * BAR, 4.0, 40 * BAR, 2 * BAR
P_CRACK, P_OPEN = 3 * BAR, 2 * BAR

SOURCE = """model Bench
  import hydraulics.*;
  parameter pl = 0 "Pa, load (cylinder) side";
  parameter pv = 0 "Pa, valve (DCV) side";
  parameter px = 0 "Pa, pilot";
  Se load(e = pl);
  Se valve(e = pv);
  Se pilot_line(e = px);
  OvercentreValve oc;
  bond load -> oc.l;
  bond oc.v -> valve;
  bond pilot_line -> oc.x;
  output Q = oc.Q;
  output y = oc.opening;
  experiment(t_end = 0.5, dt = 0.05);
end Bench;
"""


@pytest.fixture(scope="module")
def bench():
    return bgc.compile(source=SOURCE)


def orifice(area, dp):
    return CQ * area * dp / (dp * dp + P_TR * P_TR) ** 0.25


def run(bench, pl, pv, px):
    r = bench.simulate(params={"pl": pl, "pv": pv, "px": px}, rtol=1e-10, atol=1e-14)
    return r["y"][-1], r["Q"][-1]


def test_opens_at_the_setting_without_pilot(bench):
    y_below, q_below = run(bench, 274.9 * BAR, 0.0, 0.0)
    assert y_below == 0.0 and q_below == 0.0
    # 0.1 bar over the setting: on the rounded corner, y = z^2/(2 w)/p_full
    y_above, _ = run(bench, 275.1 * BAR, 0.0, 0.0)
    assert y_above == pytest.approx((0.1 * BAR) ** 2 / (2 * W) / P_FULL, rel=1e-6)
    # 280 bar: 5 bar over the setting, y = (5 - 1)/40 = 0.1
    y, q = run(bench, 280 * BAR, 0.0, 0.0)
    assert y == pytest.approx(0.1, rel=1e-8)
    assert q == pytest.approx(orifice(A_MAX * 0.1, 280 * BAR), rel=1e-8)


def test_pilot_opens_it_at_setting_minus_load_over_ratio(bench):
    pl = 100 * BAR
    px_open = (P_SET - pl) / RATIO            # 43.75 bar
    assert px_open == pytest.approx(43.75 * BAR)
    y, q = run(bench, pl, 20 * BAR, px_open - 0.05 * BAR)
    assert y == 0.0 and q == 0.0
    # 45 bar of pilot: 100 + 4*45 - 275 = 5 bar over, y = 0.1; flow at dp = 80 bar
    y, q = run(bench, pl, 20 * BAR, 45 * BAR)
    assert y == pytest.approx(0.1, rel=1e-8)
    assert q == pytest.approx(orifice(0.1 * A_MAX, 80 * BAR), rel=1e-8)
    assert q * 60e3 == pytest.approx(0.1 * 2e-5 * CQ * math.sqrt(80 * BAR) * 60e3, rel=1e-6)  # 10.6 L/min
    # 60 bar: 65 bar over, beyond p_full + w: fully open
    y, q = run(bench, pl, 20 * BAR, 60 * BAR)
    assert y == pytest.approx(1.0, rel=1e-10)
    assert q == pytest.approx(orifice(A_MAX, 80 * BAR), rel=1e-8)


def test_check_valve_gives_free_flow_towards_the_load(bench):
    # valve side 10 bar above the load side, no pilot: the poppet is shut, the check fully open
    y, q = run(bench, 50 * BAR, 60 * BAR, 0.0)
    assert y == 0.0
    assert q == pytest.approx(orifice(A_CHECK, -10 * BAR), rel=1e-8)
    assert q < 0
    # 4 bar back: half-way through the check's opening, s(0.5) = 3/4 - 2/8 = 0.5
    _, q = run(bench, 50 * BAR, 54 * BAR, 0.0)
    assert q == pytest.approx(0.5 * orifice(A_CHECK, -4 * BAR), rel=1e-8)
    # 2 bar back: below cracking, shut
    _, q = run(bench, 50 * BAR, 52 * BAR, 0.0)
    assert q == 0.0


def test_load_holding_without_pilot(bench):
    """A load pressure below the setting stays held whatever the back pressure (drained spring chamber)."""
    for pv in (0.0, 30 * BAR):
        y, q = run(bench, 200 * BAR, pv, 0.0)
        assert y == 0.0 and q == 0.0
