"""The first example of docs/sweeps.md: the LUDV boom's valve gain swept, and its plot.

    python docs/sweeps/ludv_valve_gain.py [OUT.png]      (default docs/sweeps/ludv_valve_gain.png)

The same study as the command in docs/sweeps.md (bgc.sweep is what `bgc sweep` calls): spool.KI, the
spool's stroke per ampere, from 2e-4 to 1.4e-3 m/A on a 0.8 A current step at 0.5 s; per run the
cylinder's stroke in the 3 s, its top speed, the head pressure's peak and the oil the relief spilled.
"""
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

import bgc  # noqa: E402

KI_NOMINAL = 7.0625e-4      # m/A, the model's value (machines/excavator_boom_ludv.bg, hydraulics.ProportionalSpool)


def main(out: str) -> None:
    t, i = np.loadtxt(ROOT / "machines/inputs/current_step_0.8A.csv", delimiter=",", skiprows=1).T
    current = (t, i)
    table = bgc.sweep(ROOT / "machines/excavator_boom_ludv.bg", model="ExcavatorBoomLudv",
                      params={"spool.KI": (2e-4, 1.4e-3, 13)}, inputs={"I": current},
                      metrics={"stroke": "final(y) - initial(y)", "v_max": "max(cyl.v)", "p1_max": "max(p1)",
                               "relief_volume": "integral(relief.Q)"}, workers=1)
    ki = table["spool.KI"] * 1e3
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(7, 7.5))
    axes[0].plot(ki, table["stroke"] * 1e3, "o-")
    axes[0].set_ylabel("stroke in 3 s [mm]")
    axes[1].plot(ki, table["v_max"] * 1e3, "o-")
    axes[1].set_ylabel("top piston speed [mm/s]")
    axes[2].plot(ki, table["p1_max"] / 1e5, "o-")
    axes[2].set_ylabel("head pressure, peak [bar]")
    for ax in axes:
        ax.axvline(KI_NOMINAL * 1e3, color="0.6", ls="--", lw=1)
        ax.grid(True, alpha=0.3)
    axes[0].set_title("LUDV boom, 0.8 A step at 0.5 s: a sweep of spool.KI", fontsize=11)
    axes[-1].set_xlabel("valve gain spool.KI [mm/A]  (dashed: the model's 0.706)")
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    slope = np.polyfit(table["spool.KI"], table["v_max"], 1)
    print(f"wrote {out}; v_max = {slope[0]:.4g} * KI + {slope[1]:.3g} m/s")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else str(Path(__file__).with_suffix(".png")))
