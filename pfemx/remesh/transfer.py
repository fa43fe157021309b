"""Information transfer between tessellations (Box 1 steps 3 and "update the internal variables").

Nodal values reach new particles through the old elements' shape functions (barycentric
interpolation in the old tetrahedron containing the particle); particles that existed before
keep their values exactly. Gauss-point history goes to each new element from the closest old
element (seed: "the local information of finite element in the new mesh is given by the
closest finite element of the reference mesh"), so an unchanged mesh carries it exactly.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["barycentric", "closest_cells", "interpolate_nodal", "locate"]


def barycentric(x: np.ndarray, cells: np.ndarray, which: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Barycentric coordinates (n, 4) of ``points`` in tetrahedra ``cells[which]``."""
    p = x[cells[which]]
    T = np.stack([p[:, 1] - p[:, 0], p[:, 2] - p[:, 0], p[:, 3] - p[:, 0]], axis=2)
    lam = np.linalg.solve(T, (points - p[:, 0])[..., None])[..., 0]
    return np.column_stack([1.0 - lam.sum(axis=1), lam])


def locate(x: np.ndarray, cells: np.ndarray, points: np.ndarray, k: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """Containing old tetrahedron and barycentric coordinates of each point.

    Candidates are the ``k`` tetrahedra with the nearest centroids; a point outside all of them
    (a particle just outside a concave boundary) takes the candidate where it is least outside,
    with its coordinates clipped to the element: the value is then that of the nearest face.
    """
    p = x[cells]
    centroids = p.mean(axis=1)
    tree = cKDTree(centroids)
    # the inverse map of every old element once, then cheap vectorized passes over candidates
    T = np.stack([p[:, 1] - p[:, 0], p[:, 2] - p[:, 0], p[:, 3] - p[:, 0]], axis=2)
    try:
        Tinv = np.linalg.inv(T)
    except np.linalg.LinAlgError:  # a flat old element: its pseudo-inverse still ranks candidates
        Tinv = np.linalg.pinv(T)
    best_cell = np.zeros(len(points), dtype=np.int64)
    best_lam = np.zeros((len(points), 4))
    best_score = np.full(len(points), -np.inf)
    todo = np.arange(len(points))
    # k nearest centroids first; the few points not inside any of them (elongated elements)
    # search again with 4x and 16x more candidates
    for kk in (k, 4 * k, 16 * k):
        kk = min(kk, len(cells))
        _, cand = tree.query(points[todo], k=kk)
        cand = cand.reshape(len(todo), kk)
        for j in range(kk):
            c = cand[:, j]
            lam3 = np.einsum("nij,nj->ni", Tinv[c], points[todo] - p[c, 0])
            lam = np.column_stack([1.0 - lam3.sum(axis=1), lam3])
            score = lam.min(axis=1)
            better = score > best_score[todo] + 1e-14
            idx = todo[better]
            best_cell[idx], best_lam[idx], best_score[idx] = c[better], lam[better], score[better]
        todo = todo[best_score[todo] < -1e-10]
        if len(todo) == 0 or kk == len(cells):
            break
    outside = best_score < -1e-10
    if np.any(outside):
        lam = np.clip(best_lam[outside], 0.0, None)
        best_lam[outside] = lam / lam.sum(axis=1, keepdims=True)
    return best_cell, best_lam


def interpolate_nodal(old_x, old_cells, values: dict[str, np.ndarray], points) -> dict[str, np.ndarray]:
    """Every nodal field of the old cloud at ``points`` by the old shape functions."""
    cell, lam = locate(old_x, old_cells, points)
    nodes = old_cells[cell]
    return {name: np.einsum("nk,nk...->n...", lam, v[nodes]) for name, v in values.items()}


def closest_cells(old_x, old_cells, new_x, new_cells) -> np.ndarray:
    """For each new tetrahedron, the closest old one: the old element that contains its centroid
    (distance zero — for the children of a split element, their parent), or, for a centroid just
    outside the old mesh (concave boundary), the element it is least outside of."""
    cell, _ = locate(old_x, old_cells, new_x[new_cells].mean(axis=1))
    return cell
