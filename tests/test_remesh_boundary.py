"""Boundary refinement with Hermite-corrected insertion, and the α-shape (seed §2.5, Box 1)."""

import gmsh
import numpy as np
import pytest
from scipy.spatial import ConvexHull, cKDTree

from pfemx.remesh import Cloud, RemeshCriteria, remesh
from pfemx.remesh.alpha_shape import alpha_shape, circumradius, components
from pfemx.remesh.boundary import long_edges, refine_surface, surface_edges
from pfemx.remesh.particles import boundary_particles
from pfemx.remesh.quality import boundary_faces, volumes

# tier (tests/conftest.py): no DOLFINx model is built, no scene is run
pytestmark = pytest.mark.unit

SPHERE_VOLUME = 4.0 * np.pi / 3.0


def gmsh_mesh(build, size):
    """Tetrahedral mesh (positions, positively oriented tets) of the OCC solid made by ``build()``."""
    gmsh.initialize(interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        build()
        gmsh.model.occ.synchronize()
        gmsh.option.setNumber("Mesh.MeshSizeMax", size)
        gmsh.model.mesh.generate(3)
        tags, X, _ = gmsh.model.mesh.getNodes()
        _, _, nodes = gmsh.model.mesh.getElements(3)
    finally:
        gmsh.finalize()
    index = np.full(int(tags.max()) + 1, -1)
    index[tags] = np.arange(len(tags))
    T = index[nodes[0].astype(np.int64).reshape(-1, 4)]
    used = np.unique(T)  # drop geometry-only nodes that no tet uses
    renum = np.full(len(tags), -1)
    renum[used] = np.arange(len(used))
    X, T = X.reshape(-1, 3)[used], renum[T]
    v = volumes(X, T)
    T[v < 0] = T[v < 0][:, [0, 2, 1, 3]]
    return X, T


@pytest.fixture(scope="module")
def sphere():
    return gmsh_mesh(lambda: gmsh.model.occ.addSphere(0, 0, 0, 1.0), 0.3)


@pytest.fixture(scope="module")
def box():
    return gmsh_mesh(lambda: gmsh.model.occ.addBox(0, 0, 0, 2.0, 1.0, 1.0), 0.35)


R_CYL, L_CYL = 1.0, 2.0


@pytest.fixture(scope="module")
def quarter_cylinder():
    """Quarter of a Taylor bar: cylinder r ≤ 1, 0 ≤ z ≤ 2 cut by the symmetry planes x = 0, y = 0."""
    def build():
        c = gmsh.model.occ.addCylinder(0, 0, 0, 0, 0, L_CYL, R_CYL)
        b = gmsh.model.occ.addBox(0, 0, 0, 2 * R_CYL, 2 * R_CYL, L_CYL)
        gmsh.model.occ.intersect([(3, c)], [(3, b)])
    return gmsh_mesh(build, 0.3)


def enclosed_volume(x, faces):
    """Volume inside a closed outward-oriented surface, Σ a·(b × c)/6 (divergence theorem)."""
    p = x[faces]
    return float(np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2])).sum() / 6.0)


def assert_closed_and_oriented(faces):
    """Every edge in two faces, traversed once each way (a consistently oriented closed surface)."""
    assert np.all(surface_edges(faces).count == 2)
    directed = faces[:, [[0, 1], [1, 2], [2, 0]]].reshape(-1, 2)
    assert len(np.unique(directed, axis=0)) == len(directed)


def plane_deviation(x, faces, planes):
    """(m,) for each face, the smallest over ``planes`` (axis j, value c) of max |x_j − c| at its vertices."""
    p = x[faces]
    return np.min([np.abs(p[:, :, j] - c).max(axis=1) for j, c in planes], axis=0)


def radial(p):
    return np.hypot(p[..., 0], p[..., 1])


# --- Hermite boundary insertion -------------------------------------------------------------------

def test_sphere_keeps_its_radius_under_repeated_refinement(sphere):
    X, T = sphere
    # v = x shows how new boundary values are interpolated; u = x/2 is a displacement from the
    # reference position x − u = v/2, which every particle, old or new, must keep
    cloud = Cloud(X, T, nodal={"v": X.copy(), "u": 0.5 * X})
    volume = volumes(X, T).sum()
    assert volume < SPHERE_VOLUME
    for h in (0.3, 0.25, 0.2):
        old_max_id = cloud.ids.max()
        new, rep = remesh(cloud, RemeshCriteria(h_max=h, refine_boundary=True, smooth_field=None))
        on_b = boundary_particles(new.n_particles, new.cells)
        assert on_b.sum() > boundary_particles(cloud.n_particles, cloud.cells).sum()  # boundary refined
        # acceptance: every boundary particle within 0.5 % of h of the radius
        assert np.abs(np.linalg.norm(new.x[on_b], axis=1) - 1.0).max() < 0.005 * h
        assert np.all(volumes(new.x, new.cells) > 0)
        assert rep.particles_after == rep.particles_before + rep.inserted - rep.removed == new.n_particles
        assert len(np.unique(new.ids)) == new.n_particles
        assert rep.slivers == 0
        # the volume grows towards the sphere's, never past it
        assert volume < rep.volume_after < SPHERE_VOLUME
        assert rep.volume_after == pytest.approx(volumes(new.x, new.cells).sum(), rel=1e-14)
        volume = rep.volume_after
        # new boundary particles carry the mean of their edge's ends (first round, v = x: the chord
        # midpoint, inside the sphere) ...
        fresh = on_b & (new.ids > old_max_id)
        u = new.nodal["v"][fresh]
        assert np.all(np.linalg.norm(u, axis=1) < 1.0 - 0.01 * h**2)
        old_u = cloud.nodal["v"][boundary_particles(cloud.n_particles, cloud.cells)]
        tree = cKDTree(old_u)
        _, near = tree.query(u, k=8)  # the edge's ends are among the nearest old boundary particles
        gap, _ = tree.query(2.0 * u[:, None, :] - old_u[near])  # u = (u_a + u_b)/2 ⇔ 2u − u_a = u_b
        assert np.all(gap.min(axis=1) < 1e-12)
        # ... except the displacement, which takes up the Hermite offset: the reference position
        # x − u of a new particle is the mean of its ends' (a prescribed u(X) acts at the right X)
        np.testing.assert_allclose(new.x - new.nodal["u"], 0.5 * new.nodal["v"], rtol=0, atol=1e-14)
        assert np.abs(new.x[fresh] - 2 * (new.x[fresh] - new.nodal["u"][fresh])).max() > 0.01 * h**2
        old = new.ids <= old_max_id  # particles that were there keep position and value exactly
        where = np.searchsorted(cloud.ids, new.ids[old])  # ids stay sorted: old ones, then fresh ones
        np.testing.assert_array_equal(new.ids[old], cloud.ids[where])
        np.testing.assert_array_equal(new.nodal["u"][old], cloud.nodal["u"][where])
        np.testing.assert_array_equal(new.x[old], cloud.x[where])
        cloud = new
    assert SPHERE_VOLUME - volume < 0.01 * SPHERE_VOLUME


def test_plain_midpoints_or_area_normals_would_miss_the_sphere(sphere):
    """The acceptance bound is not slack: the alternatives break it on the same edges."""
    X, T = sphere
    faces = boundary_faces(T)
    h = 0.25
    split = long_edges(X, faces, h)
    herm = np.linalg.norm(refine_surface(X, faces, split).points, axis=1)
    plain = np.linalg.norm(0.5 * (X[split[:, 0]] + X[split[:, 1]]), axis=1)
    area = np.linalg.norm(refine_surface(X, faces, split, weights="area").points, axis=1)
    assert np.abs(herm - 1).max() < 0.005 * h
    assert np.abs(plain - 1).max() > 0.05 * h  # O(L²/8R)
    assert np.abs(area - 1).max() > 0.02 * h  # O(h) normal error of area weights on a gmsh mesh


def test_bisection_keeps_a_closed_oriented_surface(sphere):
    X, T = sphere
    faces = boundary_faces(T)
    edges = surface_edges(faces).edges  # every edge at once: 3 split edges in every face
    out = refine_surface(X, faces, edges, flip=False)
    assert len(out.faces) == len(faces) + 2 * len(edges)  # each split adds a face on either side
    assert_closed_and_oriented(out.faces)
    y = np.vstack([X, out.points])
    n_v, n_e, n_f = len(np.unique(out.faces)), len(surface_edges(out.faces).edges), len(out.faces)
    assert n_v - n_e + n_f == 2  # still a sphere (Euler)
    assert enclosed_volume(y, out.faces) > enclosed_volume(X, faces)
    flipped = refine_surface(X, faces, edges)  # with Delaunay flips: same points, closed, oriented
    np.testing.assert_array_equal(flipped.points, out.points)
    assert_closed_and_oriented(flipped.faces)


@pytest.mark.parametrize("curve_ridges", [False, True])
def test_box_faces_stay_planar_and_edges_straight(box, curve_ridges):
    X, T = box
    planes = [(0, 0.0), (0, 2.0), (1, 0.0), (1, 1.0), (2, 0.0), (2, 1.0)]
    x, faces = X, boundary_faces(T)
    n_split = 0
    for h in (0.2, 0.12):
        split = long_edges(x, faces, h)
        out = refine_surface(x, faces, split, curve_ridges=curve_ridges)
        # a new point on an edge of the box (ends on two common planes) is its plain midpoint
        a, b = x[split[:, 0]], x[split[:, 1]]
        on_two = np.sum([(np.abs(a[:, j] - c) < 1e-12) & (np.abs(b[:, j] - c) < 1e-12) for j, c in planes], axis=0)
        ridge = on_two == 2
        assert ridge.sum() > 4
        np.testing.assert_allclose(out.points[ridge], 0.5 * (a + b)[ridge], rtol=0, atol=1e-12)
        x, faces = np.vstack([x, out.points]), out.faces
        n_split += len(split)
        assert plane_deviation(x, faces, planes).max() <= 1e-12  # every face flat in a box face
        assert_closed_and_oriented(faces)
        assert enclosed_volume(x, faces) == pytest.approx(2.0, rel=1e-12)
    assert n_split > len(X)
    # and through the whole regeneration
    new, rep = remesh(Cloud(X, T), RemeshCriteria(h_max=0.2, refine_boundary=True, curve_ridges=curve_ridges))
    on_b = boundary_particles(new.n_particles, new.cells)
    assert rep.inserted > on_b.sum() - boundary_particles(len(X), T).sum() > 0
    assert plane_deviation(new.x, boundary_faces(new.cells), planes).max() <= 1e-12
    assert np.all(volumes(new.x, new.cells) > 0)
    assert volumes(new.x, new.cells).sum() == pytest.approx(2.0, rel=1e-12)
    assert rep.particles_after == rep.particles_before + rep.inserted - rep.removed == new.n_particles


def _classify(x, split):
    """Which surface each split edge lies on: by its two ends (quarter cylinder)."""
    a, b = x[split[:, 0]], x[split[:, 1]]
    on = {
        "x0": (np.abs(a[:, 0]) < 1e-12) & (np.abs(b[:, 0]) < 1e-12),
        "y0": (np.abs(a[:, 1]) < 1e-12) & (np.abs(b[:, 1]) < 1e-12),
        "z0": (np.abs(a[:, 2]) < 1e-12) & (np.abs(b[:, 2]) < 1e-12),
        "zL": (np.abs(a[:, 2] - L_CYL) < 1e-12) & (np.abs(b[:, 2] - L_CYL) < 1e-12),
        "cyl": (np.abs(radial(a) - R_CYL) < 1e-9) & (np.abs(radial(b) - R_CYL) < 1e-9),
    }
    on["rim"] = on["cyl"] & (on["z0"] | on["zL"])
    on["mantle"] = on["cyl"] & ~on["rim"] & ~on["x0"] & ~on["y0"]
    return on


SYMMETRY = (((1.0, 0.0, 0.0), 0.0), ((0.0, 1.0, 0.0), 0.0))


def test_quarter_taylor_bar_symmetry_faces_stay_planar_and_the_mantle_round(quarter_cylinder):
    X, T = quarter_cylinder
    faces = boundary_faces(T)
    h = 0.2
    split = long_edges(X, faces, h)
    on = _classify(X, split)
    assert all(on[k].sum() >= 3 for k in ("x0", "y0", "z0", "zL", "rim", "mantle"))
    for ridges in (False, True):
        out = refine_surface(X, faces, split, curve_ridges=ridges, symmetry_planes=SYMMETRY)
        p = out.points
        for key, j, c in (("x0", 0, 0.0), ("y0", 1, 0.0), ("z0", 2, 0.0), ("zL", 2, L_CYL)):
            assert np.abs(p[on[key], j] - c).max() <= 1e-12  # planar faces exactly planar
        assert np.abs(radial(p[on["mantle"]]) - R_CYL).max() < 0.005 * h
        rim_error = np.abs(radial(p[on["rim"]]) - R_CYL).max()
        if ridges:  # the circular rims follow the circle through their ridge neighbours
            assert rim_error < 0.005 * h
        else:  # straight feature edges: the rim is cut by its chords, by ~L²/8R
            assert rim_error > 0.02 * h
    # without the mirror the mantle's normals at the symmetry rims lean by ~h/2R: visibly worse
    lean = refine_surface(X, faces, split, curve_ridges=True).points
    assert np.abs(radial(lean[on["mantle"]]) - R_CYL).max() > 0.005 * h


def test_quarter_taylor_bar_through_repeated_regeneration(quarter_cylinder):
    X, T = quarter_cylinder
    cloud = Cloud(X, T)
    criteria = {"refine_boundary": True, "curve_ridges": True, "symmetry_planes": SYMMETRY, "smooth_field": None}
    planes = [(0, 0.0), (1, 0.0), (2, 0.0), (2, L_CYL)]
    volume = volumes(X, T).sum()
    for h in (0.25, 0.18):
        cloud, rep = remesh(cloud, RemeshCriteria(h_max=h, **criteria))
        assert rep.inserted > 0 and np.all(volumes(cloud.x, cloud.cells) > 0)
        assert rep.particles_after == rep.particles_before + rep.inserted - rep.removed == cloud.n_particles
        f = boundary_faces(cloud.cells)
        flat = plane_deviation(cloud.x, f, planes) <= 1e-12
        assert flat.sum() > 0.3 * len(f)
        # the other faces are the mantle's, their vertices (rims and symmetry lines included) on the
        # cylinder within 0.5 % of the first h
        mantle = np.unique(f[~flat])
        assert np.abs(radial(cloud.x[mantle]) - R_CYL).max() < 0.005 * 0.25
        assert volume < rep.volume_after < np.pi / 4 * R_CYL**2 * L_CYL
        volume = rep.volume_after


def test_refine_rejects_an_edge_not_on_the_surface(box):
    X, T = box
    faces = boundary_faces(T)
    interior = np.flatnonzero(~boundary_particles(len(X), T))[:2]
    with pytest.raises(ValueError):
        refine_surface(X, faces, interior[None, :])


# --- α-shape ----------------------------------------------------------------------------------------

def grid(n, spacing, origin=(0.0, 0.0, 0.0), jitter=0.0, seed=0):
    g = np.arange(n + 1) * spacing
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3) + np.asarray(origin)
    return x + jitter * spacing * np.random.default_rng(seed).uniform(-1, 1, x.shape)


def test_circumradius_of_a_regular_tetrahedron_and_a_flat_one():
    x = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1], [0, 0, 0]], float)
    assert circumradius(x, np.array([[0, 1, 2, 3]]))[0] == pytest.approx(np.sqrt(3.0), rel=1e-14)
    flat = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], float)
    assert circumradius(flat, np.array([[0, 1, 2, 3]]))[0] == np.inf


def test_alpha_threshold_on_a_grid_is_the_cube_circumradius():
    """Every Delaunay tet of a cubic grid has its 4 vertices on a cell's circumsphere: R = (√3/2) h."""
    h = 0.1
    x = grid(4, h)
    kept = alpha_shape(x, 0.87, np.full(len(x), h))  # local h, per particle
    assert volumes(x, kept.tets).sum() == pytest.approx(0.4**3, rel=1e-12)
    assert np.all(volumes(x, kept.tets) > 0) and not kept.free.any()
    assert len(kept.faces) == 6 * 4 * 4 * 2  # the 6 grid faces, two triangles per square
    none = alpha_shape(x, 0.86, h)
    assert len(none.tets) == 0 and none.free.all()


def test_alpha_shape_separates_two_blocks():
    a = grid(4, 0.1, jitter=0.15, seed=1)
    b = grid(4, 0.1, origin=(0.9, 0.0, 0.0), jitter=0.15, seed=2)  # gap 0.5 ≫ α h ≈ 0.13
    x = np.vstack([a, b])
    shape = alpha_shape(x, 1.5)
    side = np.r_[np.zeros(len(a), bool), np.ones(len(b), bool)]
    assert not np.any(side[shape.tets].any(axis=1) & ~side[shape.tets].all(axis=1))  # no tet bridges
    label = components(len(x), shape.tets)
    assert not shape.free.any() and len(np.unique(label)) == 2
    assert len(np.unique(label[side])) == len(np.unique(label[~side])) == 1
    v = volumes(x, shape.tets).sum()
    assert 0.9 * (ConvexHull(a).volume + ConvexHull(b).volume) < v <= ConvexHull(a).volume + ConvexHull(b).volume
    assert enclosed_volume(x, shape.faces) == pytest.approx(v, rel=1e-12)  # faces outward, closed
    # with α large the hull comes back, bridging the gap
    hull = alpha_shape(x, 1e6)
    assert len(np.unique(components(len(x), hull.tets))) == 1


def test_alpha_shape_with_large_alpha_is_the_convex_hull():
    x = grid(4, 0.1, jitter=0.2, seed=3)
    shape = alpha_shape(x, 1e6)
    v = volumes(x, shape.tets)
    assert np.all(v > 0) and not shape.free.any()
    assert v.sum() == pytest.approx(ConvexHull(x).volume, rel=1e-12)
    assert_closed_and_oriented(shape.faces)


def test_a_detached_particle_is_free():
    x = np.vstack([grid(4, 0.1, jitter=0.15, seed=4), [[3.0, 3.0, 3.0]]])
    shape = alpha_shape(x, 1.5)
    assert shape.free[-1] and not shape.free[:-1].any()
    assert np.all(components(len(x), shape.tets)[:-1] >= 0) and components(len(x), shape.tets)[-1] == -1
