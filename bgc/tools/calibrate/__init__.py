"""The closed loop: fit a model to measured data, analyse the residual, find the missing effect,
add it as a bond graph element, refit, and report the error before and after.

    from bgc.tools.calibrate import calibrate
    report = calibrate("model.bg", "data.csv", inputs={"u": "valve_cmd"}, outputs={"y": "angle"},
                       fit=["k", "tank.q0"], diagnose=True, report_dir="out")
"""
from .data import Dataset, load_data
from .fit import FitParam, FitResult, channel_errors, fit_model
from .loop import calibrate

__all__ = ["calibrate", "load_data", "Dataset", "FitParam", "FitResult", "fit_model", "channel_errors"]
