"""The calibration report: report.json, report.md and PNG plots in one folder."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ...output_paths import check_output_folder


def _json_safe(x):
    if isinstance(x, dict):
        return {str(k): _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return float(x) if np.isfinite(x) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def report_dict(cal) -> dict:
    after = cal.after
    params = {k: {"value": v, "stderr": after.fit.stderr.get(k)} for k, v in after.fit.values.items()}
    return _json_safe({
        "error_before": cal.before.fit.errors,
        "error_after": after.fit.errors,
        "validation": cal.validation or None,
        "effects_added": [{"effect": c.effect, "location": c.location,
                           "params": {n: after.fit.values.get(n) for n in c.param_names()}} for c in after.effects],
        "candidates": cal.rounds[0] if cal.rounds else [],
        "rounds": cal.rounds,
        "params": params,
        "params_before": {k: {"value": v, "stderr": cal.before.fit.stderr.get(k)} for k, v in cal.before.fit.values.items()},
        "verdict": cal.verdict,
        "residual_before": cal.analysis_before,
        "residual_after": cal.analysis_after,
        "sensitivities": "finite differences of whole simulations (scipy least_squares, 2-point)",
    })


def _plot_name(output: str) -> str:
    return f"fit_{output.replace('.', '_')}.png"


def report_files(top: str, outputs) -> list[str]:
    """The names a report writes into its folder (the calibrated model only after a diagnosis added effects)."""
    return ["report.json", "report.md", f"{top}_calibrated.bg"] + [_plot_name(m) for m in outputs]


def check_report_dir(folder, force: bool, top: str, outputs, protected) -> None:
    """Before calibrating: the report folder is a folder, and it is not the home of a file of the run that
    the report would replace (`protected`: (path, what) pairs); one that holds files needs `force`."""
    check_output_folder("report folder", folder, force, report_files(top, outputs), protected)


def write_report(cal, folder: Path, data, inputs, outputs, top: str, base_model) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    rep = report_dict(cal)
    (folder / "report.json").write_text(json.dumps(rep, indent=1))
    if len(cal.stages) > 1:
        (folder / f"{top}_calibrated.bg").write_text(cal.after.source)
    _plots(cal, folder, data, outputs)
    (folder / "report.md").write_text(_markdown(cal, rep, top))


def _plots(cal, folder: Path, data, outputs) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    for m, col in outputs.items():
        fig, (a1, a2) = plt.subplots(2, 1, sharex=True, figsize=(9, 6))
        a1.plot(data.time, data.column(col), "k.", ms=2, label=f"measured {col}")
        a1.plot(data.time, cal.before.fit.simulated[m], label="before")
        a1.plot(data.time, cal.after.fit.simulated[m], label="after")
        a1.legend()
        a1.set_ylabel(m)
        a2.plot(data.time, cal.before.fit.residuals[m], label="residual before")
        a2.plot(data.time, cal.after.fit.residuals[m], label="residual after")
        a2.legend()
        a2.set_xlabel("time")
        for a in (a1, a2):
            a.grid(True, alpha=0.3)
        fig.tight_layout()
        fig.savefig(folder / _plot_name(m), dpi=100)
        plt.close(fig)


def _markdown(cal, rep: dict, top: str) -> str:
    out = [f"# Calibration of `{top}`", "", f"**Verdict:** {cal.verdict or 'fit only (no diagnosis)'}", ""]
    out += ["## Error", "", "| channel | RMSE before | RMSE after | NRMSE before % | NRMSE after % | fit before % | fit after % |",
            "|---|---|---|---|---|---|---|"]
    for m in rep["error_before"]:
        b, a = rep["error_before"][m], rep["error_after"][m]
        out.append(f"| {m} | {b['rmse']:.4g} | {a['rmse']:.4g} | {b['nrmse']:.3g} | {a['nrmse']:.3g} | "
                   f"{b['fit']:.3g} | {a['fit']:.3g} |")
    if rep.get("validation"):
        out += ["", "Validation data:", "", "| channel | RMSE before | RMSE after |", "|---|---|---|"]
        for m in rep["validation"]["before"]:
            out.append(f"| {m} | {rep['validation']['before'][m]['rmse']:.4g} | {rep['validation']['after'][m]['rmse']:.4g} |")
    out += ["", "## Parameters", "", "| parameter | value | standard error |", "|---|---|---|"]
    for k, v in rep["params"].items():
        se = v["stderr"]
        out.append(f"| {k} | {v['value']:.6g} | {se:.3g} |" if se is not None else f"| {k} | {v['value']:.6g} | – |")
    for i, rnd in enumerate(cal.rounds, 1):
        out += ["", f"## Candidates, round {i}", "", "| effect | location | score | ΔBIC |", "|---|---|---|---|"]
        for c in rnd[:12]:
            out.append(f"| {c['effect']} | {c['location']} | {c['score']:.3f} | {c['delta_bic']:.1f} |")
    out += ["", "## Residual before", ""]
    for m, a in rep["residual_before"].items():
        where = ", ".join(f"{w['condition']} (x{w['ms_ratio']:.2f})" for w in a["concentrates_where"])
        out.append(f"- {m}: bias {a['bias']:.3g}, std {a['std']:.3g}, "
                   f"{'white' if a['whiteness']['white'] else 'not white'}; concentrates where {where}")
    out += ["", "Plots: " + ", ".join(f"`{_plot_name(m)}`" for m in rep["error_before"]), ""]
    return "\n".join(out)
