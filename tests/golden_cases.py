"""The golden cases: every example and fixture, with the settings its CSV golden uses.
Regenerate on purpose only: `python -m tests.update_goldens` (commit the change on its own)."""
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = Path(__file__).resolve().parent / "golden"

CASES = {
    "mass_spring_damper": ROOT / "examples" / "mass_spring_damper.bg",
    "quarter_car": ROOT / "examples" / "quarter_car.bg",
    "orifice_tank": ROOT / "examples" / "orifice_tank.bg",
    "two_tanks_hierarchical": ROOT / "examples" / "two_tanks_hierarchical.bg",
    "r_loop": ROOT / "tests" / "fixtures" / "r_loop.bg",
    "two_masses": ROOT / "tests" / "fixtures" / "two_masses.bg",
}
SAMPLE_EVERY = 10   # keep every 10th row of the default experiment
RTOL, ATOL = 1e-10, 1e-14


def equations_text(path) -> str:
    from bgc.pipeline import run

    eq = run(str(path), until="equations")["equations"]
    return "\n".join(f"{n} = {e}" for n, e in eq.explicit()) + "\n"


def sampled_result(path):
    import bgc

    r = bgc.compile(path).simulate(rtol=RTOL, atol=ATOL)
    keep = slice(None, None, SAMPLE_EVERY)
    return r.time[keep], {n: r[n][keep] for n in r.names}
