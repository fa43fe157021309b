"""The size field of the regeneration (pfemx.remesh.sizing) and the Zienkiewicz–Zhu removal
(pfemx.remesh.estimator) on small arrays: the field's values against the formula, the grading
bound against its closed form on a chain, insertion until the field is reached, removal where it
grows, the recovery exact on a linear field and the estimator's verdict on a kinked one; and the
[remesh] keys' errors. Lengths in mm, plastic work per volume in MPa."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scenes import CUTTER, cube, scene
from test_remesh import structured

from pfemx.remesh import Cloud, RemeshCriteria, remesh, stages
from pfemx.remesh.estimator import field_values, patch_errors, recover, zz_removals
from pfemx.remesh.particles import boundary_particles, edge_lengths, local_size
from pfemx.remesh.quality import EDGES, boundary_faces
from pfemx.remesh.sizing import (
    SizeField,
    edge_distance,
    grading_limit,
    long_surface_edges,
    mesh_edges,
    metric,
    size_at_particles,
    size_insertion_points,
    splittable_edges,
)
from pfemx.scene import SceneError
from pfemx.tools.geometry import CuttingTool

# tier (tests/conftest.py): no DOLFINx model is built, no scene is run
pytestmark = pytest.mark.unit

#: a tool whose tip cylinder (axis along z through (1, 1), R = 0.1) touches the corner edge x = y = 1 of the unit cube
TOOL = CuttingTool(radius=0.1, rake_angle=0.0, flank_angle=7.0, tip=(1.1, 1.1, 0.5),
                   cutting_direction=(-1.0, 0.0, 0.0), feed_direction=(0.0, 1.0, 0.0))


def tip_distance(x: np.ndarray) -> np.ndarray:
    """Distance [mm] of x to the tip cylinder of :data:`TOOL`, by hand: ⟨‖(x, y) − (1.1, 1.1)‖ − 0.1⟩."""
    return np.maximum(np.hypot(x[:, 0] - 1.1, x[:, 1] - 1.1) - 0.1, 0.0)


# --- the field ------------------------------------------------------------------------------

def test_edge_distance_is_the_distance_to_the_tip_cylinder():
    rng = np.random.default_rng(1)
    x = rng.uniform(-1.0, 2.0, (200, 3))
    np.testing.assert_allclose(edge_distance(x, (TOOL,)), tip_distance(x), rtol=0, atol=1e-14)
    wide = dataclasses.replace(TOOL, width=0.4)  # beyond the width: the distance to the cylinder's rim
    beyond = np.maximum(np.abs(x[:, 2] - 0.5) - 0.2, 0.0)
    np.testing.assert_allclose(edge_distance(x, (wide,)), np.hypot(tip_distance(x), beyond), atol=1e-14)
    assert np.all(np.isinf(edge_distance(x, ())))  # no edge: no distance


def test_size_field_is_the_formula_where_the_grading_does_not_bind():
    x, tets = structured(6)
    spec = SizeField(edge=0.05, far=0.3, slope=0.4, grading=1e6)  # a slope below γ − 1: grading inactive
    h = size_at_particles(x, tets, {}, (TOOL,), spec)
    np.testing.assert_allclose(h, np.clip(0.05 + 0.4 * tip_distance(x), 0.05, 0.3), rtol=1e-14)
    # the zone: particles of elements whose last-step plastic work exceeds the threshold get h_zone
    work = np.where(x[tets].mean(axis=1)[:, 0] < 0.3, 80.0, 1.0)
    zoned = SizeField(edge=0.05, far=0.3, slope=0.4, grading=1e6, zone=0.08, work=50.0)
    hz = size_at_particles(x, tets, {"work": work}, (TOOL,), zoned)
    hot = np.zeros(len(x), dtype=bool)
    hot[tets[work > 50.0].ravel()] = True
    np.testing.assert_allclose(hz, np.where(hot, np.minimum(h, 0.08), h), rtol=1e-14)
    assert hot.sum() > 20 and np.all(hz[hot] == 0.08)


def test_grading_limit_on_a_chain_is_the_cone_from_the_smallest_size():
    # points on a line, one small size at x0: h_i = min(h_raw, h0 + (γ − 1)|x_i − x0|), exactly
    s = np.sort(np.random.default_rng(2).uniform(0.0, 1.0, 40))
    x = np.column_stack([s, np.zeros(40), np.zeros(40)])
    edges = np.column_stack([np.arange(39), np.arange(1, 40)])
    raw = np.full(40, 0.5)
    raw[17] = 0.01
    h = grading_limit(x, edges, raw, 1.5)
    np.testing.assert_allclose(h, np.minimum(0.5, 0.01 + 0.5 * np.abs(s - s[17])), rtol=1e-12)


def test_graded_field_keeps_the_lipschitz_bound_on_every_edge():
    x, tets = structured(6)
    rng = np.random.default_rng(3)
    raw = rng.uniform(0.02, 0.4, len(x))
    h = grading_limit(x, mesh_edges(tets), raw, 1.3)
    e = mesh_edges(tets)
    L = np.linalg.norm(x[e[:, 1]] - x[e[:, 0]], axis=1)
    assert np.all(h <= raw)
    assert np.all(np.abs(h[e[:, 0]] - h[e[:, 1]]) <= 0.3 * L * (1 + 1e-12))
    # the largest such field: every particle is at the bound of some neighbour or at its raw value
    tight = np.isclose(h, raw, rtol=1e-12)
    for a, b in ((0, 1), (1, 0)):
        np.logical_or.at(tight, e[:, a], np.isclose(h[e[:, a]], h[e[:, b]] + 0.3 * L, rtol=1e-12))
    assert np.all(tight)


# --- insertion and removal ------------------------------------------------------------------

def criteria(spec: SizeField, **kw) -> RemeshCriteria:
    return RemeshCriteria(size=spec, obstacles=(TOOL,), smooth_field=None, refine_boundary=True, **kw)


def test_insertion_reaches_the_size_field():
    # from h = 0.25 to 0.06 at the tool edge: regenerate until nothing is inserted (4 passes);
    # then no edge of the mesh is longer than c h at its midpoint (h interpolated from the ends)
    # with c = 1 — the insertion's own criterion, now met by the reconnected mesh too — and the
    # mesh is finer at the edge than far from it
    x, tets = structured(4)
    cloud = Cloud(x, tets)
    spec = SizeField(edge=0.06, far=0.3, slope=0.5)
    for _ in range(8):
        cloud, report = remesh(cloud, criteria(spec))
        if report.inserted == 0:
            break
    assert report.inserted == 0
    h = size_at_particles(cloud.x, cloud.cells, {}, (TOOL,), spec)
    e = mesh_edges(cloud.cells)
    L = np.linalg.norm(cloud.x[e[:, 1]] - cloud.x[e[:, 0]], axis=1)
    ratio = L / (0.5 * (h[e[:, 0]] + h[e[:, 1]]))
    assert ratio.max() < 1.0
    d = tip_distance(cloud.x)
    size = local_size(cloud.x, cloud.cells)
    assert np.median(size[d < 0.1]) < 0.5 * np.median(size[d > 0.8])


def test_splittable_edges_are_the_edges_off_the_surface():
    x, tets = structured(2)
    ok = splittable_edges(tets, boundary_faces(tets), len(x))
    mid = 0.5 * (x[tets[:, EDGES[:, 0]]] + x[tets[:, EDGES[:, 1]]])
    on_surface = np.any((mid < 1e-12) | (mid > 1 - 1e-12), axis=2)  # a unit cube's surface
    np.testing.assert_array_equal(ok, ~on_surface)


def test_removal_coarsens_where_the_field_grows():
    # a mesh at h ≈ 0.08 where the field asks for 0.5: the interior particles closer than
    # remove_fraction × h = 0.15 go, except where both of a close pair are on the boundary
    x, tets = structured(12)
    cloud = Cloud(x, tets)
    spec = SizeField(edge=None, far=0.5)
    src = stages.Source(cloud, criteria(spec, remove_fraction=0.3), boundary_particles(len(x), tets),
                        boundary_faces(tets), {}, stages.size_field(cloud, criteria(spec)))
    np.testing.assert_allclose(src.h, 0.5)
    work, _, removed = stages.remove(stages.start(src)[0], src.faces, src)
    assert removed > 0.5 * (~src.on_boundary).sum()
    kept = work.x
    from scipy.spatial import cKDTree

    close = cKDTree(kept).query_pairs(0.15, output_type="ndarray")
    on_b = np.isin(work.ids, cloud.ids[src.on_boundary])
    assert np.all(on_b[close[:, 0]] & on_b[close[:, 1]])
    # the same mesh under the old rule (local size, no field) loses nothing
    plain = stages.Source(cloud, RemeshCriteria(smooth_field=None), src.on_boundary, src.faces, {})
    assert stages.remove(stages.start(plain)[0], plain.faces, plain)[2] == 0


# --- the error estimator --------------------------------------------------------------------

def jittered(n=6, seed=4):
    """A Kuhn cube mesh with its interior particles moved by up to 0.2 of a step."""
    x, tets = structured(n)
    interior = ~boundary_particles(len(x), tets)
    x[interior] += 0.2 / n * np.random.default_rng(seed).uniform(-1, 1, (interior.sum(), 3))
    return x, tets


def test_recovery_is_exact_for_a_linear_field_and_its_error_zero():
    x, tets = jittered()
    g = np.array([0.3, -0.2, 0.7])
    values = 1.0 + x[tets].mean(axis=1) @ g  # a linear field sampled at the centroids
    star = recover(x, tets, values)
    np.testing.assert_allclose(star, 1.0 + x @ g, rtol=0, atol=1e-10)
    err, mean = patch_errors(x, tets, values)
    assert err.max() < 1e-10 and mean.max() < 1e-10
    interior = ~boundary_particles(len(x), tets)
    gone = zz_removals(x, tets, values, 0.02, interior, np.ones(len(x), dtype=bool))
    # removable everywhere inside: an independent set of the interior particles, none on the boundary
    assert gone.sum() > 0.1 * interior.sum() and not np.any(gone & ~interior)
    e = mesh_edges(tets)
    assert not np.any(gone[e[:, 0]] & gone[e[:, 1]])
    # and maximal: every interior particle left has a removed neighbour
    near = np.zeros(len(x), dtype=bool)
    near[e[gone[e[:, 0]], 1]] = True
    near[e[gone[e[:, 1]], 0]] = True
    assert np.all(near[interior & ~gone])


def test_a_kinked_field_is_not_removable_at_the_kink():
    # ēᵖ = |x − 0.5| (a kink on the grid plane x = 0.5): the linear fit across the kink misses,
    # the particles on it have patch errors far above 2 %, those two layers away none
    x, tets = structured(8)
    values = np.abs(x[tets].mean(axis=1)[:, 0] - 0.5)
    _, mean = patch_errors(x, tets, values)
    interior = ~boundary_particles(len(x), tets)
    on_kink = interior & np.isclose(x[:, 0], 0.5)
    away = interior & (np.abs(x[:, 0] - 0.5) > 0.2)
    assert mean[on_kink].min() > 0.1
    assert mean[away].max() < 1e-10
    gone = zz_removals(x, tets, values, 0.02, interior, np.ones(len(x), dtype=bool))
    assert not np.any(gone[on_kink]) and np.any(gone[away])


def test_isochoric_stress_norm_of_an_isochoric_stretch():
    # bᵉ = J^(2/3) diag(λ², 1/λ, 1/λ): dev b̄ᵉ = (λ² − 1/λ)/3 diag(2, −1, −1), norm √(2/3) (λ² − 1/λ)
    lam, J = 1.3, 0.9
    b = J ** (2 / 3) * np.diag([lam**2, 1 / lam, 1 / lam])
    v = field_values({"b": np.stack([b.ravel(), np.eye(3).ravel()]), "J": np.array([J, 1.0])}, "stress", 2)
    np.testing.assert_allclose(v, [np.sqrt(2 / 3) * (lam**2 - 1 / lam), 0.0], atol=1e-14)
    assert field_values({}, "ep", 2) is None


def test_the_estimator_removes_where_the_mesh_is_finer_than_the_field():
    # the regeneration's removal with zz_field: on a linear ēᵖ and a field of twice the mesh size
    # interior particles go, no two neighbours; with the field at the mesh size none does
    x, tets = jittered(8)
    cloud = Cloud(x, tets, {}, {"ep": 0.1 + x[tets].mean(axis=1) @ np.array([0.5, 0.2, 0.1])})
    on_b = boundary_particles(len(x), tets)
    hbar = float(local_size(x, tets).max())
    for far, expect in ((2.05 * hbar, True), (1.5 * hbar, False)):
        c = RemeshCriteria(size=SizeField(edge=None, far=far), smooth_field=None, zz_field="ep", remove_fraction=0.0)
        src = stages.Source(cloud, c, on_b, boundary_faces(tets), {}, stages.size_field(cloud, c))
        gone = stages._zz_drop(src, on_b, np.zeros(len(x), dtype=bool))
        assert np.any(gone) == expect and not np.any(gone & on_b)
        e = mesh_edges(tets)
        assert not np.any(gone[e[:, 0]] & gone[e[:, 1]])
    assert edge_lengths(x, tets).max() < 2.05 * hbar * 2  # (the meaning of hbar: a mean edge)


# --- scene keys -----------------------------------------------------------------------------

def _remesh_scene(**keys):
    d = cube((2, 2, 2), contact={"tool": [dict(CUTTER)]}, remesh=keys)
    d["formulation"]["kinematics"] = "finite"
    return d


def test_scene_size_keys_are_read_and_default_off():
    r = scene(_remesh_scene()).remesh
    assert r.size_edge is None and r.size_zone is None and r.zz_field is None
    r = scene(_remesh_scene(size_edge=0.01, size_zone=0.02, size_work=10.0, zz_field="stress")).remesh
    assert (r.size_edge, r.size_zone, r.size_work, r.zz_field, r.zz_tolerance) == (0.01, 0.02, 10.0, "stress", 0.02)


@pytest.mark.parametrize("keys, match", [
    ({"size_grading": 1.0}, r"remesh\.size_grading.*must be > 1"),
    ({"size_zone": 0.01}, r"remesh\.size_zone.*needs remesh\.size_work"),
    ({"size_edge": -0.01}, r"remesh\.size_edge.*must be > 0"),
    ({"size_edge": 0.5, "size_far": 0.1}, r"remesh\.size_edge.*at most size_far"),
    ({"zz_field": "sigma"}, r"remesh\.zz_field.*expected one of \['ep', 'stress'\]"),
])
def test_scene_size_keys_refuse_bad_values(keys, match):
    with pytest.raises(SceneError, match=match):
        scene(_remesh_scene(**keys))


def test_size_edge_needs_a_tool():
    d = _remesh_scene(size_edge=0.01)
    del d["contact"]
    with pytest.raises(SceneError, match=r"remesh\.size_edge.*needs a cutting tool"):
        scene(d)


def test_profile_lengths_refine_a_slab_in_its_plane_only():
    # a slab one element thick (z ∈ [0, 0.25]) under a tool whose edge runs along z: with the
    # profile metric no interior edge is split (all cross the width) and the surface edges split
    # are those of the two faces z = 0 and z = W, in their plane
    x, tets = structured(4)
    x[:, 2] *= 0.25
    keep = np.all(x[tets][:, :, 2] <= 0.0625 + 1e-12, axis=1)
    tets = tets[keep]
    used = np.unique(tets)
    ren = np.full(len(x), -1)
    ren[used] = np.arange(len(used))
    x, tets = x[used], ren[tets]
    faces = boundary_faces(tets)
    spec = SizeField(edge=0.02, far=0.3, profile=True)
    h = size_at_particles(x, tets, {}, (TOOL,), spec)
    P = metric((TOOL,), True)
    pts, _ = size_insertion_points(x, tets, h, splittable_edges(tets, faces, len(x)), P)
    assert len(pts) == 0
    e = long_surface_edges(x, faces, h, P)
    assert len(e) > 0 and np.all(x[e[:, 0], 2] == x[e[:, 1], 2])
    # without the profile metric the edges across the width are split too
    free = SizeField(edge=0.02, far=0.3)
    h3 = size_at_particles(x, tets, {}, (TOOL,), free)
    pts3, _ = size_insertion_points(x, tets, h3, splittable_edges(tets, faces, len(x)))
    assert len(pts3) > 0 and np.all((pts3[:, 2] > 0) & (pts3[:, 2] < 0.0625))
