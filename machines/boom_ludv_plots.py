"""The SWE-85 LUDV boom: a current step on both variants, and the Bode plot of the simplified
linear model (eq. 7).

    python machines/boom_ludv_plots.py        # writes machines/plots/boom_ludv_*.png

The runs are exactly
    bgc simulate machines/excavator_boom_ludv.bg --model ExcavatorBoomLudv --input I=machines/inputs/current_step_0.8A.csv
    bgc simulate machines/excavator_boom_ludv.bg --model ExcavatorBoomLudvSimplified --input I=machines/inputs/current_step_0.8A.csv
    bgc linearize machines/boom_ludv_simplified.bg --inputs xv --outputs y --bode machines/plots/boom_ludv_bode.png
"""
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def main() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    import pandas as pd

    out = HERE / "plots"
    out.mkdir(exist_ok=True)
    data = {}
    for variant in ("ExcavatorBoomLudv", "ExcavatorBoomLudvSimplified"):
        csv = out / f"boom_ludv_{variant}.csv"
        subprocess.run([sys.executable, "-m", "bgc", "simulate", str(HERE / "excavator_boom_ludv.bg"), "--model", variant,
                        "--input", f"I={HERE / 'inputs' / 'current_step_0.8A.csv'}", "--out", str(csv), "--force"], check=True, cwd=ROOT)
        data[variant] = pd.read_csv(csv)
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 7))
    for variant, d in data.items():
        label = "detailed (eqs. 2-3)" if variant == "ExcavatorBoomLudv" else "simplified (Q1 = Kq xv)"
        axes[0].plot(d["time"], d["Q1"] * 6e4, label=label)
        axes[1].plot(d["time"], np.degrees(d["theta"]), label=label)
        axes[2].plot(d["time"], d["p1"] / 1e6, label=f"{label}: head side")
    axes[0].axhline(2.825e-4 * (0.8 - 0.1) * 6e4, color="k", ls=":", label="Kq KI (I - Id)")
    axes[0].set_ylabel("Q1 [L/min]")
    axes[1].set_ylabel("boom angle [deg]")
    axes[2].set_ylabel("p1 [MPa]")
    axes[2].set_xlabel("time [s]")
    axes[0].set_title("SWE-85 boom: valve current step 0 -> 0.8 A at t = 0.5 s")
    for a in axes:
        a.grid(True, alpha=0.3)
        a.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "boom_ludv_step.png", dpi=100)
    plt.close(fig)
    subprocess.run([sys.executable, "-m", "bgc", "linearize", str(HERE / "boom_ludv_simplified.bg"), "--inputs", "xv",
                    "--outputs", "y", "--bode", str(out / "boom_ludv_bode.png"), "--force"], check=True, cwd=ROOT,
                   stdout=subprocess.DEVNULL)
    print("wrote", out / "boom_ludv_step.png", out / "boom_ludv_bode.png")


if __name__ == "__main__":
    main()
