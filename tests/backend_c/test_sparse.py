"""Sparse Jacobians (issue 13.2): the CSR pattern known at compile time holds every non-zero of the
Jacobian; dense, band and KLU give the same trajectories; the automatic choice (dense for small
models, band for chains, KLU for a grid of tanks) is what `bgc check` says and what the run uses."""
import sys

import numpy as np
import pytest

import bgc
from bgc.pipeline import run

from ..conftest import ROOT

sys.path.insert(0, str(ROOT / "bench"))
from bench_chain import chain_source  # noqa: E402
from grid import grid_source  # noqa: E402


def pattern(model) -> set[tuple[int, int]]:
    """The (row, column) pairs of the model's compiled CSR pattern."""
    lib, ffi = model._lib, model._ffi
    rowptr, colind = ffi.new("const int **"), ffi.new("const int **")
    lib.bgc_jac_pattern(rowptr, colind)
    n = len(model.states)
    return {(i, colind[0][k]) for i in range(n) for k in range(rowptr[0][i], rowptr[0][i + 1])}


def finite_difference_jacobian(model, x: np.ndarray, t: float = 0.3) -> np.ndarray:
    """Central differences of the compiled right-hand side (independent of the analytic Jacobian)."""
    n = x.size
    J = np.zeros((n, n))
    for j in range(n):
        h = 1e-6 * max(1.0, abs(x[j]))
        up, down = x.copy(), x.copy()
        up[j] += h
        down[j] -= h
        J[:, j] = (model.rhs(t, up) - model.rhs(t, down)) / (2 * h)
    return J


@pytest.fixture(scope="module")
def grid():
    return bgc.compile(source=grid_source(11))     # 121 states: the smallest grid KLU is chosen for


@pytest.fixture(scope="module")
def chain():
    return bgc.compile(source=chain_source(40))    # 80 states, tridiagonal


def test_the_choice_follows_the_pattern(grid, chain):
    small = bgc.compile(ROOT / "examples" / "quarter_car.bg")
    assert (small.linear_solver, chain.linear_solver, grid.linear_solver) == ("dense", "band", "klu")
    # the grid: 121 states, 121 + 4 * 11 * 10 non-zeros, half-bandwidths 11 (row by row)
    assert "linear solver: klu (121 states, 561 non-zeros in the Newton matrix, half-bandwidths 11/11)" \
        in grid.report.splitlines()
    assert len(pattern(grid)) == 121 + 4 * 11 * 10
    assert grid.simulate(t_end=1.0, dt=0.5).stats["linear_solver"] == "klu"


@pytest.mark.parametrize("which", ["grid", "chain", "quarter_car"])
def test_the_pattern_holds_every_non_zero_of_a_finite_difference_jacobian(which, grid, chain):
    model = {"grid": grid, "chain": chain}.get(which) or bgc.compile(ROOT / "examples" / "quarter_car.bg")
    rng = np.random.default_rng(7)
    n = len(model.states)
    nonzero = set()
    for _ in range(3):
        x = rng.uniform(-1.0, 1.0, n) * (1e-2 if which == "grid" else 1.0)
        J = finite_difference_jacobian(model, x)
        scale = np.abs(J).max()
        nonzero |= {(int(i), int(j)) for i, j in zip(*np.nonzero(np.abs(J) > 1e-7 * scale))}
        # and the analytic values (the pattern's entries scattered) match the differences
        assert np.allclose(model.jacobian(0.3, x), J, rtol=1e-5, atol=1e-7 * scale)
    assert nonzero and nonzero <= pattern(model)
    assert all((i, i) in pattern(model) for i in range(n))     # the diagonal of I - gamma J


@pytest.mark.parametrize("which", ["grid", "chain", "quarter_car"])
def test_klu_band_and_dense_give_the_same_trajectories(which, grid, chain):
    model = {"grid": grid, "chain": chain}.get(which) or bgc.compile(ROOT / "examples" / "quarter_car.bg")
    t_end = {"grid": 200.0, "chain": 2.0}.get(which, 1.0)
    runs = {s: model.simulate(t_end=t_end, dt=t_end / 20, rtol=1e-8, atol=1e-12, linear_solver=s)
            for s in ("dense", "band", "klu")}
    assert [r.stats["linear_solver"] for r in runs.values()] == ["dense", "band", "klu"]
    for name in runs["dense"].names:
        ref = runs["dense"][name]
        scale = np.abs(ref).max() or 1.0
        for s in ("band", "klu"):
            assert np.allclose(runs[s][name], ref, rtol=1e-6, atol=1e-6 * scale), (s, name)
    # the grid fills: mass balance, the tanks hold what came in minus what drained
    if which == "grid":
        r = runs["klu"]
        held = sum(r[s] for s in model.states)
        assert held[-1] > 0 and held[-1] < 1e-3 * t_end


def test_a_bad_linear_solver_is_refused(chain):
    with pytest.raises(ValueError, match="linear_solver must be one of dense, band, klu"):
        chain.simulate(t_end=0.1, linear_solver="lu")
    with pytest.raises(bgc.BgcError, match="no linear solver `lu`"):
        bgc.compile(source=chain_source(3), linear_solver="lu")


def test_a_chosen_solver_is_in_the_build_and_its_key(tmp_path):
    auto = bgc.compile(source=chain_source(10))
    forced = bgc.compile(source=chain_source(10), linear_solver="klu")
    assert auto.linear_solver == "band" and forced.linear_solver == "klu" and auto.folder != forced.folder
    assert forced.simulate(t_end=0.5).stats["linear_solver"] == "klu"
    assert "linear solver used: klu (chosen by the user)" in forced.report
    comp = run(source=chain_source(10), until="jacobian")
    assert "linear solver: band (20 states, 58 non-zeros" in comp.report()


def test_a_tridiagonal_matrix_of_20_000_states_takes_the_band_lu_and_a_larger_one_klu():
    from bgc.backend_c.emit import choose_linear_solver

    # a chain's Newton matrix: 3 non-zeros a row, half-bandwidths 1/1
    assert choose_linear_solver(20_000, 3 * 20_000 - 2, 1, 1, True) == "band"
    assert choose_linear_solver(40_000, 3 * 40_000 - 2, 1, 1, True) == "klu"
    assert choose_linear_solver(20_000, 3 * 20_000 - 2, 1, 1, False) == "dense"   # no analytic Jacobian
