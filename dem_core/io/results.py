"""One result type for a run's series and one CSV format for it (issue 30 part 3).

A punch's rows by depth, a ship run's rows by time and a monolithic system's recorded signals
are the same thing: named columns of float arrays of one length, in SI units, with run figures
(:attr:`RunResult.info`) and header comment lines (:attr:`RunResult.comment`) beside them.

The CSV file: the comment lines first, each as ``# <line>``; then the column names joined by
commas; then one line per row, each value written with ``format(value, ".<digits>g")``
(``digits`` = 10 for the punch and ship CSVs) or, with ``digits=None``, as ``repr(value)``:
the shortest text that reads back to the same float (the monolithic system's full-precision
CSV). Lines end in ``\\n``; the file is written atomically (:func:`dem_core.io.atomic.atomic_path`).

numpy only: ``models`` reads and writes these files in processes that must not load numba.
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

__all__ = ["RunResult", "write_result_csv", "read_result_csv"]


@dataclass(eq=False)
class RunResult(Mapping):
    """A run's series: ``columns`` (name -> float array, SI units, all one length), ``info``
    (run figures: steps, wall time, ...; not written to the CSV) and ``comment`` (the CSV's
    header comment lines, joined by newlines; "" for none).

    It reads as a mapping of its columns (``result["depth"]``, ``list(result)`` = the names,
    ``len(result)`` = the number of columns), so code written for a plain dict of columns takes
    it unchanged."""

    columns: dict
    info: dict = field(default_factory=dict)
    comment: str = ""

    def __getitem__(self, name):
        return self.columns[name]

    def __iter__(self):
        return iter(self.columns)

    def __len__(self):
        return len(self.columns)

    @classmethod
    def from_rows(cls, names: Iterable[str], rows, info: dict | None = None) -> "RunResult":
        """The result whose column ``names[i]`` is the i-th value of each row of ``rows`` (a
        sequence of equal-length rows of numbers; none gives empty columns)."""
        names = list(names)
        data = np.asarray(rows, dtype=float).reshape(-1, len(names))
        return cls({name: data[:, i].copy() for i, name in enumerate(names)}, dict(info or {}))

    def with_comment(self, comment: str | None) -> "RunResult":
        """The same columns and info with ``comment`` (None: no comment) as the header."""
        return replace(self, comment=comment or "")


def write_result_csv(path, result: RunResult, names: Iterable[str] | None = None, *,
                     digits: int | None = 10) -> Path:
    """Write ``result`` as a CSV (module docstring) atomically: the columns ``names`` in that
    order (None: all, in the result's order), ``result.comment`` as the header comment.
    ``digits``: significant digits of each value; None writes ``repr(value)`` (full precision).
    Returns the path. ValueError, nothing written, if a column is missing or the columns'
    lengths differ."""
    from dem_core.io.atomic import atomic_path
    path = Path(path)
    names = list(result.columns) if names is None else list(names)
    missing = [name for name in names if name not in result.columns]
    if missing:
        raise ValueError(f"CSV {str(path)!r}: the result has no column(s) {', '.join(missing)}")
    # tolist(): Python floats, formatted exactly as the float type formats them
    values = [np.asarray(result.columns[name], dtype=float).reshape(-1).tolist()
              for name in names]
    lengths = {len(v) for v in values}
    if len(lengths) > 1:
        raise ValueError(f"CSV {str(path)!r}: the columns differ in length: "
                         + ", ".join(f"{n} {len(v)}" for n, v in zip(names, values)))
    text = repr if digits is None else (lambda v, spec=f".{int(digits)}g": format(v, spec))
    with atomic_path(path) as tmp:
        with open(tmp, "w", encoding="utf-8", newline="\n") as fh:
            for line in result.comment.splitlines():
                fh.write(f"# {line}\n")
            fh.write(",".join(names) + "\n")
            for row in zip(*values):
                fh.write(",".join(map(text, row)) + "\n")
    return path


def read_result_csv(path, required: Iterable[str] = (), *, what: str = "CSV") -> RunResult:
    """The :class:`RunResult` of a CSV written by :func:`write_result_csv` (or any CSV of a
    header line and rows of numbers): comment lines (``#``) before the header become
    ``comment`` (the ``# `` taken off), comment and blank lines elsewhere are skipped.
    ValueError naming ``what`` and the file when it is not a readable file, is empty (no
    header line), lacks a column of ``required`` (all missing ones named), repeats a column
    name, or has a row that is not numbers, one per column."""
    path = Path(path)
    where = f"{what} {str(path)!r}"
    if not path.is_file():
        from dem_core.engine.errors import not_a_file
        raise ValueError(f"{where}: {not_a_file(path)}")
    comment, header, rows = [], None, []
    with open(path, encoding="utf-8") as fh:
        for number, line in enumerate(fh, 1):
            line = line.rstrip("\r\n")
            if line.startswith("#"):
                if header is None:
                    comment.append(line[2:] if line.startswith("# ") else line[1:])
                continue
            if not line.strip():
                continue
            if header is None:
                header = line.split(",")
                continue
            rows.append(_numbers(line, len(header), f"{where} line {number}"))
    if header is None:
        raise ValueError(f"{where}: empty file (no header line)")
    repeated = sorted({name for name in header if header.count(name) > 1})
    if repeated:
        raise ValueError(f"{where}: column(s) named twice: {', '.join(repeated)}")
    missing = [name for name in required if name not in header]
    if missing:
        raise ValueError(f"{where}: missing column(s) {', '.join(missing)}")
    result = RunResult.from_rows(header, rows)
    return result.with_comment("\n".join(comment))


def _numbers(line: str, count: int, where: str) -> list[float]:
    fields = line.split(",")
    if len(fields) != count:
        raise ValueError(f"{where}: {len(fields)} values for the {count} columns")
    try:
        return [float(v) for v in fields]
    except ValueError:
        raise ValueError(f"{where}: not numbers: {line[:200]!r}") from None
