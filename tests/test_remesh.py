"""PFEM regeneration steps on synthetic clouds (no mesh library but gmsh's Delaunay)."""

from pathlib import Path

import numpy as np
import pytest

from pfemx.remesh import Cloud, RemeshCriteria, RemeshError, remesh, tetrahedralize
from pfemx.remesh.particles import boundary_particles
from pfemx.remesh.quality import boundary_faces, min_dihedral_deg, radius_ratio, volumes
from pfemx.remesh.transfer import interpolate_nodal

# tier (tests/conftest.py): no DOLFINx model is built, no scene is run
pytestmark = pytest.mark.unit

KUHN = np.array([[0, 1, 3, 7], [0, 1, 5, 7], [0, 2, 3, 7], [0, 2, 6, 7], [0, 4, 5, 7], [0, 4, 6, 7]])


def structured(n=4, size=1.0):
    """Kuhn (6-tet) mesh of the cube [0, size]³ with n divisions: positions and tets."""
    g = np.linspace(0, size, n + 1)
    X = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    idx = np.arange((n + 1) ** 3).reshape(n + 1, n + 1, n + 1)
    i, j, k = np.meshgrid(np.arange(n), np.arange(n), np.arange(n), indexing="ij")
    corners = np.stack([idx[i + a, j + b, k + c] for c in (0, 1) for b in (0, 1) for a in (0, 1)], -1).reshape(-1, 8)
    tets = corners[:, KUHN].reshape(-1, 4)
    v = volumes(X, tets)
    tets[v < 0] = tets[v < 0][:, [0, 2, 1, 3]]
    return X, tets


def jittered_cloud(n=5, amplitude=0.15, seed=0):
    """A cube cloud with interior particles moved off the grid, tessellated by Delaunay."""
    x, tets = structured(n)
    rng = np.random.default_rng(seed)
    interior = ~boundary_particles(len(x), tets)
    x[interior] += amplitude / n * rng.uniform(-1, 1, (interior.sum(), 3))
    return Cloud(x, tetrahedralize(x, boundary_faces(tets)))


def test_quality_measures_of_a_regular_tetrahedron():
    x = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], float)
    c = np.array([[0, 1, 2, 3]])
    if volumes(x, c)[0] < 0:
        c = c[:, [0, 2, 1, 3]]
    assert radius_ratio(x, c)[0] == pytest.approx(1.0, rel=1e-12)
    assert min_dihedral_deg(x, c)[0] == pytest.approx(np.degrees(np.arccos(1 / 3)), rel=1e-12)
    flat = x.copy()
    flat[3] = [0.0, 0.0, -1.0 + 1e-6]  # nearly coplanar: a sliver
    assert radius_ratio(flat, c)[0] < 1e-4


def test_constrained_delaunay_of_a_concave_domain_removes_the_outside():
    x, tets = structured(4)
    centroid = x[tets].mean(axis=1)
    L = tets[~((centroid[:, 0] > 0.5) & (centroid[:, 1] > 0.5))]  # L-shaped prism, volume 0.75
    used = np.unique(L)
    renum = np.full(len(x), -1)
    renum[used] = np.arange(len(used))
    xL, L = x[used], renum[L]
    new = tetrahedralize(xL, boundary_faces(L))
    v = volumes(xL, new)
    assert np.all(v > 0)
    assert v.sum() == pytest.approx(0.75, rel=1e-12)
    # every boundary face of the input is a face of the output
    f_in = np.sort(boundary_faces(L), axis=1)
    f_out = np.sort(boundary_faces(new), axis=1)
    assert {tuple(f) for f in f_in} == {tuple(f) for f in f_out}


def test_missing_boundary_is_reported():
    x, tets = structured(2)
    faces = boundary_faces(tets)[:-3]  # an open surface
    with pytest.raises(RemeshError):
        tetrahedralize(x, faces)


@pytest.mark.parametrize("seed", [0, 1])
def test_remesh_conserves_volume_orientation_and_bookkeeping(seed):
    cloud = jittered_cloud(seed=seed)
    # a few interior particles get a twin 1 % of the spacing away: these must be thinned
    rng = np.random.default_rng(seed)
    interior = np.flatnonzero(~boundary_particles(cloud.n_particles, cloud.cells))[:8]
    x = np.vstack([cloud.x, cloud.x[interior] + 0.002 * rng.standard_normal((8, 3))])
    cloud = Cloud(x, tetrahedralize(x, boundary_faces(cloud.cells)))
    cloud.nodal["u"] = np.random.default_rng(seed).standard_normal((cloud.n_particles, 3))
    cloud.cell_data["ep"] = np.full((cloud.n_cells, 1), 0.7)
    new, rep = remesh(cloud, RemeshCriteria(h_max=0.2, remove_fraction=0.35, smooth_threshold=0.5))
    assert rep.inserted > 0 and rep.removed >= 8 and rep.smoothed > 0
    assert rep.slivers == 0 and rep.min_quality >= 0.05  # quality control removed every sliver
    assert rep.particles_after == rep.particles_before + rep.inserted - rep.removed == new.n_particles
    assert len(np.unique(new.ids)) == new.n_particles
    v = volumes(new.x, new.cells)
    assert np.all(v > 0)
    assert v.sum() == pytest.approx(1.0, rel=1e-10) and rep.volume_after == pytest.approx(rep.volume_before, rel=1e-10)
    # boundary particles are all kept with their positions and values
    on_b = boundary_particles(cloud.n_particles, cloud.cells)
    old = dict(zip(cloud.ids[on_b], cloud.x[on_b], strict=True))
    for i, pid in enumerate(new.ids):
        if pid in old:
            np.testing.assert_array_equal(new.x[i], old[pid])


def test_interpolation_is_exact_for_linear_fields():
    cloud = jittered_cloud(seed=3)
    A = np.array([[1.0, -2.0, 0.5], [0.3, 0.1, -0.7], [2.0, 0.0, 1.0]])
    b = np.array([0.1, -0.2, 0.3])
    cloud.nodal["u"] = cloud.x @ A.T + b
    new, rep = remesh(cloud, RemeshCriteria(h_max=0.15, remove_fraction=0.3, smooth_field=None))
    assert rep.inserted > 10
    np.testing.assert_allclose(new.nodal["u"], new.x @ A.T + b, atol=1e-12)
    pts = np.random.default_rng(4).uniform(0.05, 0.95, (200, 3))
    np.testing.assert_allclose(interpolate_nodal(cloud.x, cloud.cells, cloud.nodal, pts)["u"], pts @ A.T + b,
                               atol=1e-12)


def test_no_change_remesh_carries_everything_exactly():
    cloud = jittered_cloud(seed=5)
    rng = np.random.default_rng(5)
    cloud.nodal["u"] = rng.standard_normal((cloud.n_particles, 3))
    cloud.cell_data["b"] = rng.standard_normal((cloud.n_cells, 9))
    new, rep = remesh(cloud, RemeshCriteria(remove_fraction=0.0, smooth_field=None, min_quality=0.0))
    assert rep.inserted == rep.removed == rep.smoothed == 0
    same = {tuple(sorted(c)) for c in cloud.cells} == {tuple(sorted(c)) for c in new.cells}
    assert same  # a Delaunay cloud in general position re-tessellates to itself
    np.testing.assert_array_equal(new.x, cloud.x)
    np.testing.assert_array_equal(new.nodal["u"], cloud.nodal["u"])
    order_old = np.lexsort(np.sort(cloud.cells, axis=1).T)
    order_new = np.lexsort(np.sort(new.cells, axis=1).T)
    np.testing.assert_array_equal(new.cell_data["b"][order_new], cloud.cell_data["b"][order_old])


def test_reconnect_false_keeps_a_structured_mesh_but_reconnect_true_does_not():
    # the Kuhn mesh of a cube is not a unique Delaunay tessellation (cospherical vertices):
    # reconnection may change it; with reconnect = False and nothing to insert, remove or
    # move, the mesh and its history are kept as they are
    x, tets = structured(4)
    cloud = Cloud(x, tets, {"u": x.copy()}, {"b": np.arange(len(tets), dtype=float)})
    keep = RemeshCriteria(h_max=None, remove_fraction=0.0, smooth_field=None, reconnect=False)
    same, rep = remesh(cloud, keep)
    assert same is cloud and rep.inserted == rep.removed == 0 and rep.cells_after == len(tets)
    # once particles are inserted, reconnection happens regardless
    moved = Cloud(x, tets, {"u": x.copy()}, {"b": np.arange(len(tets), dtype=float)})
    crit = RemeshCriteria(h_max=0.2, remove_fraction=0.0, smooth_field=None, reconnect=False)
    new, rep2 = remesh(moved, crit)
    assert rep2.inserted > 0 and new is not moved
    assert volumes(new.x, new.cells).sum() == pytest.approx(1.0, rel=1e-10)


def test_regeneration_of_a_folded_taylor_rim():
    """Regression: the particle cloud of the remeshed Taylor impact at 29 µs (u–p, h = 1.2 mm),
    where lateral particles have rolled onto the wall. One boundary particle lies only in flat
    elements of the wall plane; the tessellation used to fail on it ("1 particles are not in
    any tetrahedron"). Now it is dropped (counted as removed) and the volume is kept."""
    from pathlib import Path

    d = np.load(Path(__file__).parent / "data" / "taylor_fold_cloud.npz")
    cloud = Cloud(d["x"], d["cells"], {"u": d["u"], "v": d["v"]}, {"ep": d["ep"], "work": d["work"]},
                  d["ids"], d["fixed"])
    crit = RemeshCriteria(h_max=float(d["h_max"]))
    new, rep = remesh(cloud, crit)
    assert rep.particles_after == rep.particles_before + rep.inserted - rep.removed == new.n_particles
    assert len(np.unique(new.ids)) == new.n_particles
    assert volumes(new.x, new.cells).min() > 0
    assert rep.volume_after == pytest.approx(rep.volume_before, rel=1e-10)
    survivors = np.isin(cloud.ids, new.ids)
    assert survivors.sum() >= cloud.n_particles - rep.removed
    assert np.all(cloud.fixed[~survivors] == False)  # probes are never dropped


@pytest.mark.parametrize("kw", [{}, {"return_inverse": True}, {"return_counts": True},
                                {"return_inverse": True, "return_counts": True}])
def test_unique_rows_equals_numpy(kw):
    from pfemx.remesh.quality import unique_rows

    a = np.random.default_rng(0).integers(0, 50, (5000, 3))
    ref, got = np.unique(a, axis=0, **kw), unique_rows(a, **kw)
    ref, got = (ref, got) if isinstance(ref, tuple) else ((ref,), (got,))
    assert len(ref) == len(got)
    for r, g in zip(ref, got, strict=True):
        np.testing.assert_array_equal(np.asarray(g).ravel(), np.asarray(r).ravel())


def test_locate_finds_the_containing_element_of_every_interior_point():
    # with only the 16 nearest centroids as candidates, 46 of these points used to be missed
    from pfemx.remesh.transfer import locate

    c = jittered_cloud(n=20)
    pts = np.random.default_rng(0).uniform(0.05, 0.95, (20000, 3))
    cell, lam = locate(c.x, c.cells, pts)
    assert lam.min() > -1e-10
    np.testing.assert_allclose(np.einsum("nk,nkj->nj", lam, c.x[c.cells[cell]]), pts, atol=1e-12)


def test_plastic_work_refinement_stops_at_its_edge_floor():
    """Insertion where the plastic work of the step exceeds the threshold (seed §4.2): elements
    of the working half x < ½ are split until their longest edge is below ``refine_min_edge``,
    and then the refinement stops; the cold half gets no particle. Without the floor a split
    element keeps its work density and the refinement never stops."""

    def rounds(floor, n_rounds):
        cloud, counts = jittered_cloud(seed=2), []
        first_new = cloud.ids.max() + 1
        crit = RemeshCriteria(h_max=None, refine_field="work", refine_threshold=1.0, refine_min_edge=floor,
                              remove_fraction=0.0, smooth_field=None)
        for _ in range(n_rounds):
            centroid = cloud.x[cloud.cells].mean(axis=1)
            cloud.cell_data = {"work": np.where(centroid[:, :1] < 0.5, 10.0, 0.0)}  # MPa
            cloud, rep = remesh(cloud, crit)
            counts.append(rep.inserted)
            assert np.all(volumes(cloud.x, cloud.cells) > 0)
        new = cloud.ids >= first_new
        return counts, int(np.sum(cloud.x[new, 0] > 0.6))  # new particles in the cold half

    # measured 157, 222, 35, 17, 8, 2, 1, 0 on one set of wheels and 157, 222, 35, 17, 8, 4, 1, 0 on another:
    # the round that first inserts nothing is a last-bit decision (an edge at the floor), so the
    # test gives it two spare rounds and asks that the refinement has stopped and stays stopped
    counts, cold_added = rounds(0.2, 10)
    assert counts[0] > 0 and counts[-2] == counts[-1] == 0 and cold_added == 0, counts
    unbounded, _ = rounds(0.0, 4)
    assert min(unbounded) > 0 and sum(unbounded) > sum(counts[:4])


def test_a_non_manifold_boundary_is_refused_not_crashed_on():
    """Two tetrahedra touching along one edge: that edge is shared by four boundary faces. HXT
    segfaults on such a surface (a folded Taylor rim made one); tetrahedralize
    raises a RemeshError the regeneration recovers from instead."""
    x = np.array([[0, 0, 0], [1, 0, 0], [0.5, 1, 0], [0.5, 0.5, 1], [0.5, -1, 0], [0.5, -0.5, -1]], float)
    tets = np.array([[0, 1, 2, 3], [0, 1, 4, 5]])
    tets[volumes(x, tets) < 0] = tets[volumes(x, tets) < 0][:, [0, 2, 1, 3]]
    with pytest.raises(RemeshError, match="not a closed 2-manifold: 1 edges"):
        tetrahedralize(x, boundary_faces(tets))


def test_two_sheets_touching_at_a_vertex_are_refused_not_crashed_on():
    """Two tetrahedra sharing only a vertex: every edge is in two faces, but the faces around
    that vertex form two fans. HXT segfaults on such a surface too: the input saved from the
    Taylor run with plastic-work insertion that crashed (870 particles, five pinched
    vertices) is refused with a RemeshError."""
    from pfemx.remesh.quality import surface_pinches

    x = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [-1, 0, 0], [0, -1, 0], [0, 0, -1]], float)
    tets = np.array([[0, 1, 2, 3], [0, 4, 5, 6]])
    tets[volumes(x, tets) < 0] = tets[volumes(x, tets) < 0][:, [0, 2, 1, 3]]
    faces = boundary_faces(tets)
    np.testing.assert_array_equal(surface_pinches(faces), [0])
    assert len(surface_pinches(boundary_faces(tets[:1]))) == 0  # one tet: a manifold surface
    with pytest.raises(RemeshError, match="two sheets touch"):
        tetrahedralize(x, faces)
    crash = np.load(Path(__file__).parent / "data" / "hxt_pinched_surface.npz")
    assert len(surface_pinches(crash["faces"])) == 5
    with pytest.raises(RemeshError, match="at 5 vertices two sheets touch"):
        tetrahedralize(crash["x"], crash["faces"])
