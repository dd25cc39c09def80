"""Properties of compiled models, over random cases (seeded): a parameter or start value changed at run time
never recompiles and gives the numbers of a model compiled with that value as its default."""
import random

import numpy as np
import pytest

import bgc

from ..conftest import EXAMPLES

TEXT = (EXAMPLES / "mass_spring_damper.bg").read_text()


def _cache_entries(root):
    return sorted(p.name for p in root.iterdir() if not p.name.startswith("."))


@pytest.mark.parametrize("seed", range(4))
def test_runtime_parameters_equal_compiled_defaults(seed, tmp_path, monkeypatch):
    monkeypatch.setenv("BGC_CACHE_DIR", str(tmp_path / "cache"))
    rng = random.Random(seed)
    m, k, b, x0 = rng.uniform(0.5, 5), rng.uniform(50, 500), rng.uniform(0.1, 10), rng.uniform(-0.1, 0.1)
    base = bgc.compile(EXAMPLES / "mass_spring_damper.bg")
    entries = _cache_entries(tmp_path / "cache")
    run_time = base.simulate(t_end=1.0, dt=0.05, params={"m": m, "k": k, "b": b}, x0={"spring.q": x0},
                             rtol=1e-10, atol=1e-12)
    assert _cache_entries(tmp_path / "cache") == entries            # nothing was compiled
    text = (TEXT.replace("m = 2.0", f"m = {m!r}").replace("k = 200.0", f"k = {k!r}")
            .replace("b = 3.0", f"b = {b!r}").replace("q0 = 0.0", f"q0 = {x0!r}"))
    compiled = bgc.compile(source=text).simulate(t_end=1.0, dt=0.05, rtol=1e-10, atol=1e-12)
    for name in ("x", "pos", "vel", "mass.p"):
        np.testing.assert_array_equal(run_time[name], compiled[name])
