"""The independent T164 statics (tests/machines/telehandler_statics.py) checked on its own terms."""
import numpy as np
import pytest

from tests.machines.telehandler_statics import G, REAR_GROUP, WHEELS, bodies, wheel_loads


def test_statics_balances_forces_and_moments():
    F = wheel_loads(640.0)
    names, m, r = bodies(640.0)
    W = m.sum() * G
    assert m.sum() == pytest.approx(3620.0)                 # Table 2 with the 640 kg load
    assert sum(F.values()) == pytest.approx(W, rel=1e-12)
    assert sum(F[k] * WHEELS[k][0] for k in F) == pytest.approx(W * (m @ r[:, 0]) / m.sum(), rel=1e-12)
    assert sum(F[k] * WHEELS[k][1] for k in F) == pytest.approx(G * (m @ r[:, 1]), abs=1e-9)
    assert all(f > 0 for f in F.values())


def test_rear_axle_pivot_shares_the_rear_load_by_the_rear_group_alone():
    """About the pivot the rear wheels carry only the rear group's own roll moment: the boom's
    offset to the right (y = -0.476) loads FR more than FL but leaves RL and RR nearly equal."""
    F = wheel_loads(640.0)
    names, m, r = bodies(640.0)
    rear = [names.index(n) for n in REAR_GROUP]
    track = WHEELS["RL"][1] - WHEELS["RR"][1]
    assert (F["RL"] - F["RR"]) * track / 2 == pytest.approx(G * m[rear] @ r[rear, 1], rel=1e-12)
    assert abs(F["RL"] - F["RR"]) < 0.01 * F["RL"]
    assert F["FR"] > F["FL"]
    # the hand lever rule for the axles: the rear axle carries W * (-x_cog) / wheelbase
    x_cog = m @ r[:, 0] / m.sum()
    assert F["RL"] + F["RR"] == pytest.approx(m.sum() * G * (-x_cog) / 1.75, rel=1e-12)
    assert (F["RL"] + F["RR"]) / G == pytest.approx(1308, abs=2)      # kg on the rear axle


def test_heavier_fork_load_unloads_the_rear_axle():
    rear = [sum(wheel_loads(mass)[k] for k in ("RL", "RR")) for mass in (0.0, 640.0, 1600.0)]
    assert rear[0] > rear[1] > rear[2]
    # each kg at x = 1.177 m takes g*(1.177/1.75) N from the rear axle
    assert rear[0] - rear[1] == pytest.approx(640 * G * 1.177 / 1.75, rel=1e-12)


def test_pivot_position_moves_the_rear_split():
    a, b = wheel_loads(640.0, pivot_y=0.0), wheel_loads(640.0, pivot_y=0.05)
    assert a["RL"] - a["RR"] != pytest.approx(b["RL"] - b["RR"], rel=1e-3)
    assert np.isclose(sum(a.values()), sum(b.values()))
