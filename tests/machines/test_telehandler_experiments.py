"""The T164's experiments against independent calculations (machines/telehandler_plots.py runs them).

- self-levelling: the fork's pitch error over a lift cycle follows the pin geometry of
  tests/machines/telehandler_levelling.py (numpy, no bgc): with the fitted pins and with the former,
  mismatched ones; under 1600 kg the extra error is the leak-equalisation the same module derives;
- extension: sliding the mobile boom out moves the attachment's centre of mass forward along the
  boom axis and takes from the rear axle what the independent statics of
  tests/machines/telehandler_statics.py say.
"""
import sys
from pathlib import Path

import numpy as np
import pytest

import bgc
from tests.machines.telehandler_levelling import kinematic_error
from tests.machines.telehandler_statics import boom_axis, wheel_loads

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "machines"))
from telehandler_plots import levelling_prediction, lift_cycle, settled_state, start_params  # noqa: E402

# the pins of the first model (before the levelling fit): 0.5625 x the slave's stroke per degree
# does not match the tilt's, the geometry leaves +0.23 .. -1.46 deg over the boom's travel
FORMER_PINS = {"slave_base_x": -2.098, "slave_base_z": 0.948, "slave_pin_x": -1.683, "slave_pin_z": 1.153,
               "tilt_base_x": 0.190, "tilt_base_z": 0.933, "tilt_pin_x": 0.614, "tilt_pin_z": 0.509}


@pytest.fixture(scope="module")
def machine():
    return bgc.compile(str(ROOT / "machines" / "telehandler_t164.bg"), model="TelehandlerT164")


def cycle_with(machine, load_mass, **overrides):
    """One lift cycle at position A from rest, with parameter overrides (pins, leakage)."""
    params, _ = start_params(machine, load_mass=load_mass, **overrides)
    x0 = settled_state(machine, params)
    return machine.simulate(t_end=25.0, dt=0.05, params=params, x0=x0, inputs={"u_lift": lift_cycle()})


@pytest.mark.slow
def test_fitted_pins_level_the_fork_as_the_geometry_says(machine):
    """0 kg (the loop at ~12 bar: the pressure term is < 0.06 deg): bgc follows the geometry."""
    p = dict(zip(machine.parameters, machine.parameter_values({})))
    travel = np.radians(np.linspace(0.0, 69.6, 70))
    assert np.degrees(np.abs(kinematic_error(p, travel))).max() < 0.2        # the fit: -0.16 .. +0.10 deg
    r = cycle_with(machine, 0.0)
    err = np.degrees(r["fork_angle"] - r["fork_angle"][0])
    _, full = levelling_prediction(machine, r, 0.0)
    steady = ((r.time > 1.6) & (r.time < 10.2)) | ((r.time > 13.6) & (r.time < 18.2)) | (r.time > 21.0)
    assert np.degrees(r["boom_angle"].max() - r["boom_angle"][0]) > 50.0        # it did lift
    assert np.abs(err - full)[steady].max() < 0.1
    assert np.abs(err[steady]).max() < 0.25                                    # the paper's +-0.25 deg


@pytest.mark.slow
def test_mismatched_pins_tilt_the_fork_as_the_geometry_says(machine):
    """The former pins: the geometry predicts about -1 deg at the top of the cycle; bgc agrees."""
    r = cycle_with(machine, 0.0, **FORMER_PINS)
    err = np.degrees(r["fork_angle"] - r["fork_angle"][0])
    p = dict(zip(machine.parameters, machine.parameter_values(FORMER_PINS)))
    top = np.argmax(r["boom_angle"])
    geo = np.degrees(kinematic_error(p, [r["boom_angle"][top] - r["boom_angle"][0]]))[0]
    assert geo < -0.9                                                          # far from level
    _, full = levelling_prediction(machine, r, 0.0, **FORMER_PINS)
    steady = ((r.time > 1.6) & (r.time < 10.2)) | ((r.time > 13.6) & (r.time < 18.2))
    assert np.abs(err - full)[steady].max() < 0.1
    assert err[top] == pytest.approx(full[top], abs=0.1)
    assert err[top] < -0.6
    _, full_fit = levelling_prediction(machine, r, 0.0)    # the fitted pins' prediction
    assert abs(err[top] - full_fit[top]) > 0.6                                 # so the pins matter


@pytest.mark.slow
def test_heavy_load_error_is_the_leak_equalised_loop_pressure(machine):
    """1600 kg, raised and held: once the Table 3 leakage has equalised the loop (time constant
    ~3 s), the fork error is the geometry's plus (rho C_a + C_b)/(1 - rho) + C_a times the loop
    pressure change over the tilt's arm; without the leakage that term is gone."""
    up = (np.array([0.0, 0.2, 0.4, 8.0, 8.2, 40.0]), np.array([0.0, 0.0, 1.0, 1.0, 0.0, 0.0]))
    out = {}
    for leak in (None, 0.0):
        extra = {} if leak is None else {"hyd.c_leak": leak}
        params, _ = start_params(machine, load_mass=1600.0, **extra)
        x0 = settled_state(machine, params)
        r = machine.simulate(t_end=24.0, dt=0.05, params=params, x0=x0, inputs={"u_lift": up})
        err = np.degrees(r["fork_angle"][-1] - r["fork_angle"][0])
        kin, full = levelling_prediction(machine, r, 1600.0)
        out[leak] = (err, kin[-1], full[-1])
    err, kin, full = out[None]
    assert full - kin > 0.5                                                    # the leak term is large
    assert err == pytest.approx(full, abs=0.12)
    err0, kin0, _ = out[0.0]
    assert err0 == pytest.approx(kin0, abs=0.12)                               # leak-free: geometry only


@pytest.mark.slow
def test_extension_moves_the_load_forward_and_unloads_the_rear_as_the_statics_say(machine):
    """Slide the mobile boom out at the Table 2 pose: the attachment group moves along the boom
    axis (x by s cos 18.5 deg) and the rear axle loses what the rigid statics give for that slide.
    (On the down-sloping boom the hanging mobile boom pulls itself out faster than the pump fills
    the cap side, ~0.6 m/s through the valve's B-T passage: a short pulse of the valve.)"""
    params, _ = start_params(machine)
    x0 = settled_state(machine, params)
    u = (np.array([0.0, 0.4, 0.5, 1.8, 1.9, 20.0]), np.array([0.0, 0.0, 1.0, 1.0, 0.0, 0.0]))
    r = machine.simulate(t_end=6.0, dt=0.02, params=params, x0=x0, inputs={"u_ext": u})
    s = r["slide_s"][-1]
    assert 0.4 < s < 1.0                                                       # between C and E
    assert r["attach.x"][-1] - r["attach.x"][0] == pytest.approx(s * boom_axis()[0], rel=0.01)
    before, after = wheel_loads(640.0), wheel_loads(640.0, extension=s)
    rear = lambda w: w["RL"] + w["RR"]
    for w in ("FL", "FR", "RL", "RR"):
        assert r["wheel_" + w][-1] == pytest.approx(after[w], rel=0.01), w
    drop_sim = r["wheel_RL"][0] + r["wheel_RR"][0] - r["wheel_RL"][-1] - r["wheel_RR"][-1]
    assert drop_sim == pytest.approx(rear(before) - rear(after), rel=0.03)
    assert rear(before) - rear(after) > 2000.0                                 # N: a real shift
