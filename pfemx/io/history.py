"""``history.csv``: one row per converged step, flushed at once so a stopped run stays readable."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

__all__ = ["HistoryWriter", "read_history"]


class HistoryWriter:
    """Writes rows with a fixed set of columns; only rank 0 touches the file."""

    def __init__(self, path: Path, columns: list[str], rank: int):
        self.columns, self.rank = list(columns), rank
        self._file = None
        if rank == 0:
            # open for the writer's life (one row per step, closed by close()): no with-block
            self._file = open(path, "w", newline="")  # noqa: SIM115
            self._csv = csv.writer(self._file)
            self._csv.writerow(self.columns)
            self._file.flush()

    def write(self, row: dict) -> None:
        """Append one row; missing columns are left empty."""
        if self._file is None:
            return
        self._csv.writerow([_fmt(row.get(c, "")) for c in self.columns])
        self._file.flush()

    def close(self) -> None:
        """Close the file."""
        if self._file is not None:
            self._file.close()
            self._file = None


def _fmt(v):
    if isinstance(v, float):
        return repr(v)
    return v


def read_history(path) -> dict[str, np.ndarray]:
    """Read a ``history.csv`` into a dict of float arrays keyed by column name."""
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    header, data = rows[0], rows[1:]
    out = {}
    for j, name in enumerate(header):
        col = [r[j] if j < len(r) else "" for r in data]
        out[name] = np.array([float(c) if c != "" else np.nan for c in col])
    return out
