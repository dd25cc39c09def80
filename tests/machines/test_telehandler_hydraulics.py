"""The T164's 1D hydraulics (machines/telehandler_t164.bg, T164Hydraulics) alone, against hand calculations.

Each cylinder rod carries its piston mass (Table 2) and a load; the slave rod is driven at a
prescribed velocity.  The hand calculations write the steady balances of the circuit with the
parameters of Table 3 and the stated estimates, and solve them with scipy:
- the chamber balances of the library Cylinder: oil with 0.5 % entrained air (the machine's
  `air`, the library default), whose specific volume at gauge pressure p is
  v(p) = (1 - air)/(1 + p/beta) + air*(p_atm - p_vap)/(p + p_atm - p_vap) per unit of oil at
  atmospheric pressure (libraries/hydraulics/volume.bg), so a chamber growing at constant
  pressure takes A*v_piston/v(p) of the flows, which count oil at atmospheric pressure; and the
  Table 3 leakage across the piston;
- the regularised orifice law Q = cq*A*dp/(dp^2 + p_tr^2)^(1/4) of the DCV passages;
- the overcentre valve's opening (p_cap + 4*p_rod - 275 bar - w/2)/p_full.
"""
import math
from pathlib import Path

import pytest
from scipy.optimize import fsolve

import bgc

ROOT = Path(__file__).resolve().parents[2]
BAR = 1e5
RHO, BETA = 875.0, 1.75e9
CQ = 0.62 * math.sqrt(2 / RHO)
P_TR = 1e4
Q_PUMP = 0.93 * 12e-6 * 2220 / 60           # Table 3: 12 cm^3/rev, eta_v 0.93; 2220 rpm
C_LEAK = 0.01e-3 / 60 / 1e5                 # Table 3: 0.01 L/min/bar
B_VISC = 50.0
A_WORK = 2.0e-5
AIR, P_ATM, P_VAP = 0.005, 101325.0, 1000.0  # entrained air (library default), Pa absolute


def content(p):
    """Oil (counted at atmospheric pressure) per m^3 of chamber at gauge pressure p: 1/v(p) of the
    air-content law; with AIR = 0 it is the linear oil's 1 + p/beta."""
    return 1.0 / ((1 - AIR) / (1 + p / BETA) + AIR * (P_ATM - P_VAP) / (p + P_ATM - P_VAP))
AA_LIFT = math.pi / 4 * 0.100 ** 2
AB_LIFT = math.pi / 4 * (0.100 ** 2 - 0.055 ** 2)

BENCH = """
model Bench
  input u_lift = 0.0;
  input u_ext = 0.0;
  input u_tilt = 0.0;
  parameter F_lift = 3e4 "N, load pushing the lift rod in";
  parameter v_slave = 0.0 "m/s, the slave rod's extension velocity, imposed";
  T164Hydraulics hyd(u_lift = u_lift, u_ext = u_ext, u_tilt = u_tilt);
  1 lift_j;
  I lift_m(m = 25.5);                   // Table 2: piston of the lift cylinder (RB12)
  Se lift_load(e = -F_lift);
  bond hyd.lift_rod -> lift_j;
  bond lift_load -> lift_j;
  bond lift_j -> lift_m;
  1 ext_j;
  I ext_m(m = 10);
  bond hyd.ext_rod -> ext_j;
  bond ext_j -> ext_m;
  1 tilt_j;
  I tilt_m(m = 14.5);                   // Table 2: piston of the flip cylinder (RB16)
  bond hyd.tilt_rod -> tilt_j;
  bond tilt_j -> tilt_m;
  Sf slave_drive(f = -v_slave);         // the bond points into the source: its flow is -f
  bond hyd.slave_rod -> slave_drive;
  output x_lift = hyd.x_lift;
  output v_lift = lift_m.f;
  output x_tilt = hyd.x_tilt;
  output x_slave = hyd.x_slave;
  output pa = hyd.p_lift_a;
  output pb = hyd.p_lift_b;
  output p_hose = hyd.p_lift_hose;
  output p_pump = hyd.p_pump;
  output Q_relief = hyd.Q_relief;
  output Q_oc = hyd.Q_overcentre;
  output y = hyd.oc_opening;
  experiment(t_end = 2, dt = 0.01, atol = 1e-12);
end Bench;
"""


@pytest.fixture(scope="module")
def bench():
    source = (ROOT / "machines" / "telehandler_t164.bg").read_text() + BENCH
    return bgc.compile(source=source, model="Bench")


def orifice(area, dp):
    return CQ * area * dp / (dp * dp + P_TR * P_TR) ** 0.25


def test_pump_delivers_displacement_times_speed_times_efficiency():
    assert Q_PUMP * 60e3 == pytest.approx(24.78, abs=0.01)     # L/min at 2220 rpm


def test_lift_against_a_load(bench):
    """Raise: all the pump flow into the cap side (through the overcentre's check), rod side to tank."""
    F = 3e4
    r = bench.simulate(inputs={"u_lift": 1.0}, params={"F_lift": F}, rtol=1e-9)

    def balance(z):
        v, pa, pb = z[0], z[1] * BAR, z[2] * BAR
        return [(AA_LIFT * v * content(pa) + C_LEAK * (pa - pb) - Q_PUMP) / Q_PUMP,
                (AB_LIFT * v * content(pb) + C_LEAK * (pa - pb) - orifice(A_WORK, pb)) / Q_PUMP,
                (AA_LIFT * pa - AB_LIFT * pb - F - B_VISC * v) / F]
    v, pa, pb = fsolve(balance, [0.05, 40, 2], xtol=1e-13)
    pa, pb = pa * BAR, pb * BAR
    assert r["v_lift"][-1] == pytest.approx(v, rel=1e-5)
    assert r["pa"][-1] == pytest.approx(pa, rel=1e-5)
    assert r["pb"][-1] == pytest.approx(pb, rel=1e-4)
    # the cap pressure is the load over the cap area plus the rod side's back pressure
    assert pa == pytest.approx((F + AB_LIFT * pb) / AA_LIFT, rel=1e-4)
    assert pa / BAR == pytest.approx(39.86, abs=0.01)
    assert r["Q_oc"][-1] < 0 and r["y"][-1] == 0.0          # free flow through the check, poppet shut


def test_lowering_is_metered_by_the_pilot_opened_overcentre(bench):
    """Lower: pump into the rod side; the rod pressure pilots the overcentre open against the load."""
    F = 3e4
    P_SET, RATIO, P_FULL, W, A_OC = 275 * BAR, 4.0, 100 * BAR, 2 * BAR, 2e-5
    r = bench.simulate(inputs={"u_lift": -1.0}, params={"F_lift": F}, rtol=1e-9)

    def balance(z):
        v, pa, pb, ph, y = z[0], z[1] * BAR, z[2] * BAR, z[3] * BAR, z[4]
        q_oc = -AA_LIFT * v * content(pa) - C_LEAK * (pa - pb)      # cap side empties
        return [(-AB_LIFT * v * content(pb) - C_LEAK * (pa - pb) - Q_PUMP) / Q_PUMP,
                (AA_LIFT * pa - AB_LIFT * pb - F - B_VISC * v) / F,
                y - (pa + RATIO * pb - P_SET - W / 2) / P_FULL,
                (orifice(y * A_OC, pa - ph) - q_oc) / Q_PUMP,
                (orifice(A_WORK, ph) - q_oc) / Q_PUMP]
    v, pa, pb, ph, y = fsolve(balance, [-0.07, 70, 55, 10, 0.2], xtol=1e-13)
    assert r["v_lift"][-1] == pytest.approx(v, rel=1e-5)
    assert r["pa"][-1] == pytest.approx(pa * BAR, rel=1e-5)
    assert r["pb"][-1] == pytest.approx(pb * BAR, rel=1e-5)
    assert r["p_hose"][-1] == pytest.approx(ph * BAR, rel=1e-4)
    assert r["y"][-1] == pytest.approx(y, rel=1e-5)
    assert 0 < y < 1
    # the pilot that holds the valve at this opening: (275 bar + w/2 + y*p_full - p_cap)/4
    assert pb == pytest.approx((275 + 1 + 100 * y - pa) / 4, rel=1e-9)


def test_relief_takes_the_pump_flow_against_a_held_load(bench):
    """A load beyond what 210 bar lifts: the overcentre holds it, the pump blows over the relief."""
    F = 2e5                                   # 254.6 bar on the cap side, below the 275 bar setting
    r = bench.simulate(inputs={"u_lift": 1.0}, params={"F_lift": F, "hyd.lift_pa0": F / AA_LIFT,
                                                        "hyd.hose_a0": 200 * BAR}, rtol=1e-9, dt=1e-3)
    K, W = 4e-10, 2e5
    assert r["p_pump"][-1] == pytest.approx(210 * BAR + Q_PUMP / K + W / 2, rel=1e-8)   # 221.3 bar
    assert r["Q_relief"][-1] == pytest.approx(Q_PUMP, rel=1e-8)
    assert r["y"][-1] == pytest.approx(0.0, abs=1e-12)
    # the load sinks only by the Table 3 leakage across the piston into the drained rod side.  The
    # 25.5 kg piston rings on the cap side's oil (~260 Hz): the drained rod side holds its entrained
    # air at ~0.02 bar gauge, a gas spring too soft to push flow through the valve, so the ringing
    # decays slowly (4 mm/s peak to peak at 0.5-1 s, 0.6 mm/s at 1.5-2 s); the balances hold in the
    # mean over the last 0.5 s (~130 periods)
    late = r.time >= 1.5
    pa, pb, v = (r[k][late].mean() for k in ("pa", "pb", "v_lift"))
    assert pa == pytest.approx((F + AB_LIFT * pb + B_VISC * v) / AA_LIFT, rel=1e-6)
    assert v == pytest.approx(-C_LEAK * (pa - pb) / (AA_LIFT * content(pa)), rel=1e-4)
    # the air matters here: a chamber's content counts its air at atmospheric volume, so the linear
    # oil's 1 + p/beta would give a 0.5 % faster sink at 255 bar
    assert content(pa) / (1 + pa / BETA) - 1 == pytest.approx(AIR / (1 - AIR), rel=0.01)


@pytest.mark.parametrize("leak", [0.0, C_LEAK])
def test_self_levelling_moves_the_tilt_by_the_area_ratio(bench, leak):
    """Slave pushed out 0.1 m, tilt valve neutral: cap to cap and rod to rod, the tilt rod retracts
    by the area ratio (75/100)^2 = (75^2 - 45^2)/(100^2 - 60^2) = 0.5625.  With the fork free the
    pressures across the pistons are small, so the Table 3 leakage changes the ratio little; the
    oil's compression under the hose drops (~35 bar) does the rest.  The test is about the areas,
    so the bench sets air = 0 (linear oil of Table 3's 1.75 GPa): the free fork starts the loop at
    atmospheric pressure, where 0.5 % of entrained air is ~100 times softer than the oil and its
    compression shifts the ratio by 1 % (0.558; the machine's loop rests at 128 bar, where the
    air is compressed to 1/127 of its volume)."""
    ratio = (0.075 / 0.100) ** 2
    assert ratio == pytest.approx((0.075 ** 2 - 0.045 ** 2) / (0.100 ** 2 - 0.060 ** 2))
    r = bench.simulate(params={"v_slave": 0.05, "F_lift": 0.0, "hyd.c_leak": leak, "hyd.air": 0.0}, rtol=1e-9)
    ds = r["x_slave"][-1] - r["x_slave"][0]
    dt = r["x_tilt"][-1] - r["x_tilt"][0]
    assert ds == pytest.approx(0.1, rel=1e-9)
    assert -dt / ds == pytest.approx(ratio, rel=2e-3)
    # a mismatched slave (80 mm bore) breaks the levelling by its area ratio: the check can fail
    r = bench.simulate(params={"v_slave": 0.05, "F_lift": 0.0, "hyd.c_leak": leak, "hyd.air": 0.0,
                               "hyd.slave_bore": 0.080}, rtol=1e-9)
    dt = r["x_tilt"][-1] - r["x_tilt"][0]
    assert -dt / 0.1 != pytest.approx(ratio, rel=2e-2)
