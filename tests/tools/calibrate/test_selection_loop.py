"""Selection in the closed loop (issue 11 §4): coloured noise that plain BIC takes for an effect, two
effects at once, and an "improvement" that only fits the estimation record."""
import numpy as np
import pandas as pd
import pytest

from bgc.tools.calibrate import calibrate

from .synthetic import FIXTURES, Case, make_data
from .test_closed_loop import CYL_FAMILIES, CYL_TRUTH, FITS, TANK_FAMILIES, TANK_TRUTH

pytestmark = pytest.mark.slow


def ar1(rho: float, n: int, rng) -> np.ndarray:
    e, x = rng.normal(size=n), np.zeros(n)
    for k in range(1, n):
        x[k] = rho * x[k - 1] + e[k]
    return x / x.std()


def test_coloured_noise_is_not_taken_for_an_effect(tmp_path):
    """The two tanks without any extra effect, plus AR(1) noise (rho 0.95, 1 % of each range): plain
    BIC (N = 602) would add an internal leakage (its ΔBIC about -100); with N_eff (about 40) nothing
    is significant and nothing is added."""
    case = Case("two_tanks.bg", "TwoTanks", "", TANK_TRUTH, ["h1", "h2"], 600.0)
    est = tmp_path / "est.csv"
    make_data(case, "pump_est", est, seed=21)
    df = pd.read_csv(est)
    rng = np.random.default_rng(4)
    for o in ("h1", "h2"):
        df[f"meas_{o}"] += 0.01 * np.ptp(df[f"meas_{o}"]) * ar1(0.95, len(df), rng)
    df.to_csv(est, index=False)
    cal = calibrate(FIXTURES / case.base, est, inputs={"u": "cmd"}, outputs={"h1": "meas_h1", "h2": "meas_h2"},
                    fit=FITS[case.base], diagnose=True, families=TANK_FAMILIES, max_effects=2)
    first = cal.rounds[0]
    assert min(c["delta_bic_plain"] for c in first) < -50           # plain BIC would have added one
    assert all(c["delta_bic"] > -10 for c in first)
    assert all(c["n_eff"] < 0.2 * 602 for c in first)
    # nothing added; the residual is the coloured noise, and the verdict does not call it white
    assert cal.after.effects == [] and cal.verdict_code == "unexplained_residual"
    assert not any(c["accepted"] for c in first) and all(c["reason"].startswith("not significant") for c in first)


def test_two_effects_at_once_are_both_found(tmp_path):
    """Coulomb friction at the load and a leak at the cap-side line, both in the truth: two rounds add
    both (in either order), each at its place, and the third finds nothing more."""
    addition = ("  effects.CoulombFriction fr(Fc = 1500.0, v_eps = 2e-4);\n  bond load -> fr.a;\n"
                "  effects.ExternalLeakage lk(G = 5e-12);\n  bond cap -> lk.a;")
    case = Case("valve_cylinder.bg", "ValveCylinder", addition, CYL_TRUTH, ["x", "p"], 6.0)
    est = tmp_path / "est.csv"
    make_data(case, "valve_est", est, seed=11)
    cal = calibrate(FIXTURES / case.base, est, inputs={"u": "cmd"}, outputs={"x": "meas_x", "p": "meas_p"},
                    fit=FITS[case.base], diagnose=True, max_effects=3, families=CYL_FAMILIES)
    added = {(c.effect, c.location) for c in cal.after.effects}
    assert added == {("coulomb_friction", "load"), ("external_leakage", "cap")}, [r[:2] for r in cal.rounds]
    assert cal.after.fit.values["cal_load_coul.Fc"] == pytest.approx(1500.0, rel=0.10)
    # measured 6.3e-12: the fitted v_eps of the friction (1 % of the RMS velocity, the truth 2e-4 m/s)
    # trades with the leak; alone (test_closed_loop) it comes within 10 %
    assert cal.after.fit.values["cal_cap_leak.G"] == pytest.approx(5e-12, rel=0.30)
    assert len(cal.rounds) == 3 and not any(c["accepted"] for c in cal.rounds[2])


def test_an_effect_that_only_fits_the_estimation_part_is_refused(tmp_path):
    """The upper tank spills (overflow at e_max = 2452 Pa) for the first 450 s only, and in the last
    quarter the pump runs 20 % harder without any spill.  The overflow fits the spills (ΔBIC about -26
    with N_eff, -1350 plain), but fitted on the first three quarters it predicts spills that do not
    come: the held-out error rises (measured +54 %); its spill coefficient is also not determined.
    The loop adds nothing and says why."""
    import bgc
    from .synthetic import input_signal

    text = (FIXTURES / "two_tanks.bg").read_text()
    spill = bgc.compile(source=text.replace("end TwoTanks;", "  effects.Overflow spill(e_max = 2452.0, k = 2e-6, "
                                                            "w = 1.0);\n  bond upper -> spill.a;\nend TwoTanks;"))
    plain = bgc.compile(source=text)
    t = np.linspace(0, 600, 301)
    u = input_signal("pump_est", t, 600.0) * np.where(t > 440, 1.2, 1.0)
    early = t <= 450
    r1 = spill.simulate(times=t[early], params=TANK_TRUTH, inputs={"u": (t, u)}, rtol=1e-10, atol=1e-12)
    r2 = plain.simulate(times=t[~early], t_start=float(t[early][-1]), params=TANK_TRUTH, inputs={"u": (t, u)},
                        x0={s: float(r1[s][-1]) for s in plain.states}, rtol=1e-10, atol=1e-12)
    rng = np.random.default_rng(7)
    cols = {"time": t, "cmd": u}
    for o in ("h1", "h2"):
        y = np.concatenate([r1[o], r2[o]])
        cols[f"meas_{o}"] = y + rng.normal(0, 0.005 * np.ptp(y), t.size)
    pd.DataFrame(cols).to_csv(tmp_path / "est.csv", index=False)
    cal = calibrate(FIXTURES / "two_tanks.bg", tmp_path / "est.csv", inputs={"u": "cmd"},
                    outputs={"h1": "meas_h1", "h2": "meas_h2"}, fit=FITS["two_tanks.bg"], diagnose=True,
                    families=["overflow"], max_effects=1)
    top = cal.rounds[0][0]
    assert (top["effect"], top["location"]) == ("overflow", "upper")
    assert top["delta_bic"] < -10 and top["delta_bic_plain"] < -500 and not top["accepted"]
    assert top["holdout_after"] > 1.2 * top["holdout_before"]
    assert "held-out error rose" in top["reason"]
    assert cal.after.effects == []
    assert "stopped: overflow at upper rejected" in cal.verdict and "held-out error rose" in cal.rejection


def test_two_sampling_rates_choose_the_same_effect_and_values(tmp_path):
    """The Coulomb-friction cylinder recorded at 100 Hz (601 samples) and the same record kept every 4th
    sample: the same effect at the same place, every parameter within one standard error of the other
    rate's (measured: Fc 1509.5 +- 2.0 and 1507.7 +- 4.0 N, k 159956 and 159967 N/m +- 226)."""
    from .test_closed_loop import CASES

    case, location, pname, _, families = CASES["coulomb_friction"]
    case = Case(case.base, case.model, case.addition, case.params, case.outputs, case.t_end, n=601)
    make_data(case, "valve_est", tmp_path / "fine.csv", seed=11)
    pd.read_csv(tmp_path / "fine.csv").iloc[::4].to_csv(tmp_path / "coarse.csv", index=False)
    fits = []
    for name in ("fine", "coarse"):
        cal = calibrate(FIXTURES / case.base, tmp_path / f"{name}.csv", inputs={"u": "cmd"},
                        outputs={"x": "meas_x", "p": "meas_p"}, fit=FITS[case.base], diagnose=True, max_effects=1,
                        families=families)
        assert [(c.effect, c.location) for c in cal.after.effects] == [("coulomb_friction", location)]
        fits.append(cal.after.fit)
    fine, coarse = fits
    for name, value in fine.values.items():
        assert abs(value - coarse.values[name]) < coarse.stderr[name], (name, value, coarse.values[name])
