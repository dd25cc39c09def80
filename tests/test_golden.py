"""Stored equations text and CSV samples for every example: a change in numbers fails."""
import csv

import numpy as np
import pytest

from .golden_cases import CASES, GOLDEN, equations_text, sampled_result


@pytest.mark.parametrize("name", sorted(CASES))
def test_equations_golden(name):
    expected = (GOLDEN / f"{name}.equations.txt").read_text()
    assert equations_text(CASES[name]) == expected


@pytest.mark.parametrize("name", sorted(CASES))
def test_csv_golden(name):
    with open(GOLDEN / f"{name}.csv") as fh:
        rows = list(csv.reader(fh))
    header, data = rows[0], np.array(rows[1:], dtype=float)
    time, cols = sampled_result(CASES[name])
    assert header == ["time"] + list(cols)
    assert np.array_equal(time, data[:, 0])
    for j, col in enumerate(header[1:], start=1):
        ref = data[:, j]
        scale = np.max(np.abs(ref)) + 1e-300
        # the solver is deterministic; the margin only absorbs libm/compiler differences
        assert np.max(np.abs(cols[col] - ref)) <= 1e-8 * scale, col
