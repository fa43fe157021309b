"""α-shape of a particle cloud (seed §2.1 step 2: boundary definition when nodes separate or re-enter).

The unconstrained Delaunay tessellation of the particles fills their convex hull; the α-shape
keeps only the tetrahedra whose circumradius is small compared with the particle spacing,

    R_e < α h_e,

so a tet bridging a gap, a concavity or a detached particle (R_e of the order of the gap) is
dropped, and the kept tets define the domain and its boundary faces. Particles left in no kept
tet are the "free particles" of PFEM (they fly on ballistically until they re-enter a domain).
With h the particle spacing, a regular grid gives R_e = (√3/2) h ≈ 0.87 h, so α ≈ 1.2 … 1.5
recovers a block and rejects bridges wider than ~2 α h.

In 2D (``vertices=3``: a body in z = 0) the elements are the triangles of Qhull's Delaunay
of the xy-positions and R_e their circumradii; the spacing h is the mean distance to the
*four* nearest particles (:data:`SPACING_NEIGHBOURS`), which keeps its meaning "the grid step"
on a square grid (six neighbours would take in two diagonals, 1.14 h), where R_e = h/√2 ≈ 0.71 h.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from .delaunay import RemeshError, _gmsh_tetrahedralize, delaunay_triangles
from .quality import boundary_faces, cell_edges, cell_faces, non_manifold_edges, surface_pinches, unique_rows, volumes

__all__ = ["SPACING_NEIGHBOURS", "AlphaShape", "alpha_shape", "alpha_tessellation", "circumradius",
           "clipped_tessellation", "components", "nearest_spacing", "neighbour_spacing"]

#: the number k of nearest particles whose mean distance is the spacing h, by vertices per cell:
#: the neighbours of a particle of a cubic grid (6) or of a square grid (4) at the grid step
SPACING_NEIGHBOURS = {4: 6, 3: 4}


class AlphaShape(NamedTuple):
    """Result of :func:`alpha_shape`.

    ``tets`` (c, 4) kept tetrahedra, positively oriented; ``faces`` (m, 3) their boundary
    triangles, outward oriented; ``free`` (n,) True for particles in no kept tetrahedron. (2D:
    counter-clockwise triangles (c, 3) and their boundary edges (m, 2).)
    """

    tets: np.ndarray
    faces: np.ndarray
    free: np.ndarray


def circumradius(x: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """Circumradius R_e (c,) [mm] of each tetrahedron; ``inf`` for a flat one.

    With a, b, c the edge vectors from the first vertex, the circumcentre offset is
    (|a|² (b×c) + |b|² (c×a) + |c|² (a×b)) / (2 a·(b×c)), and R_e is its length. For
    triangles (c, 3) R_e = |a||b||c| / (4 A) with the side lengths and the area in the xy-plane.
    """
    if tets.shape[1] == 3:
        p = x[tets][:, :, :2]
        L = np.linalg.norm(p[:, [1, 2, 0]] - p, axis=2).prod(axis=1)
        A = np.abs(volumes(x, tets))
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(A > 0.0, L / (4.0 * A), np.inf)
    p = x[tets]
    a, b, c = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0], p[:, 3] - p[:, 0]
    bc = np.cross(b, c)
    det = np.einsum("ij,ij->i", a, bc)
    num = (np.einsum("ij,ij->i", a, a)[:, None] * bc + np.einsum("ij,ij->i", b, b)[:, None] * np.cross(c, a)
           + np.einsum("ij,ij->i", c, c)[:, None] * np.cross(a, b))
    with np.errstate(divide="ignore", invalid="ignore"):
        R = np.linalg.norm(num, axis=1) / np.abs(2.0 * det)
    return np.where(det != 0.0, R, np.inf)


def nearest_spacing(x: np.ndarray) -> np.ndarray:
    """(n,) distance of each particle to its nearest neighbour [mm] (the local spacing h)."""
    d, _ = cKDTree(x).query(x, k=2)
    return d[:, 1]


def neighbour_spacing(x: np.ndarray, k: int = 6) -> np.ndarray:
    """(n,) mean distance of each particle to its ``k`` nearest neighbours [mm]: the local
    spacing h of a cloud (on a cubic grid: the grid step)."""
    k = min(k, len(x) - 1)
    d, _ = cKDTree(x).query(x, k=k + 1)
    return d[:, 1:].mean(axis=1)


def alpha_shape(x: np.ndarray, alpha: float, h: float | np.ndarray | None = None, *,
                flat_tol: float = 1e-10, vertices: int = 4) -> AlphaShape:
    """Domain of the cloud ``x`` (n, 3) by the α-shape criterion R_e < α h_e.

    Args:
        x: particle positions [mm].
        alpha: the α of the criterion (dimensionless; ≈ 1.2 … 1.5 for a well spaced cloud).
        h: particle spacing [mm]: a scalar (global), or (n,) per particle (local; h_e is then
            the mean over the four vertices of the tet). Default: the mean nearest-neighbour
            distance of the cloud.
        flat_tol: tets with |V| ≤ flat_tol · h_e³ count as flat (zero volume) and are dropped.
        vertices: 4 — tetrahedra; 3 — triangles of a 2D body (z ignored; |A| ≤ flat_tol · h_e² flat).

    The Delaunay tessellation is gmsh's HXT (exact predicates, unlike Qhull's triangulated
    output). On cospherical points — the corners of every cell of a rectangular lattice — it
    still returns flat tets; they are dropped, which can crack the domain inside: jitter a
    lattice first (as the 3D cut does).
    """
    x = np.ascontiguousarray(x, dtype=float)
    n = len(x)
    if n < vertices:
        return AlphaShape(np.empty((0, vertices), np.int64), np.empty((0, vertices - 1), np.int64), np.ones(n, bool))
    if vertices == 3:
        tets = delaunay_triangles(x)[0]
    else:
        tets, steiner = _gmsh_tetrahedralize(x, np.empty((0, 3), dtype=np.int64))
        if len(steiner):  # an unconstrained Delaunay never needs them: the point set is broken
            raise RemeshError(f"unconstrained Delaunay added {len(steiner)} Steiner points")
    if h is None:
        h = float(nearest_spacing(x).mean())
    h_e = np.mean(np.asarray(h, dtype=float)[tets], axis=1) if np.ndim(h) else np.full(len(tets), float(h))
    v = volumes(x, tets)
    if vertices == 4:
        swap = v < 0
        tets[swap] = tets[swap][:, [0, 2, 1, 3]]
    keep = (np.abs(v) > flat_tol * h_e ** (vertices - 1)) & (circumradius(x, tets) < alpha * h_e)
    tets = tets[keep]
    free = np.ones(n, dtype=bool)
    free[tets.ravel()] = False
    return AlphaShape(tets, boundary_faces(tets), free)


def _delaunay(x: np.ndarray, h: np.ndarray, vertices: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Positively oriented, non-flat tets of the unconstrained Delaunay of ``x`` and their R_e / h_e;
    with ``vertices`` 3 the counter-clockwise, non-flat triangles of the 2D Delaunay (z ignored)."""
    if vertices == 3:
        tris = delaunay_triangles(x)[0]
        h_e = np.asarray(h, dtype=float)[tris].mean(axis=1)
        proper = np.abs(volumes(x, tris)) > 1e-10 * h_e**2
        tris, h_e = tris[proper], h_e[proper]
        return tris, circumradius(x, tris) / h_e
    tets, steiner = _gmsh_tetrahedralize(x, np.empty((0, 3), dtype=np.int64))
    if len(steiner):  # an unconstrained Delaunay never needs them: the point set is broken
        raise RemeshError(f"unconstrained Delaunay added {len(steiner)} Steiner points")
    v = volumes(x, tets)
    swap = v < 0
    tets[swap] = tets[swap][:, [0, 2, 1, 3]]
    h_e = np.asarray(h, dtype=float)[tets].mean(axis=1)
    proper = np.abs(v) > 1e-10 * h_e**3
    tets, h_e = tets[proper], h_e[proper]
    return tets, circumradius(x, tets) / h_e


def _take_free_particles(n: int, tets: np.ndarray, ratio: np.ndarray, keep: np.ndarray, rounds: int) -> np.ndarray:
    """``keep`` with, round by round, each particle in no kept tet given back its incident
    Delaunay tet of smallest R_e / h_e — the one the criterion was closest to keeping."""
    keep = keep.copy()
    for _ in range(rounds):
        used = np.zeros(n, dtype=bool)
        used[tets[keep].ravel()] = True
        if used.all():
            break
        cand = np.flatnonzero(~keep & (~used[tets]).any(axis=1))
        owner = tets[cand]
        best = np.full(n, -1, dtype=np.int64)
        best_ratio = np.full(n, np.inf)
        for j in range(tets.shape[1]):  # one vectorized pass over the candidates per vertex
            p = owner[:, j]
            better = (~used[p]) & (ratio[cand] < best_ratio[p])
            order = np.argsort(-ratio[cand][better])  # smaller ratios written last win
            best[p[better][order]] = cand[better][order]
            best_ratio[p[better][order]] = ratio[cand][better][order]
        keep[best[best >= 0]] = True
    used = np.zeros(n, dtype=bool)
    used[tets[keep].ravel()] = True
    if not used.all():
        raise RemeshError(f"{int((~used).sum())} particles are in no tetrahedron of the domain")
    return keep


def alpha_tessellation(x: np.ndarray, alpha: float, h: np.ndarray, rounds: int = 4, vertices: int = 4) -> np.ndarray:
    """Tetrahedra of the α-shape of ``x`` with every particle kept in the domain (PFEM remeshing
    where the boundary may change: separation, folding, contact).

    A particle the α-criterion leaves free (a detached particle of a chip, or one in a stretched
    zone) would be lost to a finite-element mesh; it takes back, round by round, the incident
    Delaunay tetrahedron of smallest R_e / h_e — the one the criterion was closest to keeping.

    Args:
        x: particle positions (n, 3) [mm].
        alpha: the α of the criterion: a Delaunay tetrahedron is kept when R_e < α h_e.
        h: (n,) local particle spacing [mm]; h_e of a tetrahedron is the mean over its vertices.
        rounds: at most this many rounds in which a free particle takes back a tetrahedron.
        vertices: 4 — tetrahedra; 3 — counter-clockwise triangles of a 2D body (z ignored).
    """
    x = np.ascontiguousarray(x, dtype=float)
    tets, ratio = _delaunay(x, h, vertices)
    return tets[_take_free_particles(len(x), tets, ratio, ratio < alpha, rounds)]


def _edge_keys(tets: np.ndarray, n: int) -> np.ndarray:
    """(c, 6) integer key a·n + b (a < b) of each tet's six edges (a triangle's three)."""
    e = np.sort(tets[:, cell_edges(tets)], axis=2)
    return e[..., 0] * n + e[..., 1]


def clipped_tessellation(x: np.ndarray, old_x: np.ndarray, old_cells: np.ndarray, rounds: int = 4,
                         cavity_cells: int = 50) -> np.ndarray:
    """Unconstrained Delaunay tetrahedra of ``x`` whose centroid lies in the old mesh
    (``old_x``, ``old_cells``): the domain stays the old one wherever the Delaunay can follow it.

    The regeneration's fallback when the boundary surface cannot be recovered (a rim folded
    onto a wall leaves slivers between two sheets of the surface): unlike the α-shape it opens
    no hole where the spacing changes fast (a refined zone next to a coarse one, where R_e / h_e
    of the grading tets exceeds any α), and unlike the constrained tessellation it may move the
    surface, by at most the old surface's departure from Delaunay. The result is made a closed
    2-manifold, so the next constrained regeneration can recover it (HXT segfaults otherwise):
    - an enclosed cavity of at most ``cavity_cells`` Delaunay tets (a bubble an earlier α-shape
      opened: a solid does not grow voids by itself) is filled;
    - where two sheets touch along an edge or at a vertex, the Delaunay tets around it are added.
    On an exact rectangular lattice (cospherical points: flat Delaunay tets, dropped) the domain
    cracks and this raises a RemeshError; a regeneration meets deformed clouds, not lattices.
    With triangles as ``old_cells`` (a 2D body) the same on the 2D Delaunay: the cavities are
    edge-connected groups of triangles, and only pinches (a boundary vertex on four or more
    boundary edges) need closing.
    """
    from .transfer import barycentric, locate

    x = np.ascontiguousarray(x, dtype=float)
    nv = old_cells.shape[1]
    tets, ratio = _delaunay(x, neighbour_spacing(x, SPACING_NEIGHBOURS[nv]), nv)
    centroid = x[tets].mean(axis=1)
    cell, _ = locate(old_x, old_cells, centroid)
    keep = barycentric(old_x, old_cells, cell, centroid).min(axis=1) > -1e-9
    keep = _take_free_particles(len(x), tets, ratio, keep, rounds)
    # cavities: face-connected groups of dropped tets that never reach the convex hull
    gap = np.flatnonzero(~keep)
    if len(gap):
        label = _face_components(tets[gap])
        gap_faces = np.sort(tets[gap][:, cell_faces(tets)].reshape(-1, nv - 1), axis=1)
        hull_faces = np.sort(boundary_faces(tets), axis=1)
        _, inv = unique_rows(np.vstack([gap_faces, hull_faces]), return_inverse=True)
        inv = inv.ravel()
        hull = np.isin(inv[:len(gap_faces)], inv[len(gap_faces):]).reshape(-1, nv).any(axis=1)
        open_ = np.zeros(label.max() + 1, dtype=bool)
        open_[label[hull]] = True
        size = np.bincount(label)
        keep[gap[~open_[label] & (size[label] <= cavity_cells)]] = True
    keys = _edge_keys(tets, len(x))
    for _ in range(rounds):
        faces = boundary_faces(tets[keep])
        bad = non_manifold_edges(faces)
        pinch = surface_pinches(faces) if len(bad) == 0 else np.empty(0, np.int64)
        if len(bad) == 0 and len(pinch) == 0:
            return tets[keep]
        keep |= np.isin(keys, bad[:, 0] * len(x) + bad[:, 1]).any(axis=1)
        keep |= np.isin(tets, pinch).any(axis=1)
    faces = boundary_faces(tets[keep])
    bad = non_manifold_edges(faces)
    if len(bad):
        raise RemeshError(f"clipped Delaunay: {len(bad)} boundary edges are not shared by exactly two faces "
                          f"(one at {np.array2string(x[bad[0]].mean(axis=0), precision=4)} mm)")
    pinch = surface_pinches(faces)
    if len(pinch):
        raise RemeshError(f"clipped Delaunay: two sheets of the surface touch at {len(pinch)} vertices "
                          f"(one at {np.array2string(x[pinch[0]], precision=4)} mm)")
    return tets[keep]


def _face_components(tets: np.ndarray) -> np.ndarray:
    """(c,) label of each tet's face-connected group (a triangle's edge-connected group)."""
    nv = tets.shape[1]
    f = np.sort(tets[:, cell_faces(tets)].reshape(-1, nv - 1), axis=1)
    _, inv = unique_rows(f, return_inverse=True)
    inv = inv.ravel()
    tet_of = np.repeat(np.arange(len(tets)), nv)
    order = np.argsort(inv, kind="stable")
    fi, ti = inv[order], tet_of[order]
    pair = np.flatnonzero(fi[1:] == fi[:-1])  # a face shared by two tets links them
    g = coo_matrix((np.ones(len(pair)), (ti[pair], ti[pair + 1])), shape=(len(tets), len(tets)))
    return connected_components(g, directed=False)[1]


def components(n: int, tets: np.ndarray) -> np.ndarray:
    """(n,) label of the body each particle belongs to; −1 for free particles.

    A body is a set of tets connected through shared faces (triangles: through shared edges). A
    particle where two bodies touch only at a vertex or an edge gets one of their labels.
    """
    label = np.full(n, -1, dtype=np.int64)
    if len(tets) == 0:
        return label
    label[tets.ravel()] = np.repeat(_face_components(tets), tets.shape[1])
    return label
