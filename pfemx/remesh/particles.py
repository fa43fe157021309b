"""Adding and removing particles (Box 1 steps 1 and 2), on arrays."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .quality import EDGES, boundary_faces

__all__ = ["boundary_particles", "edge_lengths", "insertion_points", "local_size", "too_close"]


def boundary_particles(n: int, cells: np.ndarray) -> np.ndarray:
    """(n,) True for particles on the boundary surface."""
    on = np.zeros(n, dtype=bool)
    on[boundary_faces(cells).ravel()] = True
    return on


def edge_lengths(x: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """(c, 6) edge lengths of each tetrahedron [mm]."""
    p = x[cells]
    return np.linalg.norm(p[:, EDGES[:, 1]] - p[:, EDGES[:, 0]], axis=2)


def local_size(x: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """(n,) mean length of the edges around each particle [mm]."""
    e = np.sort(cells[:, EDGES].reshape(-1, 2), axis=1)
    e = np.unique(e, axis=0)
    L = np.linalg.norm(x[e[:, 1]] - x[e[:, 0]], axis=1)
    total = np.bincount(e.ravel(), weights=np.repeat(L, 2), minlength=len(x))
    count = np.bincount(e.ravel(), minlength=len(x))
    return total / np.maximum(count, 1)


def insertion_points(x: np.ndarray, cells: np.ndarray, flagged: np.ndarray,
                     on_boundary: np.ndarray) -> np.ndarray:
    """Midpoints of the longest edge of each flagged tetrahedron, deduplicated (m, 3).

    Only interior edges (not both ends on the boundary) are split here, so the boundary
    surface — and its triangulation, the constraint of the next tessellation — is unchanged.
    """
    if not np.any(flagged):
        return np.empty((0, 3))
    c = cells[flagged]
    L = edge_lengths(x, c)
    longest = EDGES[np.argmax(L, axis=1)]
    a = c[np.arange(len(c)), longest[:, 0]]
    b = c[np.arange(len(c)), longest[:, 1]]
    interior = ~(on_boundary[a] & on_boundary[b])
    e = np.unique(np.sort(np.column_stack([a[interior], b[interior]]), axis=1), axis=0)
    return 0.5 * (x[e[:, 0]] + x[e[:, 1]])


def too_close(x: np.ndarray, h: np.ndarray, fraction: float, keep: np.ndarray) -> np.ndarray:
    """(n,) True for particles to remove: closer than ``fraction``·h to another particle.

    Of each close pair the particle that may go (not in ``keep``) with the larger index goes, so
    a pair never loses both; a chain of close particles may lose more than strictly needed.
    """
    tree = cKDTree(x)
    pairs = tree.query_pairs(r=fraction * float(h.max()), output_type="ndarray")
    if len(pairs) == 0:
        return np.zeros(len(x), dtype=bool)
    d = np.linalg.norm(x[pairs[:, 0]] - x[pairs[:, 1]], axis=1)
    limit = fraction * np.minimum(h[pairs[:, 0]], h[pairs[:, 1]])
    pairs = pairs[d < limit]
    i, j = np.minimum(pairs[:, 0], pairs[:, 1]), np.maximum(pairs[:, 0], pairs[:, 1])
    # remove j unless it must be kept; then remove i unless it must be kept
    drop_j = ~keep[j]
    drop_i = keep[j] & ~keep[i]
    out = np.zeros(len(x), dtype=bool)
    out[j[drop_j]] = True
    out[i[drop_i]] = True
    return out
