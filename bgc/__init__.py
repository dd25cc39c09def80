"""bgc: a compiler for bond graph models of machines.

    import bgc
    model = bgc.compile("examples/mass_spring_damper.bg")
    result = model.simulate(t_end=5, inputs={"F": 1.0})
    model = bgc.compile(source="model A ... end A;")     # source text, explicitly
"""
from __future__ import annotations

from .backend_c.runtime import Model, Result, SolverError
from .frontend.diagnostics import BgcError
from .version import __version__


def compile(path=None, *, source: str | None = None, model: str | None = None, out_dir=None) -> Model:
    """Compile the .bg file `path` (or the text `source=`) to a simulatable Model; cached by content.

    A positional argument is always a file path; source text is passed only as `source=`."""
    from .pipeline import run

    comp = run(path, source=source, model=model, until="build", out_dir=out_dir)
    m = Model(comp.results["build"], experiment=comp.experiment)   # a cache entry may be another's
    m.cache_hit = comp.cache_hit
    m.timings = comp.timings
    return m


__all__ = ["compile", "Model", "Result", "SolverError", "BgcError", "__version__"]
