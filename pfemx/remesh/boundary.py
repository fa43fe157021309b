"""Boundary refinement that keeps a curved surface curved (seed §2.5 "boundary improvement", Box 1 step 1).

A boundary edge (a, b) is split at the midpoint of the cubic Hermite curve p(s) between its
ends, p(0) = a, p(1) = b, whose end tangents T_a, T_b lie in the tangent planes of the surface
at a and b (the chord d = b − a projected on each plane, rescaled to the chord length |d|):

    p(½) = (a + b)/2 + (T_a − T_b)/8.

On a sphere of radius R and an edge subtending 2u this lands at R (1 − u⁴/8) from the centre,
against R (1 − u²/2) for the plain midpoint: the refined surface stays on the sphere to fourth
order in the edge length. The tangent planes come from vertex normals with Max's weights
(exact on a sphere; the area weights' O(h) error on an irregular triangulation would cost the
Hermite midpoint more than the curvature does, see :func:`corner_normals`).

Sharp feature edges (dihedral angle between the two adjacent faces above ``feature_angle``)
and the faces around them need care so that planar faces stay planar: the normal at a vertex
is taken per *sector* — the faces around the vertex that are reached from each other without
crossing a sharp edge — so a vertex on the ridge between a plane and a cylinder has the exact
plane normal on the plane side and the cylinder's on the other. A sharp edge itself is split at
its plain midpoint (kept straight), or, with ``curve_ridges``, on the Hermite curve whose end
tangents are those of the ridge polyline (a circular rim stays circular and in its planar face,
a straight ridge stays straight).

The re-triangulation bisects each split edge's triangles (p, q, r) → (p, m, r), (m, q, r),
which keeps the orientation; a triangle with several split edges is bisected in successive
rounds, longest edge first (each round splits a set of edges no two of which share a face).
Lawson flips then make the smooth part of the surface Delaunay again (:func:`delaunay_flips`),
which the constrained tetrahedralization needs to recover it without flat tets.

In 2D (a body in z = 0) the boundary is a closed polyline, its "faces" the boundary edges
(m, 2), each with the body on its left (:func:`refine_polyline`): a long edge (a, b) gets the
same Hermite midpoint (a + b)/2 + |d| (τ_a − τ_b)/8, the unit tangents τ those of the circle
through each end and its two polyline neighbours, ∝ |w|² u + |u|² w (u, w the edge vectors
into and out of the vertex: exact on circles and lines), oriented along a → b. At a corner
(the polyline turns by more than ``feature_angle``, or the vertex is not on exactly two boundary
edges) the other end's tangent is mirrored in the chord (the same circle), with two such ends
the straight midpoint; at a vertex on a symmetry line n·x = c the tangent is ±n (the mirrored
boundary continues smoothly across the line only if it crosses it at right angles). The split
edge is replaced by its two halves, in its orientation; there is nothing to flip.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

__all__ = ["BoundaryRefinement", "SurfaceEdges", "bisect", "corner_normals", "delaunay_flips", "face_normals",
           "hermite_midpoints", "long_edges", "polyline_midpoints", "refine_polyline", "refine_surface", "sharp_edges",
           "surface_edges"]

#: local edge k of a triangle joins its vertices k and k+1 (mod 3)
_LOCAL_EDGES = np.array([[0, 1], [1, 2], [2, 0]])


class SurfaceEdges(NamedTuple):
    """Edge topology of a triangulated surface (m faces, e edges).

    ``edges`` (e, 2) sorted vertex pairs; ``face_edge`` (m, 3) edge of each local edge k of each
    face; ``faces_of`` (e, 2) the two faces of each edge (−1 past the first for a border edge;
    a non-manifold edge lists two of its faces and has ``count`` > 2); ``count`` (e,) faces per
    edge; ``corners`` (e, 2, 2) corner index 3·face + local vertex of the edge's [low, high]
    vertex in each of its two faces.
    """

    edges: np.ndarray
    face_edge: np.ndarray
    faces_of: np.ndarray
    count: np.ndarray
    corners: np.ndarray


class BoundaryRefinement(NamedTuple):
    """Result of :func:`refine_surface`.

    ``points`` (k, 3) the new boundary particles [mm], numbered n … n + k − 1 after the old
    ones; ``edges`` (k, 2) the edge (a, b) each was inserted on (for interpolation: a particle
    value at the new point is (v_a + v_b)/2, the old shape functions at the edge midpoint);
    ``faces`` the re-triangulated surface (orientation kept).
    """

    points: np.ndarray
    edges: np.ndarray
    faces: np.ndarray


def _keys(pairs: np.ndarray, base: int) -> np.ndarray:
    """Scalar key lo·base + hi of each vertex pair, independent of the pair's order."""
    return np.min(pairs, axis=-1) * np.int64(base) + np.max(pairs, axis=-1)


def surface_edges(faces: np.ndarray) -> SurfaceEdges:
    """Edges of the surface ``faces`` (m, 3) with their faces and corners."""
    faces = np.asarray(faces, dtype=np.int64)
    m = len(faces)
    half = faces[:, _LOCAL_EDGES]  # (m, 3, 2) half-edges, in face orientation
    lo, hi = half.min(axis=2), half.max(axis=2)
    base = np.int64(faces.max(initial=0) + 1)
    # scalar keys: np.unique over rows (axis=0) sorts void views, ~10× slower
    keys, inv, count = np.unique(lo.ravel() * base + hi.ravel(), return_inverse=True, return_counts=True)
    edges = np.column_stack([keys // base, keys % base])
    inv = inv.ravel()
    # corners (3 f + local vertex) of the low and the high vertex of each half-edge
    f = np.repeat(np.arange(m), 3)
    k = np.tile(np.arange(3), m)
    start_is_lo = half[:, :, 0].ravel() == lo.ravel()
    c_start, c_end = 3 * f + k, 3 * f + (k + 1) % 3
    c_lo = np.where(start_is_lo, c_start, c_end)
    c_hi = np.where(start_is_lo, c_end, c_start)
    order = np.argsort(inv, kind="stable")
    first = np.searchsorted(inv[order], np.arange(len(edges)))
    second = np.where(count >= 2, first + 1, first)
    h1, h2 = order[first], order[np.minimum(second, len(order) - 1)]
    faces_of = np.column_stack([f[h1], np.where(count >= 2, f[h2], -1)])
    corners = np.stack([np.column_stack([c_lo[h1], c_hi[h1]]), np.column_stack([c_lo[h2], c_hi[h2]])], axis=1)
    return SurfaceEdges(edges, inv.reshape(m, 3), faces_of, count, corners)


def face_normals(x: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(m, 3) area-weighted face normals (b − a) × (c − a) = 2 A n̂ [mm²]."""
    p = x[faces]
    return np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-300)


def sharp_edges(x: np.ndarray, faces: np.ndarray, feature_angle: float = 30.0,
                topo: SurfaceEdges | None = None) -> np.ndarray:
    """(e,) True for feature edges: angle between the two face normals > ``feature_angle`` [deg].

    Border and non-manifold edges (not exactly two faces) count as sharp too: no smooth surface
    continues across them.
    """
    topo = surface_edges(faces) if topo is None else topo
    n = _unit(face_normals(x, faces))
    two = topo.count == 2
    cos = np.einsum("ij,ij->i", n[topo.faces_of[:, 0]], n[np.where(two, topo.faces_of[:, 1], 0)])
    return ~two | (cos < np.cos(np.radians(feature_angle)))


def corner_normals(x: np.ndarray, faces: np.ndarray, sharp: np.ndarray, topo: SurfaceEdges | None = None,
                   weights: str = "max", symmetry_planes=(), feature_angle: float = 30.0
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Unit normal (m, 3, 3) and sector label (m, 3) at each corner (face, local vertex).

    The normal is a weighted sum of the face normals over the corner's sector, the faces around
    the vertex linked across non-sharp edges. ``weights="area"``: Σ (e₁ × e₂) = Σ 2 A_f n̂_f;
    ``"max"`` (default): Σ (e₁ × e₂)/(|e₁|²|e₂|²) with e₁, e₂ the face's edges at the vertex
    (N. Max, J. Graphics Tools 4(2), 1999), exact for a closed ring of vertices on a sphere,
    where the area weights err by O(h) on an irregular triangulation (~6° on a gmsh sphere at
    h = 0.3 R, which puts the Hermite midpoint ~3 % of h off the sphere). Coplanar faces give the
    plane normal to round-off with either, whatever lies beyond the ridge.

    At a ridge vertex the sector is one-sided and its normal leans into the sector by ~h/2R
    rad (h spacing, R radius of curvature across the ridge). Where the ridge is a symmetry plane
    n·x = c of the model (``symmetry_planes``: sequence of (n, c), e.g. the quarter-model
    planes of a Taylor bar), the surface continues as its mirror image, so the mirrored faces
    are added: N ← N + mirror(N) ∝ N − (N·n) n, at every vertex on the plane whose sector is not
    the planar face itself (|N̂·n| < cos ``feature_angle``, the caller's crease angle).
    """
    topo = surface_edges(faces) if topo is None else topo
    m = len(faces)
    smooth = ~sharp
    c = topo.corners[smooth]  # (s, 2 faces, [lo, hi])
    a = np.concatenate([c[:, 0, 0], c[:, 0, 1]])
    b = np.concatenate([c[:, 1, 0], c[:, 1, 1]])
    g = coo_matrix((np.ones(len(a)), (a, b)), shape=(3 * m, 3 * m))
    n_sec, label = connected_components(g, directed=False)
    N = np.repeat(face_normals(x, faces), 3, axis=0)  # (e₁ × e₂) at every corner of the face
    if weights == "max":  # Max (1999): divide by |e₁|²|e₂|², exact when the ring lies on a sphere
        p = x[faces]
        sq = np.einsum("fkj,fkj->fk", p[:, [1, 2, 0]] - p, p[:, [1, 2, 0]] - p)  # |edge k|², edge k = (k, k+1)
        # the corner at vertex k is between edges k and k−1
        N = N / np.maximum(sq * sq[:, [2, 0, 1]], 1e-300).reshape(-1, 1)
    elif weights != "area":
        raise ValueError(f"unknown normal weights {weights!r}")
    sums = np.stack([np.bincount(label, weights=N[:, j], minlength=n_sec) for j in range(3)], axis=1)
    normal = _unit(sums[label])
    if len(symmetry_planes):
        vert = faces.ravel()
        tol = 1e-9 * float(np.ptp(x, axis=0).max(initial=1.0))
        for n_k, c_k in symmetry_planes:
            n_k = _unit(np.asarray(n_k, dtype=float))
            on = np.abs(x[vert] @ n_k - c_k) <= tol
            dot = normal @ n_k
            mirror = on & (np.abs(dot) < np.cos(np.radians(feature_angle)))
            normal[mirror] = _unit(normal[mirror] - dot[mirror, None] * n_k)
    return normal.reshape(m, 3, 3), label.reshape(m, 3)


def _tangent(d: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Unit direction of the chord d projected on the plane ⊥ n (the chord's if that vanishes)."""
    t = d - np.einsum("ij,ij->i", d, n)[:, None] * n
    L = np.linalg.norm(t, axis=1)
    ok = L > 1e-9 * np.linalg.norm(d, axis=1)
    return np.where(ok[:, None], t / np.where(ok, L, 1.0)[:, None], _unit(d))


def hermite_midpoints(x: np.ndarray, faces: np.ndarray, split: np.ndarray, *, feature_angle: float = 30.0,
                      curve_ridges: bool = False, weights: str = "max", symmetry_planes=(),
                      topo: SurfaceEdges | None = None) -> np.ndarray:
    """Hermite-corrected midpoints (k, 3) [mm] of the surface edges ``split`` (k, 2).

    Smooth edge: p(½) = (a + b)/2 + |d| (τ_a − τ_b)/8 with τ the unit chord direction in the
    tangent plane of the edge's sector at each end. Sharp edge: (a + b)/2, or with
    ``curve_ridges`` τ the tangent of the ridge polyline at each end: of the circle through the
    end, its ridge neighbour beyond it and the other end; at an end that is a corner (≠ 2 sharp
    edges) or a kink sharper than ``feature_angle``, that of the other end's circle (its
    tangent mirrored in the chord); with both ends such, the plain midpoint.
    ``weights``, ``symmetry_planes``: of the vertex normals, see :func:`corner_normals`.

    Raises:
        ValueError: an edge of ``split`` is not an edge of ``faces``.
    """
    split = np.asarray(split, dtype=np.int64).reshape(-1, 2)
    topo = surface_edges(faces) if topo is None else topo
    e = _edge_index(topo, split, len(x))
    sharp = sharp_edges(x, faces, feature_angle, topo)
    normals, _ = corner_normals(x, faces, sharp, topo, weights, symmetry_planes, feature_angle)
    nrm = normals.reshape(-1, 3)
    a, b = split[:, 0], split[:, 1]
    d = x[b] - x[a]
    L = np.linalg.norm(d, axis=1)
    # corners of a and b in the edge's two faces (index 0 = the edge's low vertex)
    a_is_lo = a < b
    corner = topo.corners[e]  # (k, 2, 2)
    ca = np.where(a_is_lo[:, None], corner[:, :, 0], corner[:, :, 1])  # (k, 2): a in face 1, face 2
    cb = np.where(a_is_lo[:, None], corner[:, :, 1], corner[:, :, 0])
    tau_a, tau_b = _tangent(d, nrm[ca[:, 0]]), _tangent(d, nrm[cb[:, 0]])
    is_sharp = sharp[e]
    if curve_ridges and np.any(is_sharp):
        # the ridge is a polyline: at a vertex with exactly two sharp edges (prev, a, next) the
        # tangent is that of the circle through the three, ∝ |w|² u + |u|² w (u = a − prev,
        # w = next − a): exact on circles and lines, and in their plane (a planar rim stays planar)
        se = topo.edges[sharp]
        deg = np.bincount(se.ravel(), minlength=len(x))
        nbsum = np.bincount(se.ravel(), weights=se[:, ::-1].ravel().astype(float), minlength=len(x))
        nbsum = np.rint(nbsum).astype(np.int64)
        ridge = np.flatnonzero(is_sharp)
        ra, rb, dr = a[ridge], b[ridge], d[ridge]
        tangents, valid = [], []
        for v, u, w in ((ra, x[ra] - x[np.where(deg[ra] == 2, nbsum[ra] - rb, ra)], dr),
                        (rb, dr, x[np.where(deg[rb] == 2, nbsum[rb] - ra, rb)] - x[rb])):
            uu, ww = np.einsum("ij,ij->i", u, u), np.einsum("ij,ij->i", w, w)
            turn_ok = np.einsum("ij,ij->i", u, w) >= np.cos(np.radians(feature_angle)) * np.sqrt(uu * ww)
            tangents.append(_unit(ww[:, None] * u + uu[:, None] * w))
            valid.append((deg[v] == 2) & turn_ok & (uu > 0) & (ww > 0))
        (ta, tb), (va, vb) = tangents, valid
        # at a corner or ridge end, the same circle's tangent: the other end's mirrored in the chord
        c = _unit(dr)
        ta_m, tb_m = (2.0 * np.einsum("ij,ij->i", t, c)[:, None] * c - t for t in (tb, ta))
        ta, tb = (np.where(va[:, None], ta, np.where(vb[:, None], ta_m, c)),
                  np.where(vb[:, None], tb, np.where(va[:, None], tb_m, c)))
        tau_a[ridge], tau_b[ridge] = ta, tb
        curved = np.ones(len(e), dtype=bool)
    else:
        curved = ~is_sharp
    mid = 0.5 * (x[a] + x[b])
    mid[curved] += (L[:, None] * (tau_a - tau_b))[curved] / 8.0
    return mid


def _edge_index(topo: SurfaceEdges, pairs: np.ndarray, n: int) -> np.ndarray:
    keys = _keys(topo.edges, n)  # sorted, since the edges are unique sorted rows
    want = _keys(pairs, n)
    i = np.clip(np.searchsorted(keys, want), 0, max(len(keys) - 1, 0))
    if len(want) and (len(keys) == 0 or np.any(keys[i] != want)):
        raise ValueError("an edge to split is not an edge of the surface")
    return i


def long_edges(x: np.ndarray, faces: np.ndarray, h_max: float) -> np.ndarray:
    """(k, 2) surface edges longer than ``h_max`` [mm] (sorted vertex pairs); of a 2D body's
    boundary edges ``faces`` (m, 2) too."""
    faces = np.asarray(faces, dtype=np.int64)
    e = np.unique(np.sort(faces, axis=1), axis=0) if faces.shape[1] == 2 else surface_edges(faces).edges
    return e[np.linalg.norm(x[e[:, 1]] - x[e[:, 0]], axis=1) > h_max]


def bisect(x: np.ndarray, faces: np.ndarray, split: np.ndarray, new_index: np.ndarray) -> np.ndarray:
    """Faces after bisecting every edge of ``split`` (k, 2) at its new vertex ``new_index`` (k,).

    Rounds of independent bisections, longest edge first: in each round an edge goes if it has
    the highest priority (length, then key) of the pending edges in each of its faces, so no
    face is split twice in a round and the globally longest pending edge always goes.
    ``x`` holds the positions of the old vertices (for the lengths only).
    """
    faces = np.asarray(faces, dtype=np.int64)
    split = np.asarray(split, dtype=np.int64).reshape(-1, 2)
    base = int(max(faces.max(initial=0), new_index.max(initial=0))) + 1
    keys = _keys(split, base)
    order = np.argsort(keys)
    keys, new_index = keys[order], np.asarray(new_index)[order]
    L = np.linalg.norm(x[split[order, 1]] - x[split[order, 0]], axis=1)
    priority = np.empty(len(keys), dtype=np.int64)
    priority[np.lexsort((keys, L))] = np.arange(len(keys))  # a strict total order
    pending = np.ones(len(keys), dtype=bool)
    while np.any(pending):
        fk = _keys(faces[:, _LOCAL_EDGES], base)  # (m, 3)
        j = np.clip(np.searchsorted(keys, fk), 0, len(keys) - 1)
        hit = (keys[j] == fk) & pending[j]
        pr = np.where(hit, priority[j], -1)
        k = np.argmax(pr, axis=1)
        rows = np.flatnonzero(pr.max(axis=1) >= 0)
        best = j[rows, k[rows]]
        # an edge goes when it is the best in every face that has it
        n_faces = np.bincount(j[hit], minlength=len(keys))
        n_best = np.bincount(best, minlength=len(keys))
        go = pending & (n_faces > 0) & (n_best == n_faces)
        if not np.any(go):  # edges no longer in the surface (cannot happen for valid input)
            raise ValueError("edges to split are not edges of the surface")
        cut = rows[go[best]]
        kk = k[cut]
        p = faces[cut, kk]
        q = faces[cut, (kk + 1) % 3]
        r = faces[cut, (kk + 2) % 3]
        mid = new_index[j[cut, kk]]
        keep = np.ones(len(faces), dtype=bool)
        keep[cut] = False
        faces = np.vstack([faces[keep], np.column_stack([p, mid, r]), np.column_stack([mid, q, r])])
        pending &= ~go
    return faces


def _opposite_angles(x: np.ndarray, faces: np.ndarray, topo: SurfaceEdges) -> np.ndarray:
    """(e, 2) angle [rad] at the vertex opposite each edge in each of its two faces."""
    out = np.empty((len(topo.edges), 2))
    for s in range(2):  # the two sides of every edge, each vectorised
        f = faces[np.maximum(topo.faces_of[:, s], 0)]
        opp = f.sum(axis=1) - topo.edges.sum(axis=1)
        u, v = x[topo.edges[:, 0]] - x[opp], x[topo.edges[:, 1]] - x[opp]
        c = np.einsum("ij,ij->i", u, v) / np.maximum(np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1), 1e-300)
        out[:, s] = np.arccos(np.clip(c, -1.0, 1.0))
    return out


def delaunay_flips(x: np.ndarray, faces: np.ndarray, *, feature_angle: float = 30.0,
                   max_rounds: int = 50) -> np.ndarray:
    """Faces after Lawson flips of the smooth edges that are not Delaunay on the surface.

    An edge (p, q) between faces (p, q, r) and (q, p, s) is flipped to (r, s) — faces (p, s, r),
    (s, q, r), orientation kept — when the angles opposite it sum to more than π (s inside the
    circumcircle of p, q, r). Bisection leaves long edges m–r and flat angles at the new points;
    such a surface is hard for the constrained Delaunay to recover (it swaps in flat tets with
    two boundary faces). Never flipped: sharp edges (feature lines stay), flips that would fold
    the surface (a new face normal against the old pair's), make a new sharp edge or duplicate
    an edge. Coplanar pairs stay coplanar. Rounds of independent flips (no two in one face), the
    worst edge first; on a curved surface Lawson's termination is not guaranteed, hence
    ``max_rounds``.
    """
    faces = np.asarray(faces, dtype=np.int64).copy()
    n = len(x)
    for _ in range(max_rounds):
        topo = surface_edges(faces)
        two = topo.count == 2
        excess = _opposite_angles(x, faces, topo).sum(axis=1) - np.pi
        cand = two & (excess > 1e-9) & ~sharp_edges(x, faces, feature_angle, topo)
        if not np.any(cand):
            break
        e = np.flatnonzero(cand)
        f1, f2 = topo.faces_of[e, 0], topo.faces_of[e, 1]
        p, q = topo.edges[e, 0], topo.edges[e, 1]
        r = faces[f1].sum(axis=1) - p - q
        s_ = faces[f2].sum(axis=1) - p - q
        # orient (p, q) as in face 1, so that face 1 is (p, q, r) and face 2 (q, p, s)
        k1 = np.argmax(faces[f1] == p[:, None], axis=1)
        swap = faces[f1, (k1 + 1) % 3] != q
        p, q = np.where(swap, q, p), np.where(swap, p, q)
        N = face_normals(x, faces)
        n_old = N[f1] + N[f2]
        A, B = np.column_stack([p, s_, r]), np.column_stack([s_, q, r])
        NA, NB = face_normals(x, A), face_normals(x, B)
        ok = (np.einsum("ij,ij->i", NA, n_old) > 0) & (np.einsum("ij,ij->i", NB, n_old) > 0)
        ok &= np.einsum("ij,ij->i", _unit(NA), _unit(NB)) >= np.cos(np.radians(feature_angle))  # no new crease
        ok &= np.isin(_keys(np.column_stack([r, s_]), n), _keys(topo.edges, n), invert=True)
        ok &= r != s_
        e, f1, f2, A, B, ex = e[ok], f1[ok], f2[ok], A[ok], B[ok], excess[e[ok]]
        if len(e) == 0:
            break
        # independent set: an edge goes if it is the worst candidate (strict rank) of both its faces
        rank = np.empty(len(e), dtype=np.int64)
        rank[np.lexsort((e, ex))] = np.arange(len(e))
        worst = np.full(len(faces), -1, dtype=np.int64)
        np.maximum.at(worst, f1, rank)
        np.maximum.at(worst, f2, rank)
        go_idx = np.flatnonzero((worst[f1] == rank) & (worst[f2] == rank))
        faces[f1[go_idx]] = A[go_idx]
        faces[f2[go_idx]] = B[go_idx]
    return faces


def refine_surface(x: np.ndarray, faces: np.ndarray, split: np.ndarray, *, feature_angle: float = 30.0,
                   curve_ridges: bool = False, weights: str = "max", symmetry_planes=(),
                   flip: bool = True) -> BoundaryRefinement:
    """Split the surface edges ``split`` (k, 2) of the closed triangulation (x, faces).

    Each edge gets one new particle at its Hermite-corrected midpoint (:func:`hermite_midpoints`),
    numbered after the n old ones, and its two triangles are bisected (:func:`bisect`); with
    ``flip`` the smooth edges are then made Delaunay on the surface (:func:`delaunay_flips`).
    Boundary edges ``faces`` (m, 2) of a 2D body go to :func:`refine_polyline`.
    """
    x = np.asarray(x, dtype=float)
    faces = np.asarray(faces, dtype=np.int64)
    if faces.shape[1] == 2:
        return refine_polyline(x, faces, split, feature_angle=feature_angle, symmetry_planes=symmetry_planes)
    split = np.unique(np.sort(np.asarray(split, dtype=np.int64).reshape(-1, 2), axis=1), axis=0)
    if len(split) == 0:
        return BoundaryRefinement(np.empty((0, 3)), split, faces.copy())
    topo = surface_edges(faces)
    pts = hermite_midpoints(x, faces, split, feature_angle=feature_angle, curve_ridges=curve_ridges,
                            weights=weights, symmetry_planes=symmetry_planes, topo=topo)
    new_faces = bisect(x, faces, split, len(x) + np.arange(len(split)))
    if flip:
        new_faces = delaunay_flips(np.vstack([x, pts]), new_faces, feature_angle=feature_angle)
    return BoundaryRefinement(pts, split, new_faces)


# ------------------------------------------------------------------------------------------ 2D
def _plane_normal(n) -> np.ndarray:
    """A symmetry line's normal (2 or 3 components) as a unit 3-vector in the xy-plane."""
    n = np.asarray(n, dtype=float).ravel()
    n = np.concatenate([n[:2], [0.0]])
    return n / max(float(np.linalg.norm(n)), 1e-300)


def polyline_midpoints(x: np.ndarray, edges: np.ndarray, split: np.ndarray, *, feature_angle: float = 30.0,
                       symmetry_planes=()) -> np.ndarray:
    """Hermite-corrected midpoints (k, 3) [mm] of the boundary edges ``split`` (k, 2) of the
    closed polyline ``edges`` (m, 2) of a 2D body (module docstring), in z = 0.

    Raises:
        ValueError: an edge of ``split`` is not a boundary edge.
    """
    x = np.asarray(x, dtype=float)
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    split = np.asarray(split, dtype=np.int64).reshape(-1, 2)
    n = len(x)
    skey = np.minimum(split[:, 0], split[:, 1]) * np.int64(n) + np.maximum(split[:, 0], split[:, 1])
    ekey = np.minimum(edges[:, 0], edges[:, 1]) * np.int64(n) + np.maximum(edges[:, 0], edges[:, 1])
    order = np.argsort(ekey)
    i = np.clip(np.searchsorted(ekey[order], skey), 0, max(len(ekey) - 1, 0))
    if len(skey) and (len(ekey) == 0 or np.any(ekey[order][i] != skey)):
        raise ValueError("an edge to split is not a boundary edge")
    oriented = edges[order[i]]  # each split edge in the polyline's direction (body on the left)
    a, b = oriented[:, 0], oriented[:, 1]
    # the polyline neighbours: the edge into each vertex and the edge out of it
    deg = np.bincount(edges.ravel(), minlength=n)
    prev = np.full(n, -1, dtype=np.int64)
    nxt = np.full(n, -1, dtype=np.int64)
    prev[edges[:, 1]] = edges[:, 0]
    nxt[edges[:, 0]] = edges[:, 1]
    d = x[b] - x[a]
    c = _unit(d)
    tangents, valid = [], []
    for v, u, w in ((a, x[a] - x[np.maximum(prev[a], 0)], d), (b, d, x[np.maximum(nxt[b], 0)] - x[b])):
        uu, ww = np.einsum("ij,ij->i", u, u), np.einsum("ij,ij->i", w, w)
        turn_ok = np.einsum("ij,ij->i", u, w) >= np.cos(np.radians(feature_angle)) * np.sqrt(uu * ww)
        t = _unit(ww[:, None] * u + uu[:, None] * w)
        ok = (deg[v] == 2) & turn_ok & (uu > 0) & (ww > 0)
        if len(symmetry_planes):  # the mirrored boundary continues smoothly: it crosses the line at right angles
            tol = 1e-9 * float(np.ptp(x, axis=0).max(initial=1.0))
            for n_k, c_k in symmetry_planes:
                nk = _plane_normal(n_k)
                cn = c @ nk
                on = ~ok & (np.abs(x[v] @ nk - c_k) <= tol) & (np.abs(cn) > 1e-6)  # (an edge along it: straight)
                t = np.where(on[:, None], np.sign(cn)[:, None] * nk, t)
                ok |= on
        tangents.append(t)
        valid.append(ok)
    (ta, tb), (va, vb) = tangents, valid
    ta_m, tb_m = (2.0 * np.einsum("ij,ij->i", t, c)[:, None] * c - t for t in (tb, ta))
    ta = np.where(va[:, None], ta, np.where(vb[:, None], ta_m, c))
    tb = np.where(vb[:, None], tb, np.where(va[:, None], tb_m, c))
    mid = 0.5 * (x[a] + x[b]) + np.linalg.norm(d, axis=1)[:, None] * (ta - tb) / 8.0
    mid[:, 2] = 0.0  # (the body lies in z = 0 exactly)
    return mid


def refine_polyline(x: np.ndarray, edges: np.ndarray, split: np.ndarray, *, feature_angle: float = 30.0,
                    symmetry_planes=()) -> BoundaryRefinement:
    """Split the boundary edges ``split`` (k, 2) of the closed polyline ``edges`` (m, 2) of a 2D
    body (each edge with the body on its left) at their Hermite midpoints
    (:func:`polyline_midpoints`), numbered n … n + k − 1 after the old particles: each split
    edge (a, b) becomes (a, p), (p, b). Returns the points, the split edges (sorted pairs, in
    the order of the points) and the new boundary edges."""
    x = np.asarray(x, dtype=float)
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    split = np.unique(np.sort(np.asarray(split, dtype=np.int64).reshape(-1, 2), axis=1), axis=0)
    if len(split) == 0:
        return BoundaryRefinement(np.empty((0, 3)), split, edges.copy())
    pts = polyline_midpoints(x, edges, split, feature_angle=feature_angle, symmetry_planes=symmetry_planes)
    n = len(x)
    skey = split[:, 0] * np.int64(n) + split[:, 1]
    ekey = np.minimum(edges[:, 0], edges[:, 1]) * np.int64(n) + np.maximum(edges[:, 0], edges[:, 1])
    j = np.clip(np.searchsorted(skey, ekey), 0, len(skey) - 1)
    cut = skey[j] == ekey
    p = n + j[cut]
    halves = np.column_stack([edges[cut, 0], p, p, edges[cut, 1]]).reshape(-1, 2)
    return BoundaryRefinement(pts, split, np.vstack([edges[~cut], halves]))
