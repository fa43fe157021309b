"""Re-tessellating only what the sliver passes change (Box 1 step 6, on large clouds).

Removing an interior particle from a Delaunay tessellation changes only its *star*, the
elements around it; inserting a particle p changes only its Bowyer–Watson *cavity*, the
face-connected elements, from the one holding p, whose circumspheres hold p,

    |p − c_e|² < R_e²,                                                            (1)

never crossing a boundary face. Each pass of the quality control (:mod:`pfemx.remesh.pipeline`)
removes and inserts a few particles; re-tessellating the whole cloud after each pass made the
passes cost a tessellation of the cloud each (9 of them at 10⁶ particles). Here the union of
those stars and cavities — the *region* — is tessellated alone by constrained Delaunay, its
surface (faces it shares with the rest of the mesh, and boundary faces of the body) recovered as
constraints, and spliced into the unchanged rest. Everything outside the region keeps its
elements; the body's boundary surface is unchanged.

Where stars and cavities touch along an edge or at a vertex, the elements around it join the
region (up to 4 rounds). Where that cannot be done — the surface stays non-manifold, gmsh would
add Steiner points, a particle would end up outside every element, or the region's volume
changes — or where the region holds more than a tenth of the elements, :class:`RemeshError`
tells the caller to tessellate the whole cloud. (A 2D body's passes never come here: they
re-tessellate the whole cloud, which is cheap in 2D.) (Growing the whole region by rings of
elements and trying again was measured to cost more than that: at 3·10⁵ particles a first pass
region of 7 % grew to 49 % and 89 % of the elements and still failed.)
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .delaunay import RemeshError, tetrahedralize
from .particles import circumcenters
from .quality import FACES, non_manifold_edges, surface_pinches, unique_rows, volumes
from .transfer import barycentric

__all__ = ["bowyer_watson_cavities", "retessellate_region"]

#: relative volume mismatch above which a region's re-tessellation is refused
VOLUME_TOL = 1e-9


class Incidence:
    """The elements around each particle (CSR over the particles), built once in O(c log c):
    the queries below then cost what the region costs, not what the cloud costs."""

    def __init__(self, cells: np.ndarray, n: int):
        flat = cells.ravel()
        self.cells, self.n = cells, n
        self.cell_of = np.argsort(flat, kind="stable") // 4
        self.start = np.concatenate([[0], np.cumsum(np.bincount(flat, minlength=n))])

    def pairs(self, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(i, element) for every element around each particle v[i] (v may repeat)."""
        lens = self.start[v + 1] - self.start[v]
        first = np.repeat(self.start[v], lens)
        offset = np.arange(int(lens.sum())) - np.repeat(np.cumsum(lens) - lens, lens)
        return np.repeat(np.arange(len(v)), lens), self.cell_of[first + offset]

    def around(self, vertices: np.ndarray) -> np.ndarray:
        """Unique elements holding any of ``vertices``."""
        return np.unique(self.pairs(np.unique(vertices))[1])


def bowyer_watson_cavities(x: np.ndarray, cells: np.ndarray, points: np.ndarray,
                           inc: Incidence | None = None, max_rounds: int = 64) -> np.ndarray:
    """(c,) mask of the elements in the cavity (1) of any of ``points`` (m, 3) [mm].

    All points grow at once, one ring of elements (those sharing a particle with the last ring)
    per round, vectorized over (point, element) pairs; an element that fails (1) is not grown
    from. A point outside every element raises :class:`RemeshError`.
    """
    mask = np.zeros(len(cells), dtype=bool)
    if len(points) == 0:
        return mask
    inc = inc or Incidence(cells, len(x))
    host = _hosts(x, cells, points, inc)
    C = np.int64(len(cells))
    seen = np.unique(np.arange(len(points), dtype=np.int64) * C + host)
    frontier = seen.copy()
    mask[host] = True
    for _ in range(max_rounds):
        fp, fc = frontier // C, frontier % C
        # the ring of each frontier element, paired with its point
        keys = []
        for j in range(4):  # (a loop over the four vertices, not over points or cells)
            i, c = inc.pairs(cells[fc, j])
            keys.append(fp[i] * C + c)
        keys = np.unique(np.concatenate(keys))
        keys = keys[~np.isin(keys, seen, assume_unique=True)]
        if len(keys) == 0:
            break
        cand_p, cand_c = keys // C, keys % C
        cc = circumcenters(x, cells[cand_c])
        r2 = np.sum((x[cells[cand_c, 0]] - cc) ** 2, axis=1)
        inside = np.sum((points[cand_p] - cc) ** 2, axis=1) < r2
        seen = np.union1d(seen, keys)  # tested: never again, in or out
        frontier = keys[inside]
        mask[cand_c[inside]] = True
        if len(frontier) == 0:
            break
    else:
        raise RemeshError(f"a Bowyer–Watson cavity grew for more than {max_rounds} rounds")
    return mask


def _hosts(x: np.ndarray, cells: np.ndarray, points: np.ndarray, inc: Incidence, k: int = 8) -> np.ndarray:
    """The element holding each point, searched among those around its k nearest particles."""
    _, near = cKDTree(x).query(points, k=min(k, len(x)))
    near = np.atleast_2d(near)
    host = np.full(len(points), -1, dtype=np.int64)
    best = np.full(len(points), -np.inf)
    for j in range(near.shape[1]):  # (over the k neighbours, not over points)
        p, c = inc.pairs(near[:, j])
        with np.errstate(all="ignore"):
            lam = barycentric(x, cells, c, points[p]).min(axis=1)
        lam = np.where(np.isfinite(lam), lam, -np.inf)
        order = np.lexsort((-lam, p))  # per point, best first
        first_of = order[np.r_[True, p[order][1:] != p[order][:-1]]]
        better = lam[first_of] > best[p[first_of]]
        host[p[first_of][better]] = c[first_of][better]
        best[p[first_of][better]] = lam[first_of][better]
    if np.any(best < -1e-12):
        raise RemeshError(f"{int((best < -1e-12).sum())} particles to insert lie outside every element")
    return host


def _region_surface(cells: np.ndarray, region: np.ndarray) -> np.ndarray:
    """Faces (f, 3) of the region's elements that no other region element shares, oriented out
    of the region (``FACES`` of a positively oriented element point outward)."""
    f = cells[region][:, FACES].reshape(-1, 3)
    _, inv, counts = unique_rows(np.sort(f, axis=1), return_inverse=True, return_counts=True)
    return f[counts[inv.ravel()] == 1]


def _manifold_region(cells: np.ndarray, region: np.ndarray, inc: Incidence, rounds: int = 4) -> np.ndarray:
    """Grow ``region`` (in place) until its surface is a closed 2-manifold, and return the surface.

    Stars and cavities of nearby particles touch along an edge or at a vertex; every element
    around such an edge (both ends in it) or vertex then joins the region, which makes the edge
    or vertex interior to it."""
    for _ in range(rounds):
        surface = _region_surface(cells, region)
        verts, compact = np.unique(surface, return_inverse=True)  # checks sized by the surface
        compact = compact.reshape(-1, 3)
        bad_edges, pinch = verts[non_manifold_edges(compact)], verts[surface_pinches(compact)]
        if len(bad_edges) == 0 and len(pinch) == 0:
            return surface
        # every element around the offending vertices (the ends of a non-manifold edge, a pinch):
        # more than the elements around the edge alone, so that one or two rounds settle it
        region[inc.around(np.concatenate([bad_edges.ravel(), pinch]))] = True
    return _region_surface(cells, region)


def retessellate_region(x: np.ndarray, cells: np.ndarray, remove: np.ndarray, points: np.ndarray,
                        also: np.ndarray | None = None, grow: int = 0,
                        max_fraction: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """The tessellation after removing the particles ``remove`` ((n,) mask; interior ones) and
    inserting ``points`` (m, 3) inside the body, re-tessellating only their stars and cavities.

    ``also``: (c,) mask of more elements to re-tessellate with them (the pipeline passes the
    slivers). Returns the new elements and the (c,) mask of the old elements that are kept: they come
    first, in their order, then the region's new ones. The result is numbered like the cloud
    ``np.vstack([x, points])[keep]``, ``keep`` the complement of ``remove`` extended by
    ``True`` for the new points (the pipeline's order); elements are positively oriented.
    Raises :class:`RemeshError` when the region cannot be tessellated alone (module
    docstring), or when its stars and cavities hold more than ``max_fraction`` of the elements
    and more than 2·10⁴ (a first pass that removes thousands of particles; measured at 3·10⁵
    particles, such a region took longer alone than the whole cloud): the caller then
    tessellates the whole cloud.
    """
    remove = np.asarray(remove, dtype=bool)
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    n, m = len(x), len(points)
    inc = Incidence(cells, n)
    region = bowyer_watson_cavities(x, cells, points, inc)
    region[inc.around(np.flatnonzero(remove))] = True
    if also is not None:  # e.g. the slivers themselves: with co-spherical particles (a grid on a
        # face) the whole-cloud Delaunay may choose other elements there, which the region must too
        region |= also
    if region.sum() > max(max_fraction * len(cells), 2e4):  # a pass that changes much: cheaper as a whole
        raise RemeshError(f"the region holds {region.sum() / len(cells):.0%} of the elements "
                          f"(more than max_fraction = {max_fraction:g})")
    keep = np.concatenate([~remove, np.ones(m, dtype=bool)])
    ren = np.full(n + m, -1, dtype=np.int64)
    ren[keep] = np.arange(int(keep.sum()))
    z = np.vstack([x, points])
    err: RemeshError | None = None
    for attempt in range(grow + 1):
        if attempt:  # one more ring of elements around the region
            region[inc.around(np.unique(cells[region]))] = True
        surface = _manifold_region(cells, region, inc)
        if np.any(remove[surface.ravel()]):
            err = RemeshError("a particle to remove lies on the surface of its region")
            continue
        verts = np.unique(np.concatenate([cells[region].ravel(), n + np.arange(m)]))
        verts = verts[keep[verts]]
        local = np.full(n + m, -1, dtype=np.int64)
        local[verts] = np.arange(len(verts))
        try:
            sub = tetrahedralize(z[verts], local[surface], orphans="raise")
        except RemeshError as e:
            err = e
            continue
        v_old = float(volumes(x, cells[region]).sum())
        v_sub = volumes(z[verts], sub)
        if abs(float(v_sub.sum()) - v_old) > VOLUME_TOL * max(abs(v_old), 1e-300) or np.any(v_sub <= 0):
            err = RemeshError(f"the region's re-tessellation changes its volume by "
                              f"{float(v_sub.sum()) - v_old:.3e} mm³")
            continue
        return np.vstack([ren[cells[~region]], ren[verts[sub]]]), ~region
    raise RemeshError(f"local re-tessellation failed: {err}")
