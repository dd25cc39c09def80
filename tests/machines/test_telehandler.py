"""The AUSA T164 telehandler on mechanics3d (machines/telehandler_t164.bg, TelehandlerT164).

The static wheel loads from bgc are compared with the independent statics of
tests/machines/telehandler_statics.py (numpy, from Table 2 alone: forces, pitch and roll moments,
rear axle pivoting about a longitudinal axis), from a start that is NOT the equilibrium: all four
tyres start at the same deflection, so the machine has to pitch, roll and settle on its own.
"""
import sys
from pathlib import Path

import numpy as np
import pytest

import bgc
from tests.machines.telehandler_statics import TABLE2, wheel_loads

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "machines"))
from telehandler_plots import start_params  # noqa: E402

SHORT = {"left_front_wheel": "wfl", "right_front_wheel": "wfr", "left_rear_wheel": "wrl",
         "right_rear_wheel": "wrr", "platform": "plat", "rear_axle": "raxle", "boom": "boom",
         "mobile_boom": "mob", "attachment": "att", "load": "load", "lift_cylinder_housing": "lifth",
         "lift_cylinder_piston": "liftp", "compensation_cylinder_housing": "slaveh",
         "compensation_cylinder_piston": "slavep", "flip_cylinder_housing": "tilth",
         "flip_cylinder_piston": "tiltp", "steering_cylinder_housing": "steerh",
         "steering_cylinder_piston": "steerp", "left_steering_rod": "rodl", "right_steering_rod": "rodr",
         "left_carrier": "carl", "right_carrier": "carr"}
WHEELS = ("FL", "FR", "RL", "RR")


def level_start(params):
    """The same start deflection on all four tyres (their mean): not the equilibrium, so the
    machine pitches and rolls to its own before the loads are read."""
    mean = np.mean([params[f"d0_{w.lower()}"] for w in WHEELS])
    return {**params, **{f"d0_{w.lower()}": mean for w in WHEELS}}


@pytest.fixture(scope="module")
def machine():
    return bgc.compile(str(ROOT / "machines" / "telehandler_t164.bg"), model="TelehandlerT164")


@pytest.mark.slow
def test_model_carries_table2_as_printed(machine):
    p = machine.parameters
    assert p["load_mass"] == 640.0
    for name, (m, x, y, z, i1, i2, i3) in TABLE2.items():
        s = SHORT[name]
        got = [p[f"{k}_{s}"] for k in ("m", "x", "y", "z", "I1", "I2", "I3")]
        assert got == pytest.approx([m, x, y, z, i1, i2, i3], abs=1e-12), name
    # the five lumped groups carry all 22 bodies' mass
    assert sum(p["M" + g] for g in "PRBMA") == pytest.approx(3620.0)


@pytest.mark.slow
def test_static_wheel_loads_agree_with_the_independent_statics(machine):
    expected = wheel_loads(640.0)
    mean = np.mean([machine.parameters[f"d0_{w.lower()}"] for w in WHEELS])
    level = {f"d0_{w.lower()}": mean for w in WHEELS}          # a wrong start: all tyres alike
    r = machine.simulate(t_end=4.0, dt=0.01, params=level)
    start = {w: r["wheel_" + w][0] for w in WHEELS}
    assert max(abs(start[w] - expected[w]) / expected[w] for w in WHEELS) > 0.1   # far from it at t = 0
    for w in WHEELS:
        assert r["wheel_" + w][-1] == pytest.approx(expected[w], rel=0.01), w
    total = sum(r["wheel_" + w][-1] for w in WHEELS)
    assert total == pytest.approx(3620.0 * 9.80665, rel=1e-3)
    # the closed loops' constraint errors stay small (penalty joints: force / stiffness)
    for gap in ("gap_hinge", "gap_pivot", "gap_head"):
        assert np.max(r[gap]) < 2e-4, gap


@pytest.mark.slow
def test_stands_still_in_the_table2_pose_at_default(machine):
    r = machine.simulate(t_end=2.0, dt=0.01)
    assert np.ptp(r["boom_angle"]) < 1e-3                      # rad
    assert np.ptp(r["fork_angle"]) < 2e-3
    assert np.ptp(r["slide_s"]) < 1e-3                         # m
    assert r["boom_angle"][0] == pytest.approx(np.arctan2(0.927 - 1.130, -0.203 + 0.809), abs=1e-9)
    # the penalty joints start unloaded and take their static deflection (~0.05 mm) in the first
    # milliseconds: the wheel loads ring by ~1.5 % for half a second, then hold
    late = r.time >= 0.5
    for w in WHEELS:
        assert np.ptp(r["wheel_" + w][late]) < 0.005 * r["wheel_" + w][0], w
        assert abs(r["wheel_" + w][-1] - r["wheel_" + w][0]) < 0.002 * r["wheel_" + w][0], w


@pytest.mark.slow
def test_fork_load_moves_the_rear_wheel_loads_as_the_statics_say(machine):
    """1600 kg on the forks (the paper's heaviest test load): the rear axle unloads by the lever rule.

    The statics are those of the Table 2 pose; under 1600 kg the front tyres deflect 8 mm more and
    the machine pitches forward by 0.3 deg, which moves the centre of mass ~3 mm forward: the rear
    loads come out ~1 % below the rigid-pose statics, hence 2 % here."""
    params, _ = start_params(machine, load_mass=1600.0)
    # start on the tyre deflections of 640 kg (the defaults): 960 kg off the equilibrium.  (From
    # equal deflections the settling pitch leaves the tyres' horizontal springs preloaded, whose
    # moment shifts another 1 % off the rear axle: the footprint holds like static friction.)
    params = {k: v for k, v in params.items() if not k.startswith("d0_")}
    r = machine.simulate(t_end=4.0, dt=0.01, params=params)
    expected = wheel_loads(1600.0)
    for w in WHEELS:
        assert r["wheel_" + w][-1] == pytest.approx(expected[w], rel=0.02), w
    rear = r["wheel_RL"][-1] + r["wheel_RR"][-1]
    assert rear == pytest.approx(expected["RL"] + expected["RR"], rel=0.02)
    assert rear < 0.55 * sum(wheel_loads(640.0)[w] for w in ("RL", "RR"))


@pytest.mark.slow
def test_extended_boom_shifts_the_load_to_the_front_as_the_statics_say(machine):
    """Position E (1 m out): the mobile boom, attachment and load move 1 m along the boom axis."""
    params, _ = start_params(machine, extension=1.0)
    r = machine.simulate(t_end=4.0, dt=0.01, params=level_start(params))
    expected = wheel_loads(640.0, extension=1.0)
    assert expected["RL"] < wheel_loads(640.0)["RL"] - 1000          # 0.5 t less on the rear axle
    for w in WHEELS:
        assert r["wheel_" + w][-1] == pytest.approx(expected[w], rel=0.01), w


def hanging_weight_along_the_boom(load_mass=640.0):
    """N: the weight of what the extension cylinder holds (mobile boom, tilt housing, attachment,
    tilt piston, load; Table 2) along the boom axis through the boom's and mobile boom's CoGs."""
    m = sum(TABLE2[k][0] for k in ("mobile_boom", "flip_cylinder_housing", "attachment",
                                   "flip_cylinder_piston")) + load_mass
    dx = TABLE2["mobile_boom"][1] - TABLE2["boom"][1]
    dz = TABLE2["mobile_boom"][3] - TABLE2["boom"][3]
    return m * 9.80665 * -dz / np.hypot(dx, dz)


@pytest.mark.slow
def test_extension_cylinder_holds_the_mobile_boom_in_tension_above_the_cavitation_floor(machine):
    """At rest the leak-free extension cylinder (hyd.ext_c_leak = 0) carries the hanging weight on
    its rod side with the cap side at tank pressure: no chamber below what oil holds (the old
    linear oil held it at -25 bar gauge on both sides).  With the Table 3 leakage across its
    piston instead, the rod side feeds the cap side, which cannot go below the floor to balance it:
    the mobile boom creeps out at the leak rate c_leak*(pb - pa)/A_b, the cap side cavitating."""
    F = hanging_weight_along_the_boom()                       # 3152 N
    aa, ab = np.pi / 4 * 0.060 ** 2, np.pi / 4 * (0.060 ** 2 - 0.040 ** 2)     # Table 3: 60/40 mm
    r = machine.simulate(t_end=2.0, dt=0.01)
    assert r["p_ext_a"][-1] == pytest.approx(0.0, abs=2e3)                      # Pa, tank pressure
    assert r["p_ext_b"][-1] == pytest.approx(F / ab, rel=2e-3)                  # 20.1 bar
    c_leak = 0.01e-3 / 60 / 1e5                                                # Table 3
    r = machine.simulate(t_end=2.0, dt=0.01, params={"hyd.ext_c_leak": c_leak})
    pa, pb = r["p_ext_a"], r["p_ext_b"]
    assert pa.min() + 101325.0 > 1000.0                       # absolute, above p_vap
    assert pa[-1] + 101325.0 < 0.5e5                          # the cap side is a cavity
    assert ab * pb[-1] - aa * pa[-1] == pytest.approx(F, rel=5e-3)              # still holds it
    late = r.time >= 1.0
    v = np.polyfit(r.time[late], r["slide_s"][late], 1)[0]
    assert v == pytest.approx(np.mean(c_leak * (pb[late] - pa[late]) / ab), rel=0.05)   # ~2 mm/s
    assert r["slide_s"][-1] - r["slide_s"][0] > 2e-3
