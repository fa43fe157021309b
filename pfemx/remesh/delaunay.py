"""Constrained Delaunay tetrahedralization of a particle cloud (seed §2.5, Box 1 step 3).

gmsh's HXT (``gmsh.algorithm.tetrahedralize``) tetrahedralizes the convex hull of the points
with the boundary triangles recovered as faces. What lies outside the boundary surface is
removed here by a flood fill over the tetrahedra that never crosses a constraint face, and
every constraint face is checked to be present: when recovery fails, :class:`RemeshError` is
raised so the caller can fall back (add auxiliary points, or keep the old mesh).

In 2D (a body in z = 0, boundary edges as constraints: ``faces`` (m, 2)) gmsh has no
constrained Delaunay of a point cloud: :func:`triangulate` takes Qhull's Delaunay triangulation
of the particles (``scipy.spatial.Delaunay``, its default options: the 3D path has no joggle
either), recovers every missing boundary edge by edge flips (Sloan 1993: flip the edges that
cross the missing segment until it is an edge), makes the rest Delaunay again by Lawson flips
that never flip a boundary edge, and removes what lies outside the boundary by the same flood
fill (across non-constraint edges) as for tetrahedra.
"""

from __future__ import annotations

import contextlib
import os
import sys

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from .quality import FACES, non_manifold_edges, surface_pinches, unique_rows, volumes

__all__ = ["RemeshError", "delaunay_triangles", "tetrahedralize", "triangulate"]

#: a tetrahedron below this fraction of the median volume is flat (coplanar particles)
FLAT_VOLUME = 1e-9


class RemeshError(RuntimeError):
    """The cloud could not be tessellated with its boundary (the caller keeps the old mesh)."""


@contextlib.contextmanager
def _silenced_c_output():
    """HXT prints progress and recovery messages from C straight to the process's stdout/stderr;
    a failed recovery is reported by :class:`RemeshError` instead, so those lines are dropped."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    with open(os.devnull, "w") as null:
        os.dup2(null.fileno(), 1)
        os.dup2(null.fileno(), 2)
        try:
            yield
        finally:
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)


def _gmsh_tetrahedralize(x: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    from ..gmsh_session import gmsh_session

    if len(faces):
        # HXT segfaults (gmsh 4.15) on a boundary that is not a closed 2-manifold, e.g. a folded
        # rim touching the body along an edge shared by four faces: refuse it with an error the
        # regeneration can recover from (it keeps the mesh) instead of losing the process
        bad = non_manifold_edges(faces)
        if len(bad):
            mid = x[bad[0]].mean(axis=0)
            raise RemeshError(f"the boundary surface is not a closed 2-manifold: {len(bad)} edges are not "
                              f"shared by exactly two faces (one at [{mid[0]:.4g} {mid[1]:.4g} {mid[2]:.4g}] mm)")
        # nor on two sheets touching at a vertex (a folded rim, a closing cavity): segfault too
        pinch = surface_pinches(faces)
        if len(pinch):
            p = x[pinch[0]]
            raise RemeshError(f"the boundary surface is not a closed 2-manifold: at {len(pinch)} vertices two "
                              f"sheets touch (one at [{p[0]:.4g} {p[1]:.4g} {p[2]:.4g}] mm)")

    with gmsh_session() as gmsh:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.option.setNumber("General.Verbosity", 1)  # HXT's progress lines are noise in a run log
        gmsh.option.setNumber("Mesh.Algorithm3D", 10)  # HXT: the only constrained 3D Delaunay in gmsh
        # one thread: HXT's multithreaded insertion order makes the tessellation of a cloud with
        # cospherical points depend on the run, and a PFEM run must be reproducible
        gmsh.option.setNumber("General.NumThreads", 1)
        with _silenced_c_output():
            try:
                tets, steiner = gmsh.algorithm.tetrahedralize(x.ravel().tolist(), (faces + 1).ravel().tolist())
            except Exception as err:  # gmsh reports its own failures as a bare Exception
                raise RemeshError(f"gmsh HXT failed: {err}") from err
    return np.asarray(tets, dtype=np.int64).reshape(-1, 4) - 1, np.asarray(steiner, dtype=float).reshape(-1, 3)


def tetrahedralize(x: np.ndarray, faces: np.ndarray, orphans: str = "raise"):
    """Tetrahedra (c, 4), positively oriented, filling the region bounded by ``faces`` (m, 3);
    with boundary edges ``faces`` (m, 2) of a 2D body, the triangles of :func:`triangulate`.

    Args:
        x: particle positions (n, 3) [mm]; every particle must be used.
        faces: boundary triangles (indices into ``x``), a closed surface.

        orphans: "raise" — a particle outside every tetrahedron is an error; "return" — return
            ``(tets, orphan)`` with the (n,) mask of such particles (a particle that lay only in
            flat boundary elements), for the caller to drop.

    Raises:
        RemeshError: a boundary face was not recovered, gmsh added Steiner points, or (with
            ``orphans = "raise"``) a particle ended up outside every tetrahedron.
    """
    if np.ndim(faces) == 2 and np.shape(faces)[1] == 2:
        return triangulate(x, faces, orphans=orphans)
    x = np.ascontiguousarray(x, dtype=float)
    tets, steiner = _gmsh_tetrahedralize(x, np.asarray(faces, dtype=np.int64))
    if len(steiner):
        raise RemeshError(f"constrained Delaunay added {len(steiner)} Steiner points")
    v = volumes(x, tets)
    swap = v < 0
    tets[swap] = tets[swap][:, [0, 2, 1, 3]]
    # faces of every tet, keyed independent of orientation
    f = np.sort(tets[:, FACES].reshape(-1, 3), axis=1)
    keys, inv, counts = unique_rows(f, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    constraint = np.zeros(len(keys), dtype=bool)
    ck = np.sort(np.asarray(faces, dtype=np.int64), axis=1)
    pos = _row_lookup(keys, ck)
    if np.any(pos < 0):
        raise RemeshError(f"{int(np.sum(pos < 0))} of {len(ck)} boundary faces were not recovered")
    constraint[pos] = True
    # connect tets across shared faces that are not constraints; flood from the hull
    tet_of = np.repeat(np.arange(len(tets)), 4)
    order = np.argsort(inv, kind="stable")
    fi, ti = inv[order], tet_of[order]
    first = np.flatnonzero(np.r_[True, fi[1:] != fi[:-1]])
    shared = counts[fi[first]] == 2
    a, b = ti[first[shared]], ti[first[shared] + 1]
    open_ = ~constraint[fi[first[shared]]]
    g = coo_matrix((np.ones(int(open_.sum())), (a[open_], b[open_])), shape=(len(tets), len(tets)))
    _, label = connected_components(g, directed=False)
    hull = (counts[inv] == 1) & ~constraint[inv]  # a hull face that is not a boundary face: outside
    outside_labels = np.unique(label[tet_of[hull]])
    inside = ~np.isin(label, outside_labels)
    # coplanar particles on a flat boundary face (a symmetry plane, the wall) give zero-volume
    # tetrahedra between two pairs of boundary triangles: drop them, the other pair of
    # triangles becomes the boundary there (same surface, volume unchanged)
    vol = volumes(x, tets)
    flat = vol <= FLAT_VOLUME * np.median(vol[inside]) if np.any(inside) else np.zeros(len(tets), bool)
    flat &= constraint[inv.reshape(-1, 4)].any(axis=1)  # an interior flat tet would leave a hole
    tets_all = tets
    tets = tets[inside & ~flat]
    used = np.zeros(len(x), dtype=bool)
    used[tets.ravel()] = True
    if orphans == "return":
        # only a particle of dropped flat elements may be left over; anything else is a failure
        flat_only = np.zeros(len(x), dtype=bool)
        flat_only[tets_all[flat & inside].ravel()] = True
        if np.any(~used & ~flat_only):
            raise RemeshError(f"{int((~used & ~flat_only).sum())} particles are not in any tetrahedron")
        return tets, ~used
    if not used.all():
        raise RemeshError(f"{int((~used).sum())} particles are not in any tetrahedron of the new mesh")
    return tets


def _row_lookup(table: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Index of each row of ``rows`` in the sorted unique ``table`` (−1 where absent)."""
    base = np.int64(max(table.max(initial=0), rows.max(initial=0)) + 1)
    tk = (table[:, 0] * base + table[:, 1]) * base + table[:, 2]
    rk = (rows[:, 0] * base + rows[:, 1]) * base + rows[:, 2]
    i = np.searchsorted(tk, rk)
    i = np.clip(i, 0, len(tk) - 1)
    return np.where(tk[i] == rk, i, -1)


# ------------------------------------------------------------------------------------------ 2D
def _orient(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Twice the signed area of the triangles (a, b, c) in the xy-plane [mm²] (> 0: counter-clockwise)."""
    return (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (c[..., 0] - a[..., 0])


def delaunay_triangles(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Qhull's Delaunay triangulation of the xy-positions of ``x`` (n, 3): counter-clockwise
    triangles (c, 3), and (n,) True for the particles Qhull left out (coincident with another).
    A triangle of collinear particles Qhull may return (on the hull) keeps its zero area."""
    from scipy.spatial import Delaunay, QhullError

    x2 = np.ascontiguousarray(x[:, :2], dtype=float)
    try:
        tri = Delaunay(x2)
    except (QhullError, ValueError) as err:
        raise RemeshError(f"Qhull's 2D Delaunay failed: {str(err).splitlines()[0]}") from err
    t = np.asarray(tri.simplices, dtype=np.int64)
    swap = _orient(x2[t[:, 0]], x2[t[:, 1]], x2[t[:, 2]]) < 0
    t[swap] = t[swap][:, [0, 2, 1]]
    left = np.ones(len(x), dtype=bool)
    left[t.ravel()] = False
    return t, left


def _edge_pairs(tris: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Half-edge structure of a triangulation: key lo·n + hi (c, 3) of each triangle's local edge k
    (vertices k, k+1), and the pairs (t1, k1), (t2, k2) of the half-edges of every interior edge
    (rows of (p, 2) arrays of triangle and local edge)."""
    a, b = tris, tris[:, [1, 2, 0]]
    key = np.minimum(a, b) * np.int64(n) + np.maximum(a, b)
    flat = key.ravel()
    order = np.argsort(flat, kind="stable")
    same = np.flatnonzero(flat[order][1:] == flat[order][:-1])
    h1, h2 = order[same], order[same + 1]
    return key, np.column_stack([h1 // 3, h1 % 3]), np.column_stack([h2 // 3, h2 % 3])


def _lawson(x2: np.ndarray, tris: np.ndarray, fixed_keys: np.ndarray, max_rounds: int = 200) -> np.ndarray:
    """Lawson flips of the interior edges that are not Delaunay (angles opposite them summing to
    more than π), never of the edges whose keys are ``fixed_keys`` (the constraints): the
    constrained Delaunay triangulation. Rounds of independent flips (no triangle in two), the
    worst edge first."""
    n = len(x2)
    for _ in range(max_rounds):
        key, e1, e2 = _edge_pairs(tris, n)
        free = ~np.isin(key[e1[:, 0], e1[:, 1]], fixed_keys)
        e1, e2 = e1[free], e2[free]
        t1, k1, t2, k2 = e1[:, 0], e1[:, 1], e2[:, 0], e2[:, 1]
        p, q = tris[t1, k1], tris[t1, (k1 + 1) % 3]
        r, s_ = tris[t1, (k1 + 2) % 3], tris[t2, (k2 + 2) % 3]
        excess = _angle(x2, p, q, r) + _angle(x2, q, p, s_) - np.pi
        P, Q, R, S = x2[p], x2[q], x2[r], x2[s_]
        scale = np.einsum("ij,ij->i", Q - P, Q - P)
        # the quadrilateral p s q r must be strictly convex: both new triangles counter-clockwise
        ok = (excess > 1e-9) & (_orient(P, S, R) > 1e-12 * scale) & (_orient(S, Q, R) > 1e-12 * scale)
        if not np.any(ok):
            break
        idx = np.flatnonzero(ok)
        rank = np.empty(len(idx), dtype=np.int64)
        rank[np.lexsort((idx, excess[idx]))] = np.arange(len(idx))
        worst = np.full(len(tris), -1, dtype=np.int64)
        np.maximum.at(worst, t1[idx], rank)
        np.maximum.at(worst, t2[idx], rank)
        go = idx[(worst[t1[idx]] == rank) & (worst[t2[idx]] == rank)]
        tris = tris.copy()
        tris[t1[go]] = np.column_stack([p[go], s_[go], r[go]])
        tris[t2[go]] = np.column_stack([s_[go], q[go], r[go]])
    return tris


def _angle(x2: np.ndarray, p: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Angle [rad] at r of the triangles (p, q, r)."""
    u, v = x2[p] - x2[r], x2[q] - x2[r]
    return np.arctan2(np.abs(u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]), np.einsum("ij,ij->i", u, v))


def _recover_edge(x2: np.ndarray, tris: np.ndarray, a: int, b: int,
                  boxes: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, int]:
    """``tris`` with the segment a–b made an edge by flipping the edges that cross it (Sloan):
    each step flips a crossing edge whose quadrilateral is convex, one whose new diagonal no
    longer crosses a–b first. Only the triangles whose bounding box meets the segment's take
    part (a flip only changes triangles that the segment crosses); ``boxes``: their (c, 2) lower
    and upper corners, when several edges share them (updated here for the flipped triangles).
    Returns the triangles and the number of flips; raises :class:`RemeshError` if a particle lies
    on the open segment or the flips do not end."""
    pa, pb = x2[a], x2[b]
    L2 = float(np.sum((pb - pa) ** 2))
    tol = 1e-12 * L2
    if boxes is None:
        P = x2[tris]
        boxes = (P.min(axis=1), P.max(axis=1))
    lo, hi = np.minimum(pa, pb), np.maximum(pa, pb)
    pad = 1e-9 * np.sqrt(L2)
    S = np.flatnonzero(np.all((boxes[1] >= lo - pad) & (boxes[0] <= hi + pad), axis=1))
    verts = np.setdiff1d(np.unique(tris[S]), [a, b])
    t = ((x2[verts] - pa) @ (pb - pa)) / L2
    on = (np.abs(_orient(pa, pb, x2[verts])) <= tol) & (t > 0) & (t < 1)
    if np.any(on):
        v = x2[verts[on][0]]
        raise RemeshError(f"a particle at [{v[0]:.4g} {v[1]:.4g}] mm lies on the boundary edge "
                          f"[{pa[0]:.4g} {pa[1]:.4g}]–[{pb[0]:.4g} {pb[1]:.4g}] mm")
    tris = tris.copy()
    flips = 0
    for _ in range(20 * len(S) + 100):
        T = tris[S]
        p, q = T, T[:, [1, 2, 0]]
        if np.any(((p == a) & (q == b)) | ((p == b) & (q == a))):
            return tris, flips
        Pp, Pq = x2[p], x2[q]
        cross = (_orient(pa, pb, Pp) * _orient(pa, pb, Pq) < 0) & (_orient(Pp, Pq, pa) * _orient(Pp, Pq, pb) < 0)
        i, k = np.nonzero(cross)  # every crossing edge appears once per side: take the (t, k) with p→q
        if len(i) == 0:
            break
        p_, q_, r_ = T[i, k], T[i, (k + 1) % 3], T[i, (k + 2) % 3]
        # the triangle on the other side: the one holding the half-edge q → p
        other = np.nonzero((T[None, :, :] == q_[:, None, None]) & (T[None, :, [1, 2, 0]] == p_[:, None, None]))
        j = np.full(len(i), -1)
        kj = np.full(len(i), -1)
        j[other[0]], kj[other[0]] = other[1], other[2]
        has = j >= 0
        s_ = np.where(has, T[np.maximum(j, 0), (np.maximum(kj, 0) + 2) % 3], -1)
        Pr, Ps = x2[r_], x2[np.maximum(s_, 0)]
        convex = has & (_orient(x2[p_], Ps, Pr) > tol) & (_orient(Ps, x2[q_], Pr) > tol)
        if not np.any(convex):
            break
        still = _orient(pa, pb, Pr) * _orient(pa, pb, Ps) < 0
        still &= _orient(Pr, Ps, pa) * _orient(Pr, Ps, pb) < 0
        pick = np.flatnonzero(convex & ~still)
        c = pick[0] if len(pick) else np.flatnonzero(convex)[0]
        tris[S[i[c]]] = (p_[c], s_[c], r_[c])
        tris[S[j[c]]] = (s_[c], q_[c], r_[c])
        for t in (S[i[c]], S[j[c]]):
            boxes[0][t], boxes[1][t] = x2[tris[t]].min(axis=0), x2[tris[t]].max(axis=0)
        flips += 1
    raise RemeshError(f"the boundary edge [{pa[0]:.4g} {pa[1]:.4g}]–[{pb[0]:.4g} {pb[1]:.4g}] mm was not "
                      f"recovered by edge flips ({flips} flips)")


def triangulate(x: np.ndarray, edges: np.ndarray, orphans: str = "raise"):
    """Counter-clockwise triangles (c, 3) filling the region bounded by the boundary edges
    ``edges`` (m, 2) of a 2D body (x (n, 3), z ignored; each edge with the body on its left): the
    constrained Delaunay triangulation (module docstring). ``orphans`` as in
    :func:`tetrahedralize`: a particle left in no triangle but flat ones at the boundary (or
    coincident with another) is returned in the (n,) mask for the caller to drop.

    Raises:
        RemeshError: a boundary edge could not be recovered (named with its ends in mm), or a
            particle ended up outside every triangle.
    """
    x2 = np.ascontiguousarray(np.asarray(x, dtype=float)[:, :2])
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    n = len(x2)
    tris, left_out = delaunay_triangles(x)
    if np.any(left_out[edges.ravel()]):
        v = x2[edges.ravel()[left_out[edges.ravel()]][0]]
        raise RemeshError(f"a boundary particle at [{v[0]:.4g} {v[1]:.4g}] mm coincides with another")
    ck = np.minimum(edges[:, 0], edges[:, 1]) * np.int64(n) + np.maximum(edges[:, 0], edges[:, 1])
    key = _edge_pairs(tris, n)[0]
    missing = np.flatnonzero(~np.isin(ck, key))
    P = x2[tris]
    boxes = (P.min(axis=1), P.max(axis=1))
    for e in missing:  # (a loop over the few boundary edges the Delaunay lacks)
        tris, _ = _recover_edge(x2, tris, int(edges[e, 0]), int(edges[e, 1]), boxes)
    area = _orient(x2[tris[:, 0]], x2[tris[:, 1]], x2[tris[:, 2]])
    if len(missing) or np.any(area <= FLAT_VOLUME * np.median(area)):
        # the flips leave non-Delaunay edges around the recovered ones, and Lawson's flips also
        # take out the zero-area triangles Qhull may return for collinear particles
        tris = _lawson(x2, tris, ck)
    key, e1, e2 = _edge_pairs(tris, n)
    absent = ~np.isin(ck, key)
    if np.any(absent):
        a, b = x2[edges[np.argmax(absent)]]
        raise RemeshError(f"{int(absent.sum())} of {len(ck)} boundary edges were not recovered (one "
                          f"[{a[0]:.4g} {a[1]:.4g}]–[{b[0]:.4g} {b[1]:.4g}] mm: the boundary crosses itself?)")
    # flood fill across the edges that are no constraints; a component is outside when it holds a
    # hull edge that is no constraint, or a constraint edge run against its orientation (the body
    # lies on the left of each: so a hole enclosed by the boundary is outside too)
    constraint = np.isin(key, ck)
    t1, t2 = e1[:, 0], e2[:, 0]
    open_ = ~constraint[e1[:, 0], e1[:, 1]]
    g = coo_matrix((np.ones(int(open_.sum())), (t1[open_], t2[open_])), shape=(len(tris), len(tris)))
    _, label = connected_components(g, directed=False)
    _, inv, counts = np.unique(key.ravel(), return_inverse=True, return_counts=True)
    on_hull = (counts[inv.ravel()] == 1).reshape(-1, 3) & ~constraint
    directed = tris * np.int64(n) + tris[:, [1, 2, 0]]  # the half-edge p → q of each local edge
    wanted = edges[:, 0] * np.int64(n) + edges[:, 1]
    reversed_ = constraint & ~np.isin(directed, wanted)
    outside = np.zeros(label.max(initial=-1) + 1, dtype=bool)
    outside[label[(on_hull | reversed_).any(axis=1)]] = True
    inside = ~outside[label]
    if not np.any(inside):
        raise RemeshError(f"no triangle lies on the left of the {len(ck)} boundary edges (they must run "
                          "counter-clockwise around the body)")
    area = 0.5 * _orient(x2[tris[:, 0]], x2[tris[:, 1]], x2[tris[:, 2]])
    # collinear boundary particles give zero-area triangles against a constraint edge: dropped
    # (what FLAT_VOLUME does for tetrahedra)
    flat = (area <= FLAT_VOLUME * np.median(area[inside])) & constraint.any(axis=1)
    kept = tris[inside & ~flat]
    used = np.zeros(n, dtype=bool)
    used[kept.ravel()] = True
    if orphans == "return":
        flat_only = left_out.copy()
        flat_only[tris[flat & inside].ravel()] = True
        if np.any(~used & ~flat_only):
            v = x2[np.argmax(~used & ~flat_only)]
            raise RemeshError(f"{int((~used & ~flat_only).sum())} particles are not in any triangle "
                              f"(one at [{v[0]:.4g} {v[1]:.4g}] mm)")
        return kept, ~used
    if not used.all():
        v = x2[np.argmax(~used)]
        raise RemeshError(f"{int((~used).sum())} particles are not in any triangle of the new mesh "
                          f"(one at [{v[0]:.4g} {v[1]:.4g}] mm)")
    return kept
