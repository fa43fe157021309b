"""Local Laplacian smoothing of interior particles in plastic zones (Box 1, current mesh step 1).

Tetrahedra or the triangles of a 2D body (areas in place of volumes; z stays 0).
"""

from __future__ import annotations

import numpy as np

from .quality import cell_edges, unique_rows, volumes

__all__ = ["laplacian_smoothing"]


def laplacian_smoothing(x: np.ndarray, cells: np.ndarray, movable: np.ndarray, *, relaxation: float = 0.5,
                        iterations: int = 2) -> np.ndarray:
    """New positions: movable particles move ``relaxation`` of the way to their neighbours' mean.

    A move that would invert or flatten an adjacent element (volume below 10 % of its value) is
    undone for every particle of that element, so the tessellation stays valid and no element
    loses more than 90 % of its volume.
    """
    e = unique_rows(np.sort(cells[:, cell_edges(cells)].reshape(-1, 2), axis=1))
    count = np.bincount(e.ravel(), minlength=len(x)).astype(float)
    y = x.copy()
    v0 = volumes(x, cells)
    for _ in range(iterations):
        s = np.zeros_like(y)
        np.add.at(s, e[:, 0], y[e[:, 1]])
        np.add.at(s, e[:, 1], y[e[:, 0]])
        mean = s / np.maximum(count, 1.0)[:, None]
        trial = np.where(movable[:, None], y + relaxation * (mean - y), y)
        bad = volumes(trial, cells) < 0.1 * v0
        undo = np.zeros(len(x), dtype=bool)
        undo[cells[bad].ravel()] = True
        trial[undo] = y[undo]
        y = trial
    return y
