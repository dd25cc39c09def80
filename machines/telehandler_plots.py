"""The AUSA T164 telehandler's experiments (machines/telehandler_t164.bg) and their plots.

    python machines/telehandler_plots.py --equilibrium   # start values that hold the Table 2 pose
    python machines/telehandler_plots.py --fit-levelling # slave and tilt pins that level the fork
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


def start_params(model, extension=0.0, load_mass=None):
    """Parameters for a start at rest: the static pressures of this pose and load."""
    params = {"extension": extension}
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
    from tests.machines.telehandler_levelling import levelling, pins, slave_length
    try:
        lev = levelling({**p, "load_mass": heavy, "m_load": heavy}, np.linspace(0.0, BOOM_TRAVEL, 15))
    except ValueError:                        # no attachment angle follows the slave: not a loop
        return 1e3
    g = pins(p)
    d_slave = slave_length(g, BOOM_TRAVEL) - slave_length(g, 0.0)
    d_tilt = 0.5625 * d_slave
    tilt_x0 = d_tilt + 0.02
    from tests.machines.telehandler_levelling import tilt_length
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


def raise_lower(model, plt):
    """Boom raise and lower with 640 kg at the extension positions A-F: wheel loads, minimum rear load."""
    rows, runs = [], {}
    for name, s in POSITIONS.items():
        r, cpu = run_cycle(model, extension=s)
        runs[name] = r
        rear = np.minimum(r["wheel_RL"], r["wheel_RR"])
        rows.append((name, s, rear.min(), r.time[int(np.argmin(rear))], max(r["wheel_FL"].max(), r["wheel_FR"].max()),
                     np.degrees(r["boom_angle"].max()), cpu))
    w4 = nominal_wheel_load(model, 640.0)
    print(f"raise/lower, 640 kg (nominal wheel load W/4 = {w4:.0f} N):")
    print("  pos  ext (m)  min rear (N)  at t (s)  max front (N)  top boom angle (deg)  CPU (s)")
    for row in rows:
        print("  {}    {:5.3f}   {:8.0f}      {:5.2f}     {:8.0f}        {:5.1f}            {:5.1f}".format(*row))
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
    ax.plot([row[1] for row in rows], [row[2] / 1e3 for row in rows], "o-", label="minimum rear wheel load")
    for row in rows:
        ax.annotate(row[0], (row[1], row[2] / 1e3), textcoords="offset points", xytext=(4, 4))
    ax.axhline(w4 / 1e3, color="grey", ls=":", label="W/4")
    ax.set_xlabel("extension (m)")
    ax.set_ylabel("kN")
    ax.set_title("raise/lower cycle with 640 kg: minimum rear wheel load")
    ax.legend()
    ax.grid(True, alpha=0.3)
    save(fig, "telehandler_min_rear_load.png")
    return runs


def static_rear_load(model, extension, load_mass):
    """The smaller rear wheel load at rest at this pose and load (N), after settling."""
    params, _ = start_params(model, extension=extension, load_mass=load_mass)
    r = model.simulate(t_end=3.0, dt=0.05, params=params)
    if min(r["wheel_RL"].min(), r["wheel_RR"].min()) <= 0.0:
        return np.nan                          # a rear wheel lifted: tipped
    return min(r["wheel_RL"][-1], r["wheel_RR"][-1])


def load_chart(model, plt):
    """Minimum rear wheel load at rest against extension and fork load; the tipping load where it is 0."""
    loads = np.array([0.0, 400.0, 800.0, 1200.0, 1600.0])
    table, tipping = {}, {}
    for name, s in POSITIONS.items():
        rear = []
        for m in loads:
            try:
                rear.append(static_rear_load(model, s, m))
            except bgc.SolverError:           # tipped over: the rear wheels lifted off
                rear.append(np.nan)
        rear = np.array(rear)
        table[name] = rear
        ok = np.isfinite(rear)
        slope, icpt = np.polyfit(loads[ok], rear[ok], 1)          # at rest the statics are linear in the load
        tipping[name] = -icpt / slope
    print("load chart at the Table 2 boom angle (-18.5 deg): smaller rear wheel load at rest (N)")
    print("  pos  " + "  ".join(f"{m:6.0f} kg" for m in loads) + "   tipping load (kg)")
    for name in POSITIONS:
        print(f"  {name}    " + "  ".join(f"{v:9.0f}" for v in table[name]) + f"   {tipping[name]:8.0f}")
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    for name, s in POSITIONS.items():
        ax1.plot(loads, table[name] / 1e3, "o-", label=f"{name} ({s:.2f} m)")
    ax1.axhline(0, color="k", lw=0.8)
    ax1.set_xlabel("fork load (kg)")
    ax1.set_ylabel("smaller rear wheel load (kN)")
    ax1.legend(title="extension")
    ax1.grid(True, alpha=0.3)
    ax2.plot(list(POSITIONS.values()), [tipping[n] for n in POSITIONS], "s-")
    ax2.set_xlabel("extension (m)")
    ax2.set_ylabel("tipping load (kg)")
    ax2.set_title("load where the rear wheels unload (boom at -18.5 deg)")
    ax2.grid(True, alpha=0.3)
    save(fig, "telehandler_load_chart.png")
    return table, tipping


def levelling(model, plt):
    """Self-levelling: the fork's pitch error over a lift cycle at 0 and 1600 kg (paper: +-0.25 / +-0.5 deg)."""
    fig, ax = plt.subplots(figsize=(9, 4))
    out = {}
    for m in (0.0, 1600.0):
        r, _ = run_cycle(model, extension=0.0, load_mass=m)
        err = np.degrees(r["fork_angle"] - r["fork_angle"][0])
        moving = r.time > 1.0
        out[m] = (err[moving].min(), err[moving].max(), np.degrees(r["boom_angle"].max() - r["boom_angle"][0]))
        ax.plot(r.time, err, label=f"{m:.0f} kg")
    print("self-levelling, position A, lift cycle: fork pitch error (deg) min / max, boom travel (deg)")
    for m, (lo, hi, travel) in out.items():
        print(f"  {m:6.0f} kg: {lo:+.3f} / {hi:+.3f}   over {travel:.1f} deg of boom travel")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("fork pitch error (deg)")
    ax.set_title("self-levelling over a lift cycle (raise 0.4-10.2 s, lower 12.4-18.2 s), position A")
    ax.legend()
    ax.grid(True, alpha=0.3)
    save(fig, "telehandler_levelling.png")
    return out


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
    only = set(filter(None, args.only.split(","))) or {"raise_lower", "load_chart", "levelling", "realtime"}
    if "realtime" in only:
        realtime(model)
    if "raise_lower" in only:
        raise_lower(model, plt)
    if "levelling" in only:
        levelling(model, plt)
    if "load_chart" in only:
        load_chart(model, plt)
    return 0


if __name__ == "__main__":
    sys.exit(main())
