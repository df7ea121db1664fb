"""Reading user curves (speed–resistance, J–KT–KQ) from small numeric CSV files."""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np


def read_numeric_csv(path: str | Path, columns: tuple[str, ...], parameter: str = "curve_csv") -> np.ndarray:
    """Rows of ``len(columns)`` finite numbers (an optional non-numeric header row first, blank
    rows ignored, extra columns ignored), at least two rows, first column strictly increasing.
    Errors raise ValueError naming ``parameter``, the file and the row."""
    path = Path(path)
    names = ",".join(columns)
    if not path.is_file():
        raise ValueError(f"{parameter}: file {str(path)!r} does not exist")
    rows = []
    with open(path, newline="") as fh:
        for i, row in enumerate(csv.reader(fh)):
            if not row or all(not c.strip() for c in row):
                continue
            try:
                values = [float(c) for c in row[:len(columns)]]
            except ValueError:
                if not rows and i == 0:
                    continue  # header
                raise ValueError(f"{parameter} {path}: row {i + 1} is not numbers {names}: {row}") from None
            if len(values) != len(columns):
                raise ValueError(f"{parameter} {path}: row {i + 1} has {len(values)} of the columns {names}")
            rows.append(values)
    data = np.asarray(rows, dtype=float).reshape(-1, len(columns))
    if data.shape[0] < 2 or not np.all(np.isfinite(data)):
        raise ValueError(f"{parameter} {path}: need at least two finite rows {names}")
    if not np.all(np.diff(data[:, 0]) > 0):
        raise ValueError(f"{parameter} {path}: {columns[0]} must be strictly increasing")
    return data
