"""Constrained Delaunay tetrahedralization of a particle cloud (seed §2.5, Box 1 step 3).

gmsh's HXT (``gmsh.algorithm.tetrahedralize``) tetrahedralizes the convex hull of the points
with the boundary triangles recovered as faces. What lies outside the boundary surface is
removed here by a flood fill over the tetrahedra that never crosses a constraint face, and
every constraint face is checked to be present: when recovery fails, :class:`RemeshError` is
raised so the caller can fall back (add auxiliary points, or keep the old mesh).
"""

from __future__ import annotations

import contextlib
import os
import sys

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from .quality import FACES, non_manifold_edges, surface_pinches, unique_rows, volumes

__all__ = ["RemeshError", "tetrahedralize"]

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
    """Tetrahedra (c, 4), positively oriented, filling the region bounded by ``faces`` (m, 3).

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
