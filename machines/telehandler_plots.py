"""The AUSA T164 telehandler's experiments (machines/telehandler_t164.bg) and their plots.

    python machines/telehandler_plots.py --equilibrium   # start values that hold the Table 2 pose
    python machines/telehandler_plots.py                 # every experiment, plots into machines/plots/
    python machines/telehandler_plots.py --only raise_lower,load_chart,levelling,realtime

Each experiment prints what it measured; machines/README.md has the figures and the numbers.
"""
import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))

import bgc  # noqa: E402

MODEL = HERE / "telehandler_t164.bg"
PLOTS = HERE / "plots"
WHEELS = ("FL", "FR", "RL", "RR")
POSITIONS = {"A": 0.0, "B": 0.25, "C": 0.5, "D": 0.75, "E": 1.0, "F": 1.235}


def compile_machine():
    return bgc.compile(str(MODEL), model="TelehandlerT164")


def cross(a, b):
    """z-component-like cross product in the x-z plane: a_x b_z - a_z b_x."""
    return a[0] * b[1] - a[1] * b[0]


def static_pressures(p):
    """Chamber pressures (Pa) that hold the start pose, from the statics of the boom in its plane.

    The Table 3 leakage across each piston equalises the two chambers of a blocked cylinder, so at
    rest both sides carry p = F/A_rod (A_rod: the rod's cross-section).  The tilt and slave
    cylinders share one pressure (cap to cap, rod to rod).  p: the model's parameter values.
    """
    gv = 9.80665
    s = p["extension"]
    eb = np.array([p["ebx"], p["ebz"]])
    shift = s * eb
    H = np.array([p["head_x"], p["head_z"]]) + shift
    O = np.array([p["hinge_x"], p["hinge_z"]])
    cog = {g: np.array([p["X" + g], p["Z" + g]]) for g in "BMA"}
    cog["M"] = cog["M"] + shift
    cog["A"] = cog["A"] + shift
    w = {g: np.array([0.0, -p["M" + g] * gv]) for g in "BMA"}
    tb = np.array([p["tilt_base_x"], p["tilt_base_z"]]) + shift
    tp = np.array([p["tilt_pin_x"], p["tilt_pin_z"]]) + shift
    ut = (tp - tb) / np.linalg.norm(tp - tb)
    F_tilt = -cross(cog["A"] - H, w["A"]) / cross(tp - H, ut)
    F_ext = (p["MM"] + p["MA"]) * gv * p["ebz"]
    area_rod = {n: math.pi / 4 * p[f"hyd.{n}_rod_d"] ** 2 for n in ("lift", "ext", "tilt", "slave")}
    p_level = F_tilt / area_rod["tilt"]
    F_slave = p_level * area_rod["slave"]
    lb = np.array([p["lift_base_x"], p["lift_base_z"]])
    lp = np.array([p["lift_pin_x"], p["lift_pin_z"]])
    ul = (lp - lb) / np.linalg.norm(lp - lb)
    sb = np.array([p["slave_base_x"], p["slave_base_z"]])
    sp = np.array([p["slave_pin_x"], p["slave_pin_z"]])
    us = (sp - sb) / np.linalg.norm(sp - sb)
    gravity = sum(cross(cog[g] - O, w[g]) for g in "BMA")
    F_lift = -(gravity + cross(sp - O, F_slave * us)) / cross(lp - O, ul)
    return {"lift_p0": F_lift / area_rod["lift"], "ext_p0": F_ext / area_rod["ext"],
            "level_pa0": p_level, "level_pb0": p_level,
            "F_lift": F_lift, "F_tilt": F_tilt, "F_slave": F_slave, "F_ext": F_ext}


def start_params(model, extension=0.0, load_mass=None):
    """Parameters for a start at rest: the static pressures of this pose and load."""
    params = {"extension": extension}
    if load_mass is not None:
        params["load_mass"] = load_mass
    p = dict(zip(model.parameters, model.parameter_values(params)))   # derived ones recomputed
    stat = static_pressures(p)
    params.update({k: stat[k] for k in ("lift_p0", "ext_p0", "level_pa0", "level_pb0")})
    return params, stat


def equilibrium(model):
    params, stat = start_params(model)
    print("static cylinder forces (N): " + ", ".join(f"{k} = {v:.1f}" for k, v in stat.items() if k.startswith("F_")))
    for k in ("lift_p0", "ext_p0", "level_pa0", "level_pb0"):
        print(f"  parameter {k} = {params[k]:.6g};")
    r = model.simulate(t_end=4.0, dt=0.01, params=params)
    k = model.parameters["k_tyre"]
    for wh in WHEELS:
        print(f"  parameter d0_{wh.lower()} = {r['wheel_' + wh][-1] / k:.7f};   // {r['wheel_' + wh][-1]:.1f} N")
    print("boom angle moved", r["boom_angle"][-1] - r["boom_angle"][0], "rad; fork", r["fork_angle"][-1], "rad")
    return r


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--equilibrium", action="store_true")
    ap.add_argument("--only", default="")
    args = ap.parse_args(argv)
    model = compile_machine()
    if args.equilibrium:
        equilibrium(model)
        return 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
