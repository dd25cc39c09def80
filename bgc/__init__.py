"""bgc: a compiler for bond graph models of machines.

    import bgc
    model = bgc.compile("examples/mass_spring_damper.bg")
    result = model.simulate(t_end=5, inputs={"F": 1.0})
    model = bgc.compile(source="model A ... end A;")     # source text, explicitly
    model = bgc.compile(tree=source_file, search_path=["my/libs"])   # a parsed (edited) model
    table = bgc.sweep("m.bg", params={"k": (100, 400, 7)}, metrics={"peak": "max(x)"})   # docs/sweeps.md
"""
from __future__ import annotations

from .backend_c.runtime import Model, Result, SolverError
from .diagnostics import BgcError
from .version import __version__


def compile(path=None, *, source: str | None = None, tree=None, model: str | None = None, out_dir=None,
            search_path=None, linear_solver: str | None = None, sensitivities: bool = True) -> Model:
    """Compile the .bg file `path`, the text `source=` or the parsed SourceFile `tree=` (exactly one)
    to a simulatable Model; cached by content.

    A positional argument is always a file path; source text is passed only as `source=`.  A tree is
    what tools that edit models pass (bgc/frontend/edit.py).  `search_path=[folders]`: where imports
    are also looked for (after the model file's folder and bgc's libraries, before $BGC_PATH).
    `linear_solver="dense"|"band"|"klu"`: CVODE's linear solver instead of the compiler's choice.
    `sensitivities=False`: without the sensitivity code (for models that are only simulated: it
    roughly doubles the C of a machine model); a separate cache entry."""
    from .pipeline import run

    comp = run(path, source=source, tree=tree, model=model, until="build", out_dir=out_dir,
               search_path=search_path, linear_solver=linear_solver, sensitivities=sensitivities)
    m = Model(comp.results["build"], experiment=comp.experiment,   # a cache entry may be another's
              presentation=comp.presentation)
    m.cache_hit = comp.cache_hit
    m.timings = comp.timings
    return m


def export_fmu(path=None, out=None, *, source: str | None = None, tree=None, model: str | None = None,
               force: bool = False, search_path=None):
    """Write the model as an FMI 2.0 FMU (Model Exchange and Co-Simulation, Linux x86_64) to the file
    `out`; see docs/fmu.md.  An existing file is replaced only with `force=True`."""
    from .pipeline import export_fmu as _export

    return _export(path, out, source=source, tree=tree, model=model, force=force, search_path=search_path)


def sweep(*args, **kwargs):
    """A parameter study (grid, Monte Carlo, load chart), one row of metrics per run, on a Dask cluster or
    in series: bgc.tools.sweep.sweep, documented in docs/sweeps.md.  Imported on first use (Dask is heavy)."""
    from .tools.sweep import sweep as _sweep

    return _sweep(*args, **kwargs)


__all__ = ["compile", "export_fmu", "sweep", "Model", "Result", "SolverError", "BgcError", "__version__"]
