"""α-shape regeneration: the boundary follows the particles when the body separates (seed §2.1)."""

import numpy as np
import pytest

from pfemx.remesh import Cloud, RemeshCriteria, remesh, tetrahedralize
from pfemx.remesh.alpha_shape import alpha_tessellation, components
from pfemx.remesh.quality import boundary_faces, volumes

# tier (tests/conftest.py): no DOLFINx model is built, no scene is run
pytestmark = pytest.mark.unit


def _bar(rng, n=4, height=2):
    """Jittered grid of [0, 1]² × [0, height] (n per mm), constrained-Delaunay tessellated."""
    g = np.linspace(0, 1, n + 1)
    gz = np.linspace(0, height, height * n + 1)
    x = np.stack(np.meshgrid(g, g, gz, indexing="ij"), axis=-1).reshape(-1, 3)
    hi = np.array([1.0, 1.0, height])
    interior = np.all((x > 1e-9) & (x < hi - 1e-9), axis=1)
    x[interior] += rng.uniform(-0.12, 0.12, (int(interior.sum()), 3)) / n
    from scipy.spatial import Delaunay

    faces = boundary_faces(np.asarray(Delaunay(x).simplices, dtype=np.int64))
    return Cloud(x, tetrahedralize(x, faces))


def _separated(gap=0.6):
    cloud = _bar(np.random.default_rng(1))
    x = cloud.x.copy()
    x[x[:, 2] > 1.1, 2] += gap  # the upper half flies off (split between grid layers 1.0 and 1.25)
    cloud.x = x
    cloud.nodal["u"] = np.where(x[:, 2:3] > 1.1 + gap, gap, 0.0) * np.array([0.0, 0.0, 1.0])
    return cloud


def test_alpha_regeneration_separates_the_bodies():
    cloud = _separated()
    crit = RemeshCriteria(h_max=None, remove_fraction=0.0, smooth_field=None, alpha=1.5)
    new, rep = remesh(cloud, crit)
    assert rep.particles_after == rep.particles_before + rep.inserted - rep.removed
    label = components(new.n_particles, new.cells)
    assert len(np.unique(label)) == 2 and label.min() >= 0  # two bodies, no particle lost
    zc = new.x[new.cells][:, :, 2]
    assert not np.any((zc.min(axis=1) < 1.1) & (zc.max(axis=1) > 1.7))  # no tet spans the gap
    v = volumes(new.x, new.cells)
    assert v.min() > 0
    # the blocks keep their volumes — 1 mm³ below the gap (grid layers z ≤ 1, jittered top
    # surface) and 0.75 mm³ above (layers 1.25 … 2): the α-shape loses only surface slivers
    assert v.sum() == pytest.approx(1.75, rel=0.03)
    kept = np.isin(cloud.ids, new.ids)
    np.testing.assert_array_equal(new.nodal["u"][: kept.sum()], cloud.nodal["u"][kept])  # carried exactly


def test_constrained_regeneration_keeps_the_old_boundary():
    # the contrast that makes the test above meaningful: without α the bridge stays
    cloud = _separated()
    new, _ = remesh(cloud, RemeshCriteria(h_max=None, remove_fraction=0.0, smooth_field=None))
    assert len(np.unique(components(new.n_particles, new.cells))) == 1
    assert volumes(new.x, new.cells).sum() > 2.5


def test_alpha_tessellation_keeps_a_stray_particle():
    cloud = _bar(np.random.default_rng(2), height=1)
    x = np.vstack([cloud.x, [[0.5, 0.5, 1.3]]])  # a particle 0.3 mm above the top face
    h = np.full(len(x), 0.25)
    tets = alpha_tessellation(x, 1.3, h)
    used = np.zeros(len(x), dtype=bool)
    used[tets.ravel()] = True
    assert used.all()  # rescued by its best incident tetrahedron, not lost
    assert np.sum(np.any(tets == len(x) - 1, axis=1)) >= 1
    assert volumes(x, tets).min() > 0


def _graded_cube(rng, n=6, extra=300):
    """Jittered n-grid cube [0, 1]³ tessellated, plus ``extra`` particles crowded into the corner
    box [0.55, 0.8]³: the spacing drops by ~4× there, as after plastic-work insertion."""
    cloud = _bar(rng, n=n, height=1)
    fine = rng.uniform(0.55, 0.8, (extra, 3))
    return cloud, np.vstack([cloud.x, fine])


def test_alpha_shape_opens_holes_in_a_graded_cloud_and_clipping_does_not():
    from pfemx.remesh.alpha_shape import clipped_tessellation, neighbour_spacing
    from pfemx.remesh.quality import non_manifold_edges

    cloud, y = _graded_cube(np.random.default_rng(0))
    holes = alpha_tessellation(y, 1.6, neighbour_spacing(y))
    # the contrast: at the edge of the crowded box the grading tets fail R_e < α h_e
    assert len(non_manifold_edges(boundary_faces(holes))) > 0
    assert volumes(y, holes).sum() < 1.0 - 1e-3
    tets = clipped_tessellation(y, cloud.x, cloud.cells)
    assert volumes(y, tets).min() > 0
    assert volumes(y, tets).sum() == pytest.approx(1.0, rel=1e-12)  # a convex old domain is kept whole
    assert len(non_manifold_edges(boundary_faces(tets))) == 0
    used = np.zeros(len(y), dtype=bool)
    used[tets.ravel()] = True
    assert used.all()


def _two_cubes_on_an_edge():
    """Two tessellated unit cubes touching along the edge x = y = 1: a boundary surface where
    two sheets meet (each of that edge's segments is in four boundary faces)."""
    a = _bar(np.random.default_rng(3), n=4, height=1)
    x = np.vstack([a.x, a.x + [1.0, 1.0, 0.0]])
    x, inv = np.unique(np.round(x, 12), axis=0, return_inverse=True)
    cells = inv.ravel()[np.vstack([a.cells, a.cells + len(a.x)])]
    return Cloud(x, cells)


def test_clipped_regeneration_closes_two_sheets_touching_along_an_edge():
    from dataclasses import replace

    from pfemx.remesh import RemeshError
    from pfemx.remesh.quality import non_manifold_edges

    cloud = _two_cubes_on_an_edge()
    assert len(non_manifold_edges(boundary_faces(cloud.cells))) == 4  # the 4 segments of the edge
    crit = RemeshCriteria(h_max=None, remove_fraction=0.0, smooth_field=None)
    with pytest.raises(RemeshError, match="2-manifold"):  # HXT cannot recover such a surface
        remesh(cloud, crit)
    new, rep = remesh(cloud, replace(crit, clip=True))
    assert len(non_manifold_edges(boundary_faces(new.cells))) == 0
    v = volumes(new.x, new.cells)
    assert v.min() > 0
    # the Delaunay tets added around the edge fill a wedge of the gap only: one grid cell wide
    assert 2.0 < v.sum() < 2.0 + 0.25**2
    # sliver control may drop interior particles of wedge slivers: the books still balance
    assert rep.particles_after == rep.particles_before + rep.inserted - rep.removed
    assert np.isin(new.ids, cloud.ids).all()


def test_clipping_fills_a_small_enclosed_cavity():
    """An old mesh with a bubble of a few tets inside (what an α-shape opens in a graded zone)
    comes back whole: a solid does not grow voids, and a bubble that later touches the surface
    pinches it."""
    from pfemx.remesh.alpha_shape import clipped_tessellation
    from pfemx.remesh.transfer import face_neighbours

    cloud = _bar(np.random.default_rng(4), n=5, height=1)
    c = cloud.x[cloud.cells].mean(axis=1)
    centre = int(np.argmin(np.linalg.norm(c - 0.5, axis=1)))
    bubble = np.r_[centre, face_neighbours(cloud.cells)[centre]]  # a tet and its four neighbours
    assert np.all(bubble >= 0)
    holed = np.delete(cloud.cells, bubble, axis=0)
    assert volumes(cloud.x, holed).sum() < 1.0 - 1e-4
    tets = clipped_tessellation(cloud.x, cloud.x, holed)
    assert volumes(cloud.x, tets).sum() == pytest.approx(1.0, rel=1e-12)
    # a larger void is a feature of the body, not a bubble: kept
    kept = clipped_tessellation(cloud.x, cloud.x, holed, cavity_cells=2)
    assert volumes(cloud.x, kept).sum() < 1.0 - 1e-4
