"""The executors (bgc/tools/executor.py): results in the tasks' order from every back end, errors and
interruptions handled, a compiled model reaching a worker by reference; a calibration whose multistart
and candidate diagnosis run on two processes gives the serial results exactly."""
import pickle

import numpy as np
import pytest

import bgc
from bgc import BgcError
from bgc.tools.calibrate import calibrate
from bgc.tools.calibrate.data import Dataset
from bgc.tools.calibrate.fit import FitParam, Problem, fit_model
from bgc.tools.executor import DaskExecutor, ModelRef, ProcessExecutor, SerialExecutor, make_executor

from ..conftest import EXAMPLES
from .calibrate.test_loop import write_case

MSD = str(EXAMPLES / "mass_spring_damper.bg")


def square_or_fail(x):
    if x == 3:
        raise ValueError("three")
    return x * x


def final_deflection(task):
    """In a worker: load the model by reference, simulate, return the last deflection."""
    ref, k = task
    return float(ref.load().simulate(t_end=1.0, dt=0.1, params={"k": k})["x"][-1])


@pytest.fixture(scope="module")
def pool():
    with ProcessExecutor(2) as ex:
        yield ex


@pytest.mark.parametrize("kind", ["serial", "pool"])
def test_results_come_in_the_tasks_order_and_errors_go_where_asked(kind, pool):
    ex = SerialExecutor() if kind == "serial" else pool
    seen = []
    out = ex.map(square_or_fail, [5, 1, 3, 2], on_result=lambda i, v: seen.append(i),
                 on_error=lambda i, exc: f"failed: {exc}")
    assert out == [25, 1, "failed: three", 4]
    assert sorted(seen) == [0, 1, 2, 3]
    with pytest.raises(ValueError, match="three"):
        ex.map(square_or_fail, [1, 3])


def test_an_exception_of_on_result_stops_the_map_in_the_client():
    class Stop(Exception):
        pass

    def stop_at_second(i, value):
        if i == 1:
            raise Stop

    done = []
    with pytest.raises(Stop):
        SerialExecutor().map(lambda x: done.append(x) or x, [1, 2, 3, 4], on_result=stop_at_second)
    assert done == [1, 2]                    # nothing ran after the interruption


def test_a_model_reaches_a_worker_by_its_cache_folder(pool):
    model = bgc.compile(MSD)
    ref = ModelRef.of(model)
    assert pickle.loads(pickle.dumps(ref)) == ref
    ks = [100.0, 200.0, 400.0]
    here = [final_deflection((ref, k)) for k in ks]
    assert pool.map(final_deflection, [(ref, k) for k in ks]) == here
    # F = 1 N on k: the deflection after 1 s is near 1/k, oscillating (m = 2 kg, b = 3 N s/m)
    assert here == pytest.approx([1 / k for k in ks], rel=0.6)


def test_a_problem_pickles_with_its_model_by_reference():
    model = bgc.compile(MSD)
    t = np.linspace(0, 1, 11)
    data = Dataset("d", t, {"F": np.ones_like(t), "x": 1 / 200 * (1 - np.cos(10 * t))})
    problem = Problem(model, data, {"F": "F"}, {"x": "x"})
    again = pickle.loads(pickle.dumps(problem))
    assert again.model.folder == model.folder
    assert np.array_equal(again.scaled_residual({"k": 250.0}), problem.scaled_residual({"k": 250.0}))


def test_a_multistart_fit_on_two_processes_equals_the_serial_one(pool):
    model = bgc.compile(MSD)
    t = np.linspace(0, 2, 101)
    truth = model.simulate(times=t, params={"k": 300.0, "b": 5.0})
    data = Dataset("d", t, {"F": np.ones_like(t), "x": truth["x"]})
    params = [FitParam("k", 200.0, 50.0, 1000.0, 200.0), FitParam("b", 3.0, 0.5, 20.0, 3.0)]
    serial = fit_model(Problem(model, data, {"F": "F"}, {"x": "x"}), params, multistart=3)
    parallel = fit_model(Problem(model, data, {"F": "F"}, {"x": "x"}), params, multistart=3, executor=pool)
    assert serial.values == parallel.values and serial.cost == parallel.cost and serial.nfev == parallel.nfev
    assert serial.values["k"] == pytest.approx(300.0, rel=1e-4) and serial.values["b"] == pytest.approx(5.0, rel=1e-3)


@pytest.mark.slow
def test_a_diagnosis_on_two_processes_gives_the_serial_results(tmp_path, pool):
    """The leaking tank of test_loop: two candidate families, a multistart of 1, serial and on a
    process pool of two: the same ranking, the same numbers, the same effect added."""
    folder, *_ = write_case(tmp_path)
    kw = dict(inputs={"Qin": "pump"}, outputs={"level": "h"}, fit=["A0=1e-5:1e-3", "tank.q0=0:0.1"],
              diagnose=True, max_effects=1, multistart=1, families=["external_leakage", "overflow"])
    lines = []
    serial = calibrate(folder / "tank.bg", tmp_path / "d.csv", **kw)
    parallel = calibrate(folder / "tank.bg", tmp_path / "d.csv", executor=pool, progress=lines.append, **kw)
    assert len(serial.rounds[0]) >= 2
    assert serial.rounds == parallel.rounds
    assert serial.before.fit.values == parallel.before.fit.values
    assert serial.after.fit.values == parallel.after.fit.values
    assert [(c.effect, c.location) for c in parallel.after.effects] == [("external_leakage", "tank_node")]
    assert parallel.verdict == serial.verdict
    assert len(lines) == len(serial.rounds[0]) and all(line.startswith("round 1: candidate ") for line in lines)


def test_make_executor_chooses_the_back_end():
    assert isinstance(make_executor(workers=1), SerialExecutor)
    assert isinstance(make_executor(workers=3, kind="serial"), SerialExecutor)
    with make_executor(workers=2) as ex:
        assert isinstance(ex, ProcessExecutor) and ex.workers == 2
    for bad in (0, -1, 1.5, True):
        with pytest.raises(BgcError, match="--workers must be a whole number"):
            make_executor(workers=bad)
    with pytest.raises(BgcError, match="executor kind must be one of"):
        make_executor(kind="threads")


def test_an_unreachable_scheduler_is_a_clear_error():
    with pytest.raises(BgcError, match="cannot reach a Dask scheduler") as err:
        DaskExecutor(scheduler="tcp://127.0.0.1:9", connect_timeout=1)
    assert "dask scheduler" in err.value.hint


def test_calibrate_on_the_command_line_passes_workers_and_scheduler_to_the_loop(monkeypatch, tmp_path, capsys):
    import bgc.tools.calibrate as calibrate_package
    from bgc.cli import main

    seen = {}

    def record(*args, **kw):
        seen.update(kw)
        raise KeyboardInterrupt            # stop there: the CLI reports an interrupted calibration

    monkeypatch.setattr(calibrate_package, "calibrate", record)
    argv = ["calibrate", MSD, "--data", str(tmp_path / "d.csv"), "--output", "x=x", "--fit", "k"]
    assert main(argv + ["--workers", "2"]) == 130
    assert seen["workers"] == 2 and seen["scheduler"] is None
    assert main(argv + ["--scheduler", "tcp://10.0.0.1:8786"]) == 130
    assert seen["workers"] is None and seen["scheduler"] == "tcp://10.0.0.1:8786"
    assert main(argv) == 130 and seen["workers"] is None and seen["scheduler"] is None   # in series


def test_workers_and_a_scheduler_together_are_an_error():
    """`--workers 2 --scheduler ADDRESS` ran on the scheduler's workers and dropped --workers without a
    word: the two ask for different clusters (checked before any connection is tried)."""
    with pytest.raises(BgcError, match="--workers 2 and --scheduler tcp://127.0.0.1:9 ask for two clusters"):
        make_executor(workers=2, scheduler="tcp://127.0.0.1:9")
    with pytest.raises(BgcError, match="ask for two clusters"):
        bgc.sweep(EXAMPLES / "mass_spring_damper.bg", params={"k": [1.0, 2.0]}, workers=2,
                  scheduler="tcp://127.0.0.1:9")
