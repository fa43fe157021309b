"""One domain regeneration (seed Box 1): refine, remove, interpolate, tessellate, smooth, transfer."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .alpha_shape import alpha_tessellation, clipped_tessellation, neighbour_spacing
from .boundary import long_edges, refine_surface
from .cavity import retessellate_region
from .cloud import Cloud
from .delaunay import RemeshError, tetrahedralize
from .particles import (
    boundary_particles,
    edge_lengths,
    insertion_points,
    local_size,
    sliver_removals,
    sliver_repair_points,
    too_close,
)
from .quality import boundary_faces, peel_boundary_slivers, radius_ratio, volumes
from .smoothing import laplacian_smoothing
from .transfer import interpolate_nodal, transfer_cells

__all__ = ["RemeshCriteria", "RemeshReport", "remesh"]


@dataclass(frozen=True)
class RemeshCriteria:
    """When and where particles are added, removed and smoothed (lengths in mm).

    ``h_max``: split the longest edge of elements longer than this; ``refine_field`` /
    ``refine_threshold``: also of elements whose cell value (e.g. plastic work of the last step,
    seed: "plastic dissipation") exceeds the threshold, if their longest edge exceeds
    ``refine_min_edge`` (a split element keeps its work density, so without a floor the
    criterion would refine for ever); ``remove_fraction``: remove interior
    particles closer than this fraction of the local size; ``smooth_field`` /
    ``smooth_threshold``: Laplacian smoothing where the nodal mean of that cell field (ēᵖ)
    reaches the threshold (seed: ēᵖ ≥ 0.5); ``min_quality``: radius ratio below which an
    element counts as a sliver in the report.

    ``refine_boundary``: also split the boundary edges longer than ``h_max`` at their
    Hermite-corrected midpoints (:mod:`pfemx.remesh.boundary`: a curved surface stays curved;
    edges sharper than ``feature_angle`` [deg] stay straight unless ``curve_ridges``), which
    re-triangulates the boundary; off by default, so the boundary surface is kept exactly.
    ``symmetry_planes``: ((n, c), …) planes n·x = c of a symmetric part model (quarter Taylor
    bar), which make the normals of the curved surface at its rim on them exact (mirrored).
    ``reconnect``: False keeps the tessellation when no particle is added, removed or moved.
    ``alpha``: tessellate by the α-shape of the unconstrained Delaunay (R_e < α h_e, h the local
    spacing) instead of the constrained one, so the boundary follows separation, folding and
    contact (seed §2.1); h is the mean distance to the six nearest particles; None keeps the
    boundary surface.
    ``clip`` (with ``alpha`` None): tessellate by the unconstrained Delaunay clipped to the old
    mesh's domain (:func:`~pfemx.remesh.alpha_shape.clipped_tessellation`) — the fallback when
    the boundary surface cannot be recovered; the surface moves by at most its departure from
    Delaunay, and no hole opens where the spacing is graded (as an α-shape's would).
    ``obstacles``: rigid bodies the workpiece must stay out of (tools at the regeneration's time),
    each with ``closest_point(x)`` giving ``gap`` [mm] and outward ``normal``. A new particle
    that falls inside one is moved onto its surface (see :func:`project_out`).
    ``local_passes``: after the first tessellation, the sliver passes of the constrained path
    re-tessellate only the stars of the particles they remove and the cavities of those they
    insert (:mod:`pfemx.remesh.cavity`), the whole cloud only where that fails; False
    re-tessellates the whole cloud every pass.
    ``transfer``: how the new elements get the Gauss-point history — "closest" (the old element
    containing the centroid), "sampled" (volume-weighted over sample points), "nodal" (recovered
    at the particles, then sampled); see :mod:`pfemx.remesh.transfer`.
    """

    h_max: float | None = None
    refine_field: str | None = None
    refine_threshold: float = np.inf
    refine_min_edge: float = 0.0
    remove_fraction: float = 0.3
    smooth_field: str | None = "ep"
    smooth_threshold: float = 0.5
    min_quality: float = 0.05
    refine_boundary: bool = False
    feature_angle: float = 30.0
    curve_ridges: bool = False
    symmetry_planes: tuple = ()
    reconnect: bool = True
    alpha: float | None = None
    clip: bool = False
    obstacles: tuple = ()
    transfer: str = "sampled"
    local_passes: bool = True


@dataclass
class RemeshReport:
    """What a regeneration did: particle bookkeeping, sizes, quality, volume."""

    inserted: int
    removed: int
    smoothed: int
    particles_before: int
    particles_after: int
    cells_before: int
    cells_after: int
    volume_before: float
    volume_after: float
    min_quality: float
    slivers: int
    peeled: int = 0  # boundary slivers removed from the surface (the volume drops by theirs)
    fallback: str | None = None  # set by the caller when this is a fallback: "clipped" or "alpha"
    sliver_passes: int = 0  # re-tessellations of the quality control
    local_passes: int = 0  # of those, done on the changed region only (cavity.py)


def project_out(points: np.ndarray, obstacles) -> tuple[np.ndarray, int]:
    """Move the points that lie inside a rigid obstacle to its surface, x + ⟨−g⟩ n [mm].

    Why: a boundary edge between two particles touching a tool is a chord of the tool's
    curved surface (the tip cylinder), so its midpoint — a new boundary particle — lies inside
    the tool by up to R(1 − cos θ/2); the penalty would then start from a penetration of a
    sizeable fraction of h and throw Newton off. Returns the points and how many moved.
    """
    moved = 0
    points = np.array(points, dtype=float)
    for obstacle in obstacles:
        if len(points) == 0:
            break
        cp = obstacle.closest_point(points)
        inside = cp.gap < 0.0
        if np.any(inside):
            points[inside] -= cp.gap[inside, None] * cp.normal[inside]
            moved += int(inside.sum())
    return points, moved


#: what a cloud's geometry can make numpy, scipy or gmsh raise (a flat or inverted element, an
#: empty selection, a singular matrix): the regeneration failed, and the caller's fallback chain
#: runs. Programming errors (TypeError, AttributeError, NameError) are not caught: they are bugs.
GEOMETRY_ERRORS = (ArithmeticError, LookupError, ValueError)


def remesh(cloud: Cloud, criteria: RemeshCriteria) -> tuple[Cloud, RemeshReport]:
    """Regenerate the tessellation of ``cloud``; the boundary surface is preserved exactly (or, with
    ``criteria.refine_boundary``, refined with new particles on the Hermite curves of its edges).

    Raises only :class:`RemeshError` when the cloud cannot be regenerated (any of
    :data:`GEOMETRY_ERRORS` is reported as one, naming its type)."""
    try:
        return _remesh(cloud, criteria)
    except RemeshError:
        raise
    except GEOMETRY_ERRORS as err:
        raise RemeshError(f"{type(err).__name__}: {err}") from err


def _remesh(cloud: Cloud, criteria: RemeshCriteria) -> tuple[Cloud, RemeshReport]:
    x, cells = cloud.x, cloud.cells
    n0 = len(x)
    src_nodal = cloud.nodal
    on_b = boundary_particles(n0, cells)
    faces = boundary_faces(cells)
    # 0. boundary refinement (optional): new boundary particles n0 … n0 + nb − 1, faces re-triangulated
    bnd_pts, bnd_edges = np.empty((0, 3)), np.empty((0, 2), dtype=np.int64)
    if criteria.refine_boundary and criteria.h_max is not None:
        ref = refine_surface(x, faces, long_edges(x, faces, criteria.h_max), feature_angle=criteria.feature_angle,
                             curve_ridges=criteria.curve_ridges, symmetry_planes=criteria.symmetry_planes)
        bnd_pts, bnd_edges, faces = ref.points, ref.edges, ref.faces
    nb = len(bnd_pts)
    # 1. refine: midpoints of the longest interior edges of flagged elements
    flagged = np.zeros(len(cells), dtype=bool)
    longest = edge_lengths(x, cells).max(axis=1)
    if criteria.h_max is not None:
        flagged |= longest > criteria.h_max
    if criteria.refine_field is not None and criteria.refine_field in cloud.cell_data:
        working = cloud.cell_data[criteria.refine_field].reshape(len(cells), -1)[:, 0] > criteria.refine_threshold
        flagged |= working & (longest > criteria.refine_min_edge)
    new_pts, parents = insertion_points(x, cells, flagged, on_b, return_parents=True)
    if criteria.obstacles:  # new particles start outside the tools (positions only: values follow)
        bnd_pts, _ = project_out(bnd_pts, criteria.obstacles)
        new_pts, _ = project_out(new_pts, criteria.obstacles)
    # 2. remove interior particles too close to others (boundary and fixed particles stay)
    keep_always = on_b | cloud.fixed
    drop = too_close(x, local_size(x, cells), criteria.remove_fraction, keep_always)
    kept = np.flatnonzero(~drop)
    # 3. nodal values: kept particles exactly, inserted ones by the old shape functions (on a
    #    boundary edge these are linear along the edge: the mean of its two ends)
    smooth = criteria.smooth_field is not None and criteria.smooth_field in cloud.cell_data
    nodal_mean = None
    if smooth:  # particles whose surrounding old elements have ēᵖ (nodal mean) above the threshold
        field = cloud.cell_data[criteria.smooth_field].reshape(len(cells), -1)[:, 0]
        nodal_mean = np.bincount(cells.ravel(), weights=np.repeat(field, 4), minlength=n0) / \
            np.maximum(np.bincount(cells.ravel(), minlength=n0), 1)
    # one point location for all values of the inserted particles, walking from their parents
    carried = {**src_nodal, **({" mean": nodal_mean} if smooth else {})}
    ins_vals = interpolate_nodal(x, cells, carried, new_pts, start=parents) if len(new_pts) else \
        {k: v[:0] for k, v in carried.items()}
    new_mean = ins_vals.pop(" mean", None)
    bnd_vals = {k: 0.5 * (v[bnd_edges[:, 0]] + v[bnd_edges[:, 1]]) for k, v in src_nodal.items()}
    if "u" in bnd_vals:  # the total displacement takes up the Hermite offset, so the reference
        # position X = x − u of a new boundary particle is the mean of its edge ends' (a displacement
        # prescribed as a function of X, e.g. simple shear u_x = γ t Y, then acts at the right X)
        bnd_vals["u"] = bnd_vals["u"] + (bnd_pts - 0.5 * (x[bnd_edges[:, 0]] + x[bnd_edges[:, 1]]))
    y = np.vstack([x[kept], bnd_pts, new_pts])
    nodal = {k: np.concatenate([v[kept], bnd_vals[k], ins_vals[k]]) for k, v in src_nodal.items()}
    renumber = np.full(n0 + nb, -1, dtype=np.int64)
    renumber[kept] = np.arange(len(kept))
    renumber[n0:] = len(kept) + np.arange(nb)
    new_faces = renumber[faces]
    n_new = nb + len(new_pts)
    ids = np.concatenate([cloud.ids[kept], cloud.ids.max(initial=-1) + 1 + np.arange(n_new)])
    fixed = np.concatenate([cloud.fixed[kept], np.zeros(n_new, dtype=bool)])
    hot = np.zeros(len(y), dtype=bool)
    if smooth:  # a new particle is hot where the interpolated nodal mean is (boundary ones never move)
        hot = np.concatenate([nodal_mean[kept] >= criteria.smooth_threshold, np.zeros(nb, dtype=bool),
                              new_mean >= criteria.smooth_threshold])
    if not criteria.reconnect and n_new == 0 and len(kept) == n0 and \
            not np.any(hot & ~on_b[kept] & ~fixed):  # nothing to change: keep the mesh as it is
        volume = float(volumes(x, cells).sum())
        q = radius_ratio(x, cells)
        return cloud, RemeshReport(0, 0, 0, n0, n0, len(cells), len(cells), volume, volume, float(q.min()),
                                   int((q < criteria.min_quality).sum()))
    orphan_drops = 0

    def tessellate():
        """Tessellate the current cloud; a boundary particle left only in flat elements (it has
        folded into the plane of a face — the wall, a symmetry plane) is dropped from the cloud
        and the boundary faces are taken from the new tessellation."""
        nonlocal y, nodal, ids, fixed, hot, new_faces, orphan_drops
        if criteria.alpha is not None:
            # the boundary may change; the spacing comes from the particles, not the old
            # elements (which stretch across a separation)
            return alpha_tessellation(y, criteria.alpha, neighbour_spacing(y))
        if criteria.clip:
            return clipped_tessellation(y, x, cells)
        cells_, orphan = tetrahedralize(y, new_faces, orphans="return")
        if np.any(orphan):
            if np.any(fixed[orphan]):
                raise RemeshError("a probe or point-region particle lies in flat elements only")
            keep = ~orphan
            ren = np.full(len(y), -1, dtype=np.int64)
            ren[keep] = np.arange(int(keep.sum()))
            y, ids, fixed, hot = y[keep], ids[keep], fixed[keep], hot[keep]
            nodal = {k: v[keep] for k, v in nodal.items()}
            cells_ = ren[cells_]
            new_faces = boundary_faces(cells_)
            orphan_drops += int(orphan.sum())
        return cells_

    # 4. tessellation
    new_cells = tessellate()
    # 5. smoothing in plastic zones, values re-interpolated at the moved positions
    smoothed = 0
    movable = hot & ~boundary_particles(len(y), new_cells) & ~fixed
    if smooth and np.any(movable):
        z = laplacian_smoothing(y, new_cells, movable)
        moved = np.flatnonzero(np.any(z != y, axis=1))
        if len(moved):
            vals = interpolate_nodal(x, cells, src_nodal, z[moved])
            for k in nodal:
                nodal[k][moved] = vals[k]
            y, smoothed = z, len(moved)
            new_cells = tessellate()  # reconnect the smoothed cloud (Delaunay)
    # 6. quality control. A sliver with a removable interior particle loses one (the one in the
    #    most slivers); a sliver without one (four boundary particles, or interior particles that
    #    are repair particles or fixed) gets a new particle inside its circumsphere
    #    (sliver_repair_points: Delaunay refinement); repeated until none is left, since each
    #    re-tessellation may make new slivers. A repair particle is never removed again: that
    #    would reopen the hole it filled and the passes would cycle. What is left of boundary
    #    slivers is peeled off the surface (flat elements rejected, seed §2.5); anything left
    #    after that, worse than the old mesh, is an error — the next step would fail on it
    #    whatever its size.
    sliver_drops = repairs = sliver_passes = local_passes = 0
    SLIVER_PASSES = 12  # re-tessellations before it gives up
    repair_ids = np.empty(0, dtype=ids.dtype)  # particles inserted by this quality control
    next_id = int(ids.max(initial=-1)) + 1  # fresh ids: never one of a particle removed here
    best, stalled = (np.inf, 0.0), 0
    q = None  # radius ratios of new_cells, kept up to date where the cells are known
    for _ in range(SLIVER_PASSES):
        q = radius_ratio(y, new_cells) if q is None else q
        bad = q < criteria.min_quality
        if not np.any(bad):
            break
        # what is left where three passes in a row improved neither the number of slivers nor
        # the worst one is forced (a body thinner than its spacing): stop repairing it
        now = (int(bad.sum()), float(q.min()))
        stalled = 0 if (now[0] < best[0] or now[1] > best[1]) else stalled + 1
        best = (min(best[0], now[0]), max(best[1], now[1]))
        if stalled >= 3:
            break
        # (by id: tessellate() may drop orphaned particles)
        removable = ~boundary_particles(len(y), new_cells) & ~fixed & ~np.isin(ids, repair_ids)
        cand = sliver_removals(new_cells, bad, removable)
        gone = np.zeros(len(y), dtype=bool)
        gone[cand] = True
        # the cavity estimate of an insertion holds only where no particle is removed
        star = gone[new_cells].any(axis=1)
        pts = sliver_repair_points(y, new_cells, bad & ~star, q_target=criteria.min_quality, avoid=star)
        if len(cand) == 0 and len(pts) == 0:
            break
        local = None  # the constrained path changes only the stars and cavities (cavity.py)
        if criteria.local_passes and criteria.alpha is None and not criteria.clip:
            try:
                local, unchanged = retessellate_region(y, new_cells, gone, pts, also=bad)
                local_passes += 1
            except RemeshError:  # (e.g. a region around a boundary sliver): the whole cloud
                local = None
        if len(pts):
            vals = interpolate_nodal(x, cells, src_nodal, pts)
            y = np.vstack([y, pts])
            nodal = {k: np.concatenate([v, vals[k]]) for k, v in nodal.items()}
            new_ids = next_id + np.arange(len(pts), dtype=ids.dtype)
            next_id += len(pts)
            ids, repair_ids = np.concatenate([ids, new_ids]), np.concatenate([repair_ids, new_ids])
            fixed = np.concatenate([fixed, np.zeros(len(pts), dtype=bool)])
            hot = np.concatenate([hot, np.zeros(len(pts), dtype=bool)])
            repairs += len(pts)
        keep = np.ones(len(y), dtype=bool)
        keep[cand] = False
        ren = np.full(len(y), -1, dtype=np.int64)
        ren[keep] = np.arange(int(keep.sum()))
        y, ids, fixed, hot = y[keep], ids[keep], fixed[keep], hot[keep]
        nodal = {k: v[keep] for k, v in nodal.items()}
        new_faces = ren[new_faces]
        if local is not None:  # only the region's elements are new
            new_cells = local
            q = np.concatenate([q[unchanged], radius_ratio(y, local[int(unchanged.sum()):])])
        else:
            new_cells, q = tessellate(), None
        sliver_drops += len(cand)
        sliver_passes += 1
    new_cells, peeled = peel_boundary_slivers(y, new_cells, criteria.min_quality,
                                              thin=criteria.clip and criteria.alpha is None)
    q = radius_ratio(y, new_cells) if (q is None or peeled or len(q) != len(new_cells)) else q
    # what is left is forced by the kept boundary (a body thinner than its spacing there: a rim
    # folded onto the wall) or beyond the repair; it is kept, and reported, only where the old
    # mesh — the caller's alternative, on which the last step converged — was as bad
    worse = np.any(q < criteria.min_quality)
    q_old = float(radius_ratio(x, cells).min()) if (worse and len(cells)) else np.inf
    if worse and q.min() < q_old * (1.0 - 1e-9):  # (the same sliver, renumbered)
        worst = int(np.argmin(q))
        n_b = int(boundary_particles(len(y), new_cells)[new_cells[worst]].sum())
        raise RemeshError(
            f"sliver control: {int((q < criteria.min_quality).sum())} elements keep a radius ratio below "
            f"min_quality = {criteria.min_quality:g} after repair (≤ {SLIVER_PASSES} passes) and peeling, the worst "
            f"{q[worst]:.2e} (old mesh: {q_old:.2e}; {n_b} of its 4 particles on the boundary, centroid "
            f"{np.array2string(y[new_cells[worst]].mean(axis=0), precision=4)} mm)")
    # 7. Gauss-point history by the chosen transfer rule
    cell_data = transfer_cells(x, cells, cloud.cell_data, y, new_cells, criteria.transfer)
    report = RemeshReport(
        inserted=n_new + repairs, removed=int(drop.sum()) + sliver_drops + orphan_drops, smoothed=smoothed, particles_before=n0,
        particles_after=len(y), cells_before=len(cells), cells_after=len(new_cells),
        volume_before=float(volumes(x, cells).sum()), volume_after=float(volumes(y, new_cells).sum()),
        min_quality=float(q.min()), slivers=int((q < criteria.min_quality).sum()), peeled=peeled,
        sliver_passes=sliver_passes, local_passes=local_passes)
    return Cloud(y, new_cells, nodal, cell_data, ids, fixed), report
