"""The closed loop on data with an undeclared effect in it (issue: five effect families on two
machines), and a control case without one."""
import numpy as np
import pytest

from bgc.tools.calibrate import calibrate

from .synthetic import FIXTURES, QUANTUM, Case, make_data

pytestmark = pytest.mark.slow

CYL_FAMILIES = ["coulomb_friction", "viscous_friction", "external_leakage", "dead_band"]
TANK_FAMILIES = ["overflow", "external_leakage", "input_lag", "internal_leakage"]
CYL_TRUTH = {"k": 1.6e5, "ps": 1.2e7}
TANK_TRUTH = {"kp": 1.2e-5, "a1": 1.8e-5, "a2": 2.2e-5}

CASES = {
    # effect family: (case, location, the effect's parameter in the augmented model, true value, families)
    "coulomb_friction": (Case("valve_cylinder.bg", "ValveCylinder",
                              "  effects.CoulombFriction fr(Fc = 1500.0, v_eps = 2e-4);\n  bond load -> fr.a;",
                              CYL_TRUTH, ["x", "p"], 6.0), "load", "cal_load_coul.Fc", 1500.0, CYL_FAMILIES),
    "external_leakage": (Case("valve_cylinder.bg", "ValveCylinder",
                              "  effects.ExternalLeakage lk(G = 5e-12);\n  bond cap -> lk.a;",
                              CYL_TRUTH, ["x", "p"], 6.0), "cap", "cal_cap_leak.G", 5e-12, CYL_FAMILIES),
    "dead_band": (Case("valve_cylinder.bg", "ValveCylinder", "", CYL_TRUTH, ["x", "p"], 6.0),
                  "u", "cal_u_deadband", 0.15, CYL_FAMILIES),
    "overflow": (Case("two_tanks.bg", "TwoTanks",
                      "  effects.Overflow spill(e_max = 2452.0, k = 2e-6, w = 1.0);\n  bond upper -> spill.a;",
                      TANK_TRUTH, ["h1", "h2"], 600.0), "upper", "cal_upper_spill.e_max", 2452.0, TANK_FAMILIES),
    "input_lag": (Case("two_tanks.bg", "TwoTanks", "", TANK_TRUTH, ["h1", "h2"], 600.0),
                  "u", "cal_u_tau", 25.0, TANK_FAMILIES),
}
FITS = {"valve_cylinder.bg": ["k=1e4:1e6", "ps=1e6:5e7"], "two_tanks.bg": ["kp=1e-7:1e-3", "a1=1e-7:1e-3", "a2=1e-7:1e-3"]}


def with_input_effect(case, family, value):
    """Input effects are written into the truth by replacing the input's uses."""
    if family == "dead_band":
        text = (FIXTURES / case.base).read_text().replace("x = u,", "x = (if abs(u) < 0.15 then 0 else u - 0.15*sign(u)),")
    else:
        text = (FIXTURES / case.base).read_text().replace(
            "Sf pump(f = kp*u);", "Sf pump(f = kp*lag.q);\n  Se lag_src(e = u);\n  1 lag_j;\n  R lag_r(r = 25.0);\n"
            "  C lag(c = 1.0, q0 = 3.0);\n  bond lag_src -> lag_j;\n  bond lag_j -> lag_r;\n  bond lag_j -> lag;")
    return text


@pytest.mark.parametrize("family", sorted(CASES))
def test_missing_effect_is_found_added_and_fitted(family, tmp_path, monkeypatch):
    case, location, pname, true_value, families = CASES[family]
    if family in ("dead_band", "input_lag"):
        fixture = tmp_path / case.base
        fixture.write_text(with_input_effect(case, family, true_value))
        monkeypatch.setattr("tests.tools.calibrate.synthetic.FIXTURES", tmp_path)
    est, val = tmp_path / "est.csv", tmp_path / "val.csv"
    kind = "valve" if case.base.startswith("valve") else "pump"
    sigma = make_data(case, f"{kind}_est", est, seed=11)
    make_data(case, f"{kind}_val", val, seed=12)
    cal = calibrate(FIXTURES / case.base, est, inputs={"u": "cmd"},
                    outputs={o: f"meas_{o}" for o in case.outputs}, fit=FITS[case.base], validate=val,
                    diagnose=True, max_effects=1, families=families)
    top = cal.rounds[0][0]
    assert (top["effect"], top["location"]) == (family, location), cal.rounds[0][:3]
    assert [(c.effect, c.location) for c in cal.after.effects] == [(family, location)]
    for o in case.outputs:
        span = float(np.ptp(cal.before.fit.residuals[o] + cal.before.fit.simulated[o]))
        noise = float(np.sqrt(sigma[o] ** 2 + (QUANTUM * span) ** 2 / 12))
        before, after = cal.before.fit.errors[o]["rmse"], cal.after.fit.errors[o]["rmse"]
        assert after <= 1.5 * noise, (o, after, noise)
        assert before >= 3 * after, (o, before, after)
        assert cal.validation["after"][o]["rmse"] < cal.validation["before"][o]["rmse"]
    # The effect's parameter: within 10 % of the truth and within 5 standard errors.  The noise
    # (0.5 % of the range on 601 samples of two channels) gives standard errors of 0.5-3 %; the
    # smoothing of the effects (tanh, transition widths) that the truth shares adds no bias.
    value = cal.after.fit.values[pname]
    assert value == pytest.approx(true_value, rel=0.10)
    assert abs(value - true_value) <= 5 * cal.after.fit.stderr[pname] + 0.02 * abs(true_value)


def test_control_case_finds_no_missing_effect(tmp_path):
    case = Case("two_tanks.bg", "TwoTanks", "", TANK_TRUTH, ["h1", "h2"], 600.0)
    est = tmp_path / "est.csv"
    make_data(case, "pump_est", est, seed=21)
    cal = calibrate(FIXTURES / case.base, est, inputs={"u": "cmd"}, outputs={"h1": "meas_h1", "h2": "meas_h2"},
                    fit=FITS[case.base], diagnose=True, families=TANK_FAMILIES, report_dir=tmp_path / "report")
    assert cal.verdict == "no significant missing effect"
    assert cal.after.effects == []
    assert all(c["delta_bic"] > -10 for c in cal.rounds[0])
    for name, truth in TANK_TRUTH.items():
        assert cal.after.fit.values[name] == pytest.approx(truth, rel=0.02)
    import json

    rep = json.loads((tmp_path / "report" / "report.json").read_text())
    assert set(rep) >= {"error_before", "error_after", "validation", "effects_added", "candidates", "params"}
    assert set(rep["error_after"]["h2"]) == {"rmse", "nrmse", "fit"} and rep["effects_added"] == []
    assert (tmp_path / "report" / "report.md").exists() and (tmp_path / "report" / "fit_h2.png").exists()
