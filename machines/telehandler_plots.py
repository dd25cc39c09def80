"""The AUSA T164 telehandler's experiments (machines/telehandler_t164.bg) and their plots.

    python machines/telehandler_plots.py --equilibrium   # start values that hold the Table 2 pose
    python machines/telehandler_plots.py --fit-levelling # slave and tilt pins that level the fork
    python machines/telehandler_plots.py                 # every experiment, plots into machines/plots/
    python machines/telehandler_plots.py --only raise_lower,stop,levelling,extension,tilt,load_chart,paper,realtime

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


def save(fig, name: str) -> None:
    """Lay the figure out and write it to machines/plots/NAME (110 dpi, as the other machines' plots)."""
    fig.tight_layout()
    fig.savefig(PLOTS / name, dpi=110)


def compile_machine():
    return bgc.compile(str(MODEL), model="TelehandlerT164")


def cross(a, b):
    """z-component-like cross product in the x-z plane: a_x b_z - a_z b_x."""
    return a[0] * b[1] - a[1] * b[0]


def static_pressures(p):
    """Chamber pressures (Pa) that hold the start pose, from the statics of the boom in its plane.

    The Table 3 leakage across the lift, tilt and slave pistons equalises the two chambers of a
    blocked cylinder, so at rest both sides carry p = F/A_rod (A_rod: the rod's cross-section);
    they push, so p > 0.  The tilt and slave cylinders share one pressure (cap to cap, rod to rod).
    The extension cylinder pulls (F < 0: the mobile boom hangs on the down-sloping boom) and is
    leak-free (hyd.ext_c_leak = 0): its cap side rests at tank pressure, its rod side at -F/A_b.
    (Equalised, it would need F/A_rod = -25 bar gauge, below what oil holds.)  p: the model's
    parameter values.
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
    area_b_ext = math.pi / 4 * (p["hyd.ext_bore"] ** 2 - p["hyd.ext_rod_d"] ** 2)
    return {"lift_p0": F_lift / area_rod["lift"], "ext_pa0": 0.0, "ext_pb0": -F_ext / area_b_ext,
            "level_pa0": p_level, "level_pb0": p_level,
            "F_lift": F_lift, "F_tilt": F_tilt, "F_slave": F_slave, "F_ext": F_ext}


def start_params(model, extension=0.0, load_mass=None, **overrides):
    """Parameters for a start at rest: the static pressures of this pose and load (with any other
    parameter values in `overrides`, e.g. other pins)."""
    params = {"extension": extension, **overrides}
    if load_mass is not None:
        params["load_mass"] = load_mass
    p = dict(zip(model.parameters, model.parameter_values(params)))   # derived ones recomputed
    stat = static_pressures(p)
    params.update({k: stat[k] for k in ("lift_p0", "ext_pa0", "ext_pb0", "level_pa0", "level_pb0")})
    # start tyre deflections: a guess from the rigid statics of tests/machines/telehandler_statics.py
    # (the machine then finds its own equilibrium, without the bounce of a wrong start)
    from tests.machines.telehandler_statics import wheel_loads
    guess = wheel_loads(p["load_mass"], extension=extension)
    params.update({f"d0_{w.lower()}": guess[w] / p["k_tyre"] for w in WHEELS})
    return params, stat


def equilibrium(model):
    params, stat = start_params(model)
    print("static cylinder forces (N): " + ", ".join(f"{k} = {v:.1f}" for k, v in stat.items() if k.startswith("F_")))
    for k in ("lift_p0", "ext_pa0", "ext_pb0", "level_pa0", "level_pb0"):
        print(f"  parameter {k} = {params[k]:.6g};")
    r = model.simulate(t_end=4.0, dt=0.01, params=params)
    k = model.parameters["k_tyre"]
    for wh in WHEELS:
        print(f"  parameter d0_{wh.lower()} = {r['wheel_' + wh][-1] / k:.7f};   // {r['wheel_' + wh][-1]:.1f} N")
    print("boom angle moved", r["boom_angle"][-1] - r["boom_angle"][0], "rad; fork", r["fork_angle"][-1], "rad")
    return r


PIN_NAMES = ("slave_base_x", "slave_base_z", "slave_pin_x", "slave_pin_z",
             "tilt_base_x", "tilt_base_z", "tilt_pin_x", "tilt_pin_z")
BOOM_TRAVEL = math.radians(69.6)   # rad, the boom's rotation over the lift cylinder's 689 mm (its pins)


def levelling_cost(p, heavy=1600.0):
    """The fit's objective (deg): the largest kinematic error plus the largest leak-equalisation
    error at `heavy` kg over the boom's travel, with penalties that keep the cylinders buildable:
    the slave's travel within its stroke (Table 3: 344 mm, 10 mm start), closed lengths between
    stroke + 0.12 m and stroke + 0.35 m (the end caps and the rod guide of a cylinder of this size),
    the slave's base on the platform ahead of its rear end (x >= -2.40 m: the rear axle at -1.75 m
    plus a 0.65 m overhang, an estimate), and the tilt's levelling travel within its 268 mm with
    30 mm left to crowd."""
    from tests.machines.telehandler_levelling import levelling, pins, slave_length, tilt_length
    try:
        lev = levelling({**p, "load_mass": heavy, "m_load": heavy}, np.linspace(0.0, BOOM_TRAVEL, 15))
    except ValueError:                        # no attachment angle follows the slave: not a loop
        return 1e3
    g = pins(p)
    d_slave = slave_length(g, BOOM_TRAVEL) - slave_length(g, 0.0)
    d_tilt = 0.5625 * d_slave
    tilt_x0 = d_tilt + 0.02
    slave_closed, tilt_closed = slave_length(g, 0.0) - 0.01, tilt_length(g, 0.0) - tilt_x0
    penalty = 1e6 * (max(0.0, d_slave - 0.329) ** 2 + max(0.0, 0.464 - slave_closed) ** 2
                     + max(0.0, slave_closed - 0.694) ** 2 + max(0.0, -2.40 - p["slave_base_x"]) ** 2
                     + max(0.0, tilt_x0 - 0.238) ** 2 + max(0.0, 0.388 - tilt_closed) ** 2
                     + max(0.0, tilt_closed - 0.618) ** 2)
    if np.any(np.diff(np.sign(lev["arm"]))):
        penalty += 100.0                      # the tilt crank passes its dead centre
    return math.degrees(np.abs(lev["kinematic"]).max() + np.abs(lev["leak"]).max()) + penalty


def fit_levelling(model):
    """Polish the slave and tilt pins (Nelder-Mead from the model's values) on levelling_cost and
    print them with the levelling they give; the model's values are the result of this fit (from a
    perturbed start, the former estimates)."""
    from scipy.optimize import minimize
    from tests.machines.telehandler_levelling import levelling
    p = dict(zip(model.parameters, model.parameter_values({})))
    cost = lambda v: levelling_cost({**p, **dict(zip(PIN_NAMES, v))})
    v0 = np.array([p[n] for n in PIN_NAMES])
    res = minimize(cost, v0, method="Nelder-Mead", options={"maxiter": 4000, "xatol": 1e-5, "fatol": 1e-6})
    print(f"levelling cost {cost(v0):.3f} deg -> {res.fun:.3f} deg")
    best = {**p, **dict(zip(PIN_NAMES, res.x))}
    for n in PIN_NAMES:
        print(f"  parameter {n} = {best[n]:.4f};")
    for mass in (0.0, 1600.0):
        lev = levelling({**best, "m_load": mass}, np.linspace(0.0, BOOM_TRAVEL, 15))
        print(f"  {mass:6.0f} kg: kinematic {np.degrees(lev['kinematic']).min():+.3f} .. {np.degrees(lev['kinematic']).max():+.3f} deg,"
              f" leak {np.degrees(lev['leak']).min():+.3f} .. {np.degrees(lev['leak']).max():+.3f} deg,"
              f" loop {lev['p_eq'].min() / 1e5:.0f}-{lev['p_eq'].max() / 1e5:.0f} bar, tilt arm {lev['arm'].min():.3f}-{lev['arm'].max():.3f} m")
    return best


LIFT_CYCLE = HERE / "inputs" / "telehandler_lift_cycle.csv"


def lift_cycle():
    """The lift valve command of the raise/lower experiments: raise 0.4-10.2 s, lower 12.4-18.2 s."""
    data = np.loadtxt(LIFT_CYCLE, delimiter=",", skiprows=1)
    return data[:, 0], data[:, 1]


def settled_state(model, params, t_settle=3.0):
    """The state after resting t_settle seconds at this pose and load (the tyres find their
    deflections, the penalty joints their loads): a start at rest for any extension and load."""
    r = model.simulate(t_end=t_settle, dt=t_settle, params=params)
    return {s: r[s][-1] for s in model.states}


def run_cycle(model, extension=0.0, load_mass=640.0, t_end=25.0):
    """One raise/lower cycle at full lift command from rest at this pose; returns (result, CPU s)."""
    params, _ = start_params(model, extension=extension, load_mass=load_mass)
    x0 = settled_state(model, params)
    t0 = time.process_time()
    r = model.simulate(t_end=t_end, dt=0.05, params=params, x0=x0, inputs={"u_lift": lift_cycle()})
    return r, time.process_time() - t0


def nominal_wheel_load(model, load_mass):
    """The paper's scale of the errors: the total weight (load included) over four, N."""
    p = dict(zip(model.parameters, model.parameter_values({"load_mass": load_mass})))
    return sum(p["M" + g] for g in "PRBMA") * 9.80665 / 4


def STEADY(t):
    """The lift cycle's steady movement: more than 1.2 s after the valve last moved."""
    return ((t > 1.6) & (t < 10.2)) | ((t > 13.6) & (t < 18.2))


def lift_cycle_with_ramps(ramp):
    """The lift cycle with each valve movement taking `ramp` seconds instead of 0.2 s."""
    t = np.array([0, 0.2, 0.2 + ramp, 10.2, 10.2 + ramp, 12.2, 12.2 + ramp, 18.2, 18.2 + ramp, 30.0])
    return t, np.array([0, 0, 1, 1, 0, 0, -1, -1, 0, 0.0])


def stop_study(model, extension=1.235, ramps=(0.2, 1.0, 2.0)):
    """The end of the lowering at F: the smallest rear wheel load against how fast the lift valve
    closes (the command's ramp), and the lowering speed and cap-side pressure swing at the stop."""
    params, _ = start_params(model, extension=extension)
    x0 = settled_state(model, params)
    print(f"stop of the lowering at extension {extension} m, 640 kg: valve closing ramp -> smallest rear wheel load")
    out = {}
    for ramp in ramps:
        r = model.simulate(t_end=25.0, dt=0.02, params=params, x0=x0, inputs={"u_lift": lift_cycle_with_ramps(ramp)})
        rear = np.minimum(r["wheel_RL"], r["wheel_RR"])
        rate = np.gradient(np.degrees(r["boom_angle"]), r.time)
        after = r.time > 18.2
        out[ramp] = rear[after].min()
        print(f"  ramp {ramp:3.1f} s: smallest rear {rear[after].min():6.0f} N (steady lowering {rear[STEADY(r.time) & (r.time > 12)].min():.0f} N),"
              f" lowering {-rate[(r.time > 16) & (r.time < 18)].mean():.1f} deg/s, rebound up to {rate[after].max():+.1f} deg/s,"
              f" lift cap {r['p_lift_a'][after].min() / 1e5:.0f}-{r['p_lift_a'][after].max() / 1e5:.0f} bar after the stop")
    return out


def raise_lower(model, plt):
    """Boom raise and lower with 640 kg at the extension positions A-F: wheel loads, minimum rear load."""
    rows, runs = [], {}
    for name, s in POSITIONS.items():
        r, cpu = run_cycle(model, extension=s)
        runs[name] = r
        rear = np.minimum(r["wheel_RL"], r["wheel_RR"])
        rows.append((name, s, rear[STEADY(r.time)].min(), rear.min(), r.time[int(np.argmin(rear))],
                     max(r["wheel_FL"].max(), r["wheel_FR"].max()), np.degrees(r["boom_angle"].max()), cpu))
    w4 = nominal_wheel_load(model, 640.0)
    print(f"raise/lower, 640 kg (nominal wheel load W/4 = {w4:.0f} N):")
    print("  pos  ext (m)  min rear steady (N)  min rear (N)  at t (s)  max front (N)  top boom angle (deg)  CPU (s)")
    for row in rows:
        print("  {}    {:5.3f}   {:8.0f}           {:8.0f}      {:5.2f}     {:8.0f}        {:5.1f}            {:5.1f}".format(*row))
    fig, axes = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    for ax, name in zip(axes, ("A", "E")):
        r = runs[name]
        for w in WHEELS:
            ax.plot(r.time, r["wheel_" + w] / 1e3, label=w)
        ax2 = ax.twinx()
        ax2.plot(r.time, np.degrees(r["boom_angle"]), "k--", lw=0.8, label="boom angle")
        ax2.set_ylabel("boom angle (deg)")
        ax.set_ylabel("wheel load (kN)")
        ax.set_title(f"position {name} (extension {POSITIONS[name]:.2f} m), 640 kg: raise 0.4-10.2 s, lower 12.4-18.2 s")
        ax.legend(loc="upper left", ncol=4)
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    save(fig, "telehandler_raise_lower.png")
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot([row[1] for row in rows], [row[3] / 1e3 for row in rows], "o-", label="minimum rear wheel load")
    ax.plot([row[1] for row in rows], [row[2] / 1e3 for row in rows], "s--", label="minimum while moving steadily")
    for row in rows:
        ax.annotate(row[0], (row[1], row[3] / 1e3), textcoords="offset points", xytext=(4, 4))
    ax.axhline(w4 / 1e3, color="grey", ls=":", label="W/4")
    ax.set_xlabel("extension (m)")
    ax.set_ylabel("kN")
    ax.set_title("raise/lower cycle with 640 kg: minimum rear wheel load")
    ax.legend()
    ax.grid(True, alpha=0.3)
    save(fig, "telehandler_min_rear_load.png")
    return runs


def statics_pose(p):
    """Keyword arguments for tests/machines/telehandler_statics.py's pose: the model's pivot and head
    pin (estimates), so the independent statics turn the boom about the same pin."""
    return {"hinge": (p["hinge_x"], p["hinge_z"]), "head": (p["head_x"], p["head_z"])}


def full_raise():
    """The lift command of the load chart: a full raise from 0.4 s until the lift cylinder's stop."""
    return np.array([0.0, 0.2, 0.4, 30.0]), np.array([0.0, 0.0, 1.0, 1.0])


CHART_ANGLES = np.array([-5.0, 5.0, 15.0, 25.0, 35.0, 45.0])   # deg, boom angles of the chart
CHART_LOADS = (0.0, 400.0)          # kg: two loads every position carries; the rear load is linear in it


def rear_during_raise(model, extension, load_mass):
    """(boom angle deg, smaller rear wheel load N) over a slow full raise from rest at this pose:
    at 5 deg/s the boom's inertia forces are ~1 % of its weight, so away from the start the loads
    are the statics of each angle.  The first point is the rest at the Table 2 angle."""
    params, _ = start_params(model, extension=extension, load_mass=load_mass)
    x0 = settled_state(model, params)
    r = model.simulate(t_end=15.0, dt=0.05, params=params, x0=x0, inputs={"u_lift": full_raise()})
    rear = np.minimum(r["wheel_RL"], r["wheel_RR"])
    angle = np.degrees(r["boom_angle"])
    steady = (r.time > 2.5) & (np.gradient(angle, r.time) > 1.0)     # moving, past the start transient
    return np.concatenate([[angle[0]], angle[steady]]), np.concatenate([[rear[0]], rear[steady]])


def load_chart(model, plt):
    """Tipping load against boom angle and extension: from slow raises with 0 and 400 kg, the load
    where the smaller rear wheel load, extrapolated linearly in the fork load, reaches zero; beside
    it the independent statics (tests/machines/telehandler_statics.py) at the same pose."""
    from tests.machines.telehandler_statics import tipping_load
    p = dict(zip(model.parameters, model.parameter_values({})))
    theta0 = math.degrees(p["theta0"])
    angles = np.concatenate([[theta0], CHART_ANGLES])
    sim, stat = {}, {}
    for name, s in POSITIONS.items():
        curves = [rear_during_raise(model, s, m) for m in CHART_LOADS]
        rear = [np.concatenate([[c[1][0]], np.interp(CHART_ANGLES, c[0][1:], c[1][1:], left=np.nan, right=np.nan)])
                for c in curves]
        slope = (rear[1] - rear[0]) / (CHART_LOADS[1] - CHART_LOADS[0])
        sim[name] = CHART_LOADS[0] - rear[0] / slope
        stat[name] = np.array([tipping_load(extension=s, boom_rotation=math.radians(a - theta0), **statics_pose(p))
                               for a in angles])
    print("load chart: tipping load (kg) against boom angle, bgc (slow raise, 0 and 400 kg) / independent statics")
    print("  pos  " + "  ".join(f"{a:11.1f}" for a in angles) + "   (deg)")
    for name in POSITIONS:
        print(f"  {name}    " + "  ".join(f"{a:5.0f}/{b:5.0f}" for a, b in zip(sim[name], stat[name])))
    fig, ax = plt.subplots(figsize=(9, 5))
    for i, (name, s) in enumerate(POSITIONS.items()):
        line, = ax.plot(angles, sim[name], "o-", label=f"{name} ({s:.2f} m)")
        ax.plot(angles, stat[name], ":", color=line.get_color())
    ax.axhline(640, color="grey", ls="--", lw=0.8)
    ax.annotate("640 kg: every movement allowed (paper, Sec. 4.1.1)", (angles[0], 660), fontsize=8)
    ax.axhline(1600, color="grey", ls="--", lw=0.8)
    ax.annotate("1600 kg: the paper's heaviest test load", (angles[0], 1620), fontsize=8)
    ax.set_xlabel("boom angle (deg)")
    ax.set_ylabel("tipping load (kg)")
    ax.set_title("load chart: fork load at which a rear wheel unloads (dots: bgc, dotted: statics)")
    ax.legend(title="extension", ncol=3, fontsize=8)
    ax.grid(True, alpha=0.3)
    save(fig, "telehandler_load_chart.png")
    return angles, sim, stat


EXT_LIFT = HERE / "inputs" / "telehandler_extension_lift.csv"
EXT_EXT = HERE / "inputs" / "telehandler_extension_ext.csv"
TILT_CYCLE = HERE / "inputs" / "telehandler_tilt_cycle.csv"


def load_input(path):
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    return data[:, 0], data[:, 1]


def rest_ends(r, commands, quiet=1.5):
    """Indices where every valve command has been 0 for at least `quiet` s: the ends of the rests."""
    busy = np.zeros(len(r.time), dtype=bool)
    for c in commands:
        busy |= np.abs(np.interp(r.time, *c)) > 1e-9
    ends, since = [], None
    for i, t in enumerate(r.time):
        if busy[i]:
            if since is not None and r.time[i - 1] - since >= quiet:
                ends.append(i - 1)
            since = None
        elif since is None:
            since = t
    if since is not None and r.time[-1] - since >= quiet:
        ends.append(len(r.time) - 1)
    return ends


def extension_cycle(model, plt):
    """Raise the boom to about horizontal with 640 kg, extend the mobile boom to its stop (F),
    retract it, lower: the wheel loads over time, and at each rest the rear loads against the
    independent statics of the pose the run reached (its boom angle and slide)."""
    from tests.machines.telehandler_statics import wheel_loads
    params, _ = start_params(model)
    x0 = settled_state(model, params)
    inputs = {"u_lift": load_input(EXT_LIFT), "u_ext": load_input(EXT_EXT)}
    r = model.simulate(t_end=32.0, dt=0.02, params=params, x0=x0, inputs=inputs)
    p = dict(zip(model.parameters, model.parameter_values({})))
    print("extension cycle, 640 kg: at rest, bgc / independent statics of the reached pose (N)")
    rows = []
    for i in rest_ends(r, inputs.values()):
        stat = wheel_loads(640.0, extension=r["slide_s"][i], boom_rotation=r["boom_angle"][i] - p["theta0"],
                           **statics_pose(p))
        rows.append((r.time[i], r["slide_s"][i], math.degrees(r["boom_angle"][i]),
                     r["wheel_RL"][i] + r["wheel_RR"][i], stat["RL"] + stat["RR"]))
        print("  t {:5.1f} s  slide {:5.3f} m  boom {:5.1f} deg  rear axle {:7.0f} / {:7.0f}".format(*rows[-1]))
    rear = np.minimum(r["wheel_RL"], r["wheel_RR"])
    print(f"  smallest rear wheel load {rear.min():.0f} N at {r.time[np.argmin(rear)]:.2f} s")
    fig, (ax, axs) = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    for w in WHEELS:
        ax.plot(r.time, r["wheel_" + w] / 1e3, label=w)
    ax.set_ylabel("wheel load (kN)")
    ax.set_title("640 kg: raise 0.4-3.8 s, extend 6-16 s, retract 18.5-24.5 s, lower 26.5-28.5 s")
    ax.legend(ncol=4)
    ax.grid(True, alpha=0.3)
    axs.plot(r.time, r["slide_s"], label="slide (m)")
    axs.set_ylabel("extension (m)")
    ax2 = axs.twinx()
    ax2.plot(r.time, np.degrees(r["boom_angle"]), "k--", lw=0.8)
    ax2.set_ylabel("boom angle (deg, dashed)")
    axs.set_xlabel("time (s)")
    axs.grid(True, alpha=0.3)
    save(fig, "telehandler_extension.png")
    return r, rows


def tilt_cycle(model, plt):
    """Crowd and dump the fork with 640 kg at the Table 2 pose: the wheel loads and the fork angle."""
    params, _ = start_params(model)
    x0 = settled_state(model, params)
    u = load_input(TILT_CYCLE)
    r = model.simulate(t_end=12.0, dt=0.02, params=params, x0=x0, inputs={"u_tilt": u})
    fork = np.degrees(r["fork_angle"] - r["fork_angle"][0])
    print(f"tilt cycle, 640 kg: fork {fork.min():+.1f} .. {fork.max():+.1f} deg; rear axle "
          f"{(r['wheel_RL'] + r['wheel_RR']).min():.0f} .. {(r['wheel_RL'] + r['wheel_RR']).max():.0f} N; "
          f"tilt cap {r['p_tilt_a'].min() / 1e5:.0f} .. {r['p_tilt_a'].max() / 1e5:.0f} bar")
    fig, ax = plt.subplots(figsize=(9, 4))
    for w in WHEELS:
        ax.plot(r.time, r["wheel_" + w] / 1e3, label=w)
    ax.set_ylabel("wheel load (kN)")
    ax.set_xlabel("time (s)")
    ax2 = ax.twinx()
    ax2.plot(r.time, fork, "k--", lw=0.8)
    ax2.set_ylabel("fork pitch from the start (deg, dashed)")
    ax.set_title("640 kg, Table 2 pose: tilt valve crowd 1.0-1.5 s, dump 4.0-4.5 s, back 8.0-8.3 s")
    ax.legend(ncol=4, loc="center left")
    ax.grid(True, alpha=0.3)
    save(fig, "telehandler_tilt.png")
    return r


def levelling_prediction(model, r, load_mass, **overrides):
    """The independent levelling calculation (tests/machines/telehandler_levelling.py) along a
    run's boom rotation: (kinematic, kinematic + leak-equalised) fork errors in deg, plus the
    platform's own pitch the run had (the fork angle is absolute, like the paper's inclinometers).
    `overrides`: parameter values the run had besides the model's (other pins)."""
    from tests.machines.telehandler_levelling import levelling as lev
    p = dict(zip(model.parameters, model.parameter_values({"load_mass": load_mass, **overrides})))
    delta = np.maximum(r["boom_angle"] - r["boom_angle"][0], 0.0)
    grid = np.linspace(0.0, max(delta.max(), 1e-6), 40)
    out = lev(p, grid)
    pitch = -2 * np.arctan2(r["platform.qy_s.q"], r["platform.qw_s.q"])
    pitch = np.degrees(pitch - pitch[0])
    kin = np.degrees(np.interp(delta, grid, out["kinematic"])) + pitch
    return kin, kin + np.degrees(np.interp(delta, grid, out["leak"]))


def levelling(model, plt):
    """Self-levelling: the fork's pitch error over a lift cycle at 0 and 1600 kg (paper: +-0.25 / +-0.5 deg),
    beside the pin geometry's error and the geometry plus the leak-equalised loop pressure."""
    fig, axes = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    out = {}
    for ax, m in zip(axes, (0.0, 1600.0)):
        r, _ = run_cycle(model, extension=0.0, load_mass=m)
        err = np.degrees(r["fork_angle"] - r["fork_angle"][0])
        kin, full = levelling_prediction(model, r, m)
        moving = r.time > 1.0
        out[m] = (err[moving].min(), err[moving].max(), kin[moving].min(), kin[moving].max(),
                  full[moving].min(), full[moving].max(), np.degrees(r["boom_angle"].max() - r["boom_angle"][0]))
        ax.plot(r.time, err, label="bgc")
        ax.plot(r.time, kin, "--", label="pin geometry (+ platform pitch)")
        ax.plot(r.time, full, ":", label="geometry + leak-equalised loop pressure")
        lim = 0.25 if m == 0 else 0.5
        ax.axhspan(-lim, lim, color="grey", alpha=0.15, label=f"measured +-{lim} deg (paper)")
        ax.set_ylabel("fork pitch error (deg)")
        ax.set_title(f"{m:.0f} kg, position A: raise 0.4-10.2 s, lower 12.4-18.2 s")
        ax.legend(fontsize=8, loc="upper left")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    print("self-levelling, position A, lift cycle: fork pitch error (deg) min / max: bgc | geometry | geometry + leak")
    for m, (lo, hi, klo, khi, flo, fhi, travel) in out.items():
        print(f"  {m:6.0f} kg: {lo:+.3f} / {hi:+.3f} | {klo:+.3f} / {khi:+.3f} | {flo:+.3f} / {fhi:+.3f}"
              f"   over {travel:.1f} deg of boom travel")
    save(fig, "telehandler_levelling.png")
    return out


def repeated_cycles(t, u, n, period=25.0):
    """The command (t, u) of one cycle repeated n times, one every `period` seconds."""
    keep = t < period
    return (np.concatenate([t[keep] + k * period for k in range(n)] + [[n * period]]),
            np.concatenate([u[keep]] * n + [[0.0]]))


def levelling_cycles(model, n=5):
    """The fork error over n lift cycles in a row at position A (the paper: +-0.25 deg at 0 kg and
    +-2 deg at 1600 kg after five cycles)."""
    out = {}
    for m in (0.0, 1600.0):
        params, _ = start_params(model, load_mass=m)
        x0 = settled_state(model, params)
        r = model.simulate(t_end=25.0 * n, dt=0.05, params=params, x0=x0,
                           inputs={"u_lift": repeated_cycles(*lift_cycle(), n)})
        err = np.degrees(r["fork_angle"] - r["fork_angle"][0])[r.time > 1.0]
        last = np.degrees(r["fork_angle"] - r["fork_angle"][0])[r.time > 25.0 * (n - 1)]
        out[m] = (err.min(), err.max(), last.min(), last.max())
        print(f"self-levelling over {n} lift cycles, {m:6.0f} kg: {err.min():+.2f} .. {err.max():+.2f} deg"
              f" (the last cycle {last.min():+.2f} .. {last.max():+.2f})")
    return out


def paper_checks(model):
    """What the paper states in its text (its measured curves are figures only), run on the model:
    1020 kg lifted and lowered at E (its Fig. 23), the tyres' vertical travel (<= 5 mm in its tests,
    Sec. 4), the overcentre flow of a slow descent (about 20 L/min, retracted, Fig. 22; idle 1000 rpm)."""
    r, _ = run_cycle(model, extension=1.0, load_mass=1020.0)
    rear = np.minimum(r["wheel_RL"], r["wheel_RR"])
    print(f"1020 kg at E, lift cycle: smallest rear wheel load {rear.min():.0f} N (steady {rear[STEADY(r.time)].min():.0f} N)")
    k = model.parameters["k_tyre"]
    for ext in (0.0, 1.0):
        r, _ = run_cycle(model, extension=ext)
        travel = max(np.ptp(r["wheel_" + w][STEADY(r.time)]) for w in WHEELS) / k
        peak = max(np.ptp(r["wheel_" + w]) for w in WHEELS) / k
        print(f"640 kg at {ext:.0f} m: tyre deflection travel {travel * 1e3:.1f} mm while moving steadily, {peak * 1e3:.1f} mm with the stops")
    params, _ = start_params(model)
    params["hyd.engine_rpm"] = 1000.0
    x0 = settled_state(model, params)
    raise_then_lower = (np.array([0, 0.2, 0.4, 8.0, 8.2, 9.0, 9.2, 14.0, 14.2, 30.0]),
                        np.array([0, 0, 1, 1, 0, 0, -1, -1, 0, 0.0]))
    r = model.simulate(t_end=15.0, dt=0.02, params=params, x0=x0, inputs={"u_lift": raise_then_lower})
    q = r["hyd.Q_overcentre"][(r.time > 10.5) & (r.time < 13.5)] * 6e4
    print(f"slow descent at 1000 rpm, 640 kg, retracted: overcentre flow {q.mean():.1f} L/min (paper: about 20, Fig. 22),"
          f" pump {r['hyd.Q_pump'][-1] * 6e4:.1f} L/min")


def realtime(model):
    """The real-time factor of the lift cycle: simulated seconds per CPU second."""
    r, cpu = run_cycle(model)
    print(f"real-time factor: {r.time[-1]:.0f} s simulated in {cpu:.2f} s CPU = {r.time[-1] / cpu:.2f} "
          f"({len(model.states)} states, {r.stats['steps']} steps)")
    return r.time[-1] / cpu


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--equilibrium", action="store_true")
    ap.add_argument("--fit-levelling", action="store_true", help="fit the slave and tilt pins, print them")
    ap.add_argument("--only", default="")
    args = ap.parse_args(argv)
    model = compile_machine()
    if args.equilibrium:
        equilibrium(model)
        return 0
    if args.fit_levelling:
        fit_levelling(model)
        return 0
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    PLOTS.mkdir(exist_ok=True)
    every = ("realtime", "raise_lower", "stop", "levelling", "extension", "tilt", "load_chart", "paper")
    only = set(filter(None, args.only.split(","))) or set(every)
    t0 = time.process_time()
    if "realtime" in only:
        realtime(model)
    if "raise_lower" in only:
        raise_lower(model, plt)
    if "stop" in only:
        stop_study(model)
    if "levelling" in only:
        levelling(model, plt)
        levelling_cycles(model)
    if "extension" in only:
        extension_cycle(model, plt)
    if "tilt" in only:
        tilt_cycle(model, plt)
    if "load_chart" in only:
        load_chart(model, plt)
    if "paper" in only:
        paper_checks(model)
    print(f"experiments: {time.process_time() - t0:.0f} s CPU")
    return 0


if __name__ == "__main__":
    sys.exit(main())
