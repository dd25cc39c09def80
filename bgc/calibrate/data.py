"""Measured data: a table with a `time` column (CSV, or Parquet when pyarrow is present)."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..frontend.diagnostics import BgcError


@dataclass
class Dataset:
    path: str
    time: np.ndarray
    columns: dict[str, np.ndarray]

    def column(self, name: str) -> np.ndarray:
        if name not in self.columns:
            raise BgcError(f"{self.path}: no column `{name}`", None,
                           hint="columns: " + ", ".join(["time"] + list(self.columns)))
        return self.columns[name]


def load_data(path) -> Dataset:
    import pandas as pd

    path = str(path)
    if not Path(path).exists():
        raise BgcError(f"cannot read data file {path}: no such file")
    try:
        df = pd.read_parquet(path) if path.endswith((".parquet", ".pq")) else pd.read_csv(path)
    except Exception as exc:   # pandas raises many kinds; all mean "not a table we can read"
        raise BgcError(f"cannot read data file {path}: {exc}") from None
    if "time" not in df.columns:
        raise BgcError(f"{path}: the data needs a `time` column", None,
                       hint="columns: " + ", ".join(map(str, df.columns)))
    t = df["time"].to_numpy(dtype=float)
    if t.size < 3 or np.any(np.diff(t) <= 0):
        raise BgcError(f"{path}: `time` must increase strictly and have at least 3 rows")
    cols = {}
    for c in df.columns:
        if c != "time":
            try:
                cols[str(c)] = df[c].to_numpy(dtype=float)
            except (TypeError, ValueError):
                continue
    return Dataset(path, t, cols)
