"""Adding and removing particles (Box 1 steps 1 and 2), on arrays."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .quality import EDGES, boundary_faces, unique_rows

__all__ = ["boundary_particles", "circumcenters", "edge_lengths", "insertion_points", "local_size",
           "sliver_repair_points", "too_close"]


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
    e = unique_rows(e)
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
    e = unique_rows(np.sort(np.column_stack([a[interior], b[interior]]), axis=1))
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


def circumcenters(x: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """(c, 3) centres of the circumscribed spheres [mm] (inf-safe for flat elements)."""
    p = x[cells]
    a, b, c = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0], p[:, 3] - p[:, 0]
    num = (np.einsum("ij,ij->i", a, a)[:, None] * np.cross(b, c) + np.einsum("ij,ij->i", b, b)[:, None]
           * np.cross(c, a) + np.einsum("ij,ij->i", c, c)[:, None] * np.cross(a, b))
    det = 2.0 * np.einsum("ij,ij->i", a, np.cross(b, c))
    safe = np.where(np.abs(det) > 0, det, 1e-300)
    return p[:, 0] + num / safe[:, None]


def sliver_repair_points(x: np.ndarray, cells: np.ndarray, bad: np.ndarray, spacing: float = 0.3) -> np.ndarray:
    """New particles that break slivers no particle removal can repair (all four on the boundary).

    A Delaunay tessellation keeps a sliver only while its circumsphere is empty; a particle at the
    circumcentre — or, when that falls outside the body, at the mean centroid of the sliver's
    neighbours, which lies inside — destroys it (Delaunay refinement). Candidates closer than
    ``spacing`` × the sliver's mean edge to an existing particle are dropped.
    """
    if not np.any(bad):
        return np.empty((0, 3))
    from .quality import FACES
    from .transfer import locate

    which = np.flatnonzero(bad)
    cc = circumcenters(x, cells[which])
    finite = np.all(np.isfinite(cc), axis=1)
    _, lam = locate(x, cells, np.where(finite[:, None], cc, x[cells[which]].mean(axis=1)))
    inside = finite & (lam.min(axis=1) > 1e-9) & np.all(np.isfinite(lam), axis=1)
    # fallback: mean centroid of the elements sharing a face with the sliver
    f = np.sort(cells[:, FACES].reshape(-1, 3), axis=1)
    _, inv = unique_rows(f, return_inverse=True)
    inv = inv.reshape(-1, 4)
    owner = np.repeat(np.arange(len(cells)), 4)
    order = np.argsort(inv.ravel(), kind="stable")
    sorted_faces, sorted_owner = inv.ravel()[order], owner[order]
    centroids = x[cells].mean(axis=1)
    neigh_mean = np.empty((len(which), 3))
    for k, c in enumerate(which):  # only the few slivers left after removal: not a hot loop
        lo = np.searchsorted(sorted_faces, inv[c], side="left")
        hi = np.searchsorted(sorted_faces, inv[c], side="right")
        nb = np.concatenate([sorted_owner[a:b] for a, b in zip(lo, hi)])
        nb = nb[nb != c]
        neigh_mean[k] = centroids[np.concatenate([[c], nb])].mean(axis=0)
    pts = np.where(inside[:, None], cc, neigh_mean)
    h = edge_lengths(x, cells[which]).mean(axis=1)
    d, _ = cKDTree(x).query(pts)
    keep = d > spacing * h
    pts = pts[keep]
    if len(pts) > 1:  # two slivers sharing a circumcentre get one particle
        tree = cKDTree(pts)
        pairs = tree.query_pairs(r=spacing * float(h[keep].min()), output_type="ndarray")
        drop = np.zeros(len(pts), dtype=bool)
        drop[np.maximum(pairs[:, 0], pairs[:, 1])] = True
        pts = pts[~drop]
    return pts
