"""PFEM regeneration of 2D bodies (counter-clockwise triangles in z = 0), numpy/scipy only."""

import numpy as np
import pytest

from pfemx.remesh import Cloud, RemeshCriteria, RemeshError, remesh, remesh_with_fallbacks
from pfemx.remesh.alpha_shape import alpha_shape, alpha_tessellation, components, neighbour_spacing
from pfemx.remesh.boundary import refine_polyline
from pfemx.remesh.delaunay import _edge_pairs, _recover_edge, delaunay_triangles, triangulate
from pfemx.remesh.particles import boundary_particles, edge_lengths
from pfemx.remesh.quality import boundary_faces, edges, radius_ratio, volumes
from pfemx.remesh.transfer import interpolate_nodal, transfer_cells

pytestmark = pytest.mark.unit


def rect_points(nx=8, ny=4, lx=2.0, ly=1.0, jitter=0.15, seed=0):
    """Grid points of [0, lx] × [0, ly] in z = 0, the interior ones moved by up to ``jitter`` h."""
    gx, gy = np.linspace(0, lx, nx + 1), np.linspace(0, ly, ny + 1)
    X = np.stack(np.meshgrid(gx, gy, indexing="ij"), -1).reshape(-1, 2)
    inner = (X[:, 0] > 0) & (X[:, 0] < lx) & (X[:, 1] > 0) & (X[:, 1] < ly)
    h = min(lx / nx, ly / ny)
    X[inner] += jitter * h * np.random.default_rng(seed).uniform(-1, 1, (inner.sum(), 2))
    return np.column_stack([X, np.zeros(len(X))])


def delaunay_mesh(x):
    """Qhull's Delaunay of x without its zero-area hull triangles (collinear boundary particles)."""
    t = delaunay_triangles(x)[0]
    return t[volumes(x, t) > 1e-12]


def triangle_set(cells, ids):
    return {tuple(sorted(row)) for row in ids[cells]}


def solver_like(x, cells, seed=0):
    """A cloud with the nodal and cell fields of a 2D solid state."""
    rng = np.random.default_rng(seed)
    c = len(cells)
    nodal = {"u": np.column_stack([0.01 * x[:, 0] + 0.002, -0.003 * x[:, 1]]), "T": 293.0 + x[:, 0],
             "region:left": x[:, 0] < 0.5}
    cell_data = {"b": np.tile(np.eye(3).ravel(), (c, 1)), "J": np.ones(c), "ep": rng.uniform(0, 0.1, c)}
    return Cloud(x, cells, nodal, cell_data)


def assert_ccw_and_consistent(cloud):
    n = cloud.n_particles
    assert cloud.cells.shape[1] == 3 and cloud.cells.dtype == np.int64
    assert np.all(volumes(cloud.x, cloud.cells) > 0), "a triangle is not counter-clockwise"
    assert np.all(cloud.x[:, 2] == 0.0)
    used = np.zeros(n, bool)
    used[cloud.cells.ravel()] = True
    assert used.all(), "a particle is in no triangle"
    assert len(np.unique(cloud.ids)) == n
    for k, v in cloud.nodal.items():
        assert len(v) == n, k
    for k, v in cloud.cell_data.items():
        assert len(v) == cloud.n_cells, k
    assert len(cloud.fixed) == n


# ---------------------------------------------------------------------------------- quality
def test_triangle_measures_and_oriented_boundary_edges():
    x = np.array([[0, 0, 0], [1, 0, 0], [0.5, np.sqrt(3) / 2, 0], [0.5, 1e-4, 0.0]])
    eq, cap = np.array([[0, 1, 2]]), np.array([[0, 1, 3]])
    assert volumes(x, eq)[0] == pytest.approx(np.sqrt(3) / 4, rel=1e-14)
    assert volumes(x, eq[:, [0, 2, 1]])[0] < 0
    assert radius_ratio(x, eq)[0] == pytest.approx(1.0, rel=1e-12)
    assert radius_ratio(x, cap)[0] < 1e-3
    # boundary edges of a square's two triangles: each once, the body on their left
    sq = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.0]])
    f = boundary_faces(np.array([[0, 1, 2], [0, 2, 3]]))
    assert {tuple(e) for e in f} == {(0, 1), (1, 2), (2, 3), (3, 0)}
    d = sq[f[:, 1], :2] - sq[f[:, 0], :2]
    outward = np.column_stack([d[:, 1], -d[:, 0]])  # the edge vector rotated by −90°
    mid = 0.5 * (sq[f[:, 0], :2] + sq[f[:, 1], :2])
    assert np.all(np.einsum("ij,ij->i", outward, mid - 0.5) > 0)
    assert len(edges(np.array([[0, 1, 2], [0, 2, 3]]))) == 5


# --------------------------------------------------------------------------------- identity
def test_regeneration_with_nothing_to_change_gives_the_same_triangles_and_fields():
    x = rect_points(seed=1)
    cells = delaunay_mesh(x)
    cloud = solver_like(x, cells)
    new, rep = remesh(cloud, RemeshCriteria())
    assert rep.inserted == rep.removed == 0 and rep.fallback is None
    assert triangle_set(new.cells, new.ids) == triangle_set(cells, cloud.ids)
    assert float(volumes(new.x, new.cells).sum()) == pytest.approx(float(volumes(x, cells).sum()), rel=1e-12)
    assert_ccw_and_consistent(new)
    assert np.array_equal(new.ids, cloud.ids) and np.array_equal(new.x, x)
    for k, v in cloud.nodal.items():
        assert np.array_equal(new.nodal[k], v), k
    # the unchanged triangles carry their history bit for bit
    key_old = {tuple(sorted(r)): i for i, r in enumerate(cells)}
    src = np.array([key_old[tuple(sorted(r))] for r in new.cells])
    for k, v in cloud.cell_data.items():
        assert np.array_equal(new.cell_data[k], v[src]), k


# ------------------------------------------------------------------------ constrained path
def test_constrained_triangulation_of_a_slotted_domain_keeps_every_boundary_edge():
    poly = np.array([[0, 0], [1, 0], [2, 0], [3, 0], [4, 0], [4, 1], [4, 2], [3, 2],
                     [2.1, 2.0], [2.1, 1.25], [2.1, 0.75], [2.1, 0.5], [1.9, 0.5], [1.9, 1.0], [1.9, 1.5],
                     [1.9, 2.0], [1, 2], [0, 2], [0, 1]], dtype=float)
    rng = np.random.default_rng(3)
    g = np.stack(np.meshgrid(np.arange(0.5, 4.0, 0.5), np.arange(0.5, 2.0, 0.5), indexing="ij"), -1).reshape(-1, 2)
    g = g[np.abs(g[:, 0] - 2.0) > 0.3]
    g = g + 0.05 * rng.uniform(-1, 1, g.shape)
    X = np.vstack([poly, g])
    x = np.column_stack([X, np.zeros(len(X))])
    m = len(poly)
    bnd = np.column_stack([np.arange(m), (np.arange(m) + 1) % m])
    # the unconstrained Delaunay bridges the slot: some boundary edges are not Delaunay edges
    key = {tuple(sorted(e)) for e in edges(delaunay_triangles(x)[0])}
    assert any(tuple(sorted(e)) not in key for e in bnd)
    tris = triangulate(x, bnd)
    got = {tuple(sorted(e)) for e in edges(tris)}
    assert all(tuple(sorted(e)) in got for e in bnd)
    assert np.all(volumes(x, tris) > 0)
    assert float(volumes(x, tris).sum()) == pytest.approx(7.7, rel=1e-12)
    c = x[tris].mean(axis=1)
    assert not np.any((c[:, 0] > 1.9) & (c[:, 0] < 2.1) & (c[:, 1] > 0.5)), "a triangle fills the slot"
    assert {tuple(sorted(e)) for e in boundary_faces(tris)} == {tuple(sorted(e)) for e in bnd}
    # constrained Delaunay: every interior edge that is no boundary edge is locally Delaunay (the
    # angles opposite it sum to at most π)
    key, e1, e2 = _edge_pairs(tris, len(x))
    t1, k1, t2, k2 = e1[:, 0], e1[:, 1], e2[:, 0], e2[:, 1]

    def angle(t, k):
        p, q, r = (x[tris[t, (k + j) % 3], :2] for j in range(3))
        u, v = p - r, q - r
        return np.arctan2(np.abs(u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]), np.einsum("ij,ij->i", u, v))
    assert np.all(angle(t1, k1) + angle(t2, k2) <= np.pi + 1e-9)


def test_a_missing_constraint_edge_is_recovered_by_a_flip():
    # the convex quadrilateral's Delaunay diagonal is C–D; the constraint is the long one A–B
    x = np.array([[-1, 0, 0], [1, 0, 0], [0, 0.3, 0], [0, -0.3, 0.0]])
    tris = delaunay_triangles(x)[0]
    assert (0, 1) not in {tuple(sorted(e)) for e in edges(tris)}
    new, flips = _recover_edge(x[:, :2], tris, 0, 1)
    assert flips == 1
    assert (0, 1) in {tuple(sorted(e)) for e in edges(new)}
    assert np.all(volumes(x, new) > 0) and float(volumes(x, new).sum()) == pytest.approx(0.6, rel=1e-14)


def test_a_self_crossing_boundary_is_refused():
    x = np.array([[0, 0, 0], [2, 0, 0], [2, 1, 0], [0, 1, 0], [1, 0.5, 0.0]])
    bowtie = np.array([[0, 1], [1, 3], [3, 2], [2, 0]])  # 1→3 and 2→0 cross at (1, 0.5)… through particle 4
    with pytest.raises(RemeshError, match="mm"):
        triangulate(x, bowtie)


# -------------------------------------------------------------------------------- α-shape
def grid_block(x0, y0, nx, ny, h, rng, jitter=0.1):
    g = np.stack(np.meshgrid(x0 + h * np.arange(nx + 1), y0 + h * np.arange(ny + 1), indexing="ij"), -1)
    g = g.reshape(-1, 2) + jitter * h * rng.uniform(-1, 1, ((nx + 1) * (ny + 1), 2))
    return g


def test_alpha_shape_separates_two_blocks_and_keeps_a_deep_notch_open():
    rng = np.random.default_rng(0)
    h, alpha = 0.1, 1.6
    X = np.vstack([grid_block(0, 0, 10, 10, h, rng), grid_block(1.5, 0, 10, 10, h, rng)])  # gap 0.5 > α h
    x = np.column_stack([X, np.zeros(len(X))])
    tris = alpha_tessellation(x, alpha, neighbour_spacing(x, 4), vertices=3)
    label = components(len(x), tris)
    assert len(np.unique(label)) == 2 and np.all(label >= 0)
    # every particle of one block in one body; the area is that of the (jittered) blocks
    assert len(np.unique(label[:121])) == 1 and label[0] != label[-1]
    area = float(volumes(x, tris).sum())
    assert np.all(volumes(x, tris) > 0)
    hull_of_each = sum(float(volumes(x, t).sum()) for t in
                       (delaunay_mesh(x[:121]), delaunay_mesh(x[121:])))
    assert area == pytest.approx(hull_of_each, rel=0.02)
    shape = alpha_shape(x, alpha, neighbour_spacing(x, 4), vertices=3)
    assert not shape.free.any() and triangle_set(shape.tets, np.arange(len(x))) == triangle_set(tris, np.arange(len(x)))
    assert shape.faces.shape[1] == 2 and len(shape.faces) == len(boundary_faces(tris))
    # a U: a slot 5 h wide and 6 h deep is not bridged (its triangles have R ≥ 2.5 h > α h, h the
    # spacing, up to 1.3 h at the corners where the 4 nearest particles take in a diagonal)
    U = grid_block(0, 0, 12, 10, h, rng, jitter=0.0)
    slot = (U[:, 0] > 0.45) & (U[:, 0] < 0.85) & (U[:, 1] > 0.35)
    U = U[~slot]
    U[:, :2] += 0.05 * h * rng.uniform(-1, 1, U.shape)
    u = np.column_stack([U, np.zeros(len(U))])
    tris = alpha_tessellation(u, alpha, neighbour_spacing(u, 4), vertices=3)
    c = u[tris].mean(axis=1)
    assert not np.any((c[:, 0] > 0.42) & (c[:, 0] < 0.88) & (c[:, 1] > 0.45)), "the notch was closed"
    assert len(np.unique(components(len(u), tris))) == 1


def test_alpha_regeneration_through_the_pipeline_gives_two_bodies():
    rng = np.random.default_rng(1)
    X = np.vstack([grid_block(0, 0, 6, 4, 0.1, rng), grid_block(1.2, 0, 6, 4, 0.1, rng)])  # gap 0.6
    x = np.column_stack([X, np.zeros(len(X))])
    old = delaunay_mesh(x)  # one convex mesh bridging the gap (the bodies separated)
    new, rep = remesh(solver_like(x, old), RemeshCriteria(alpha=1.6))
    assert_ccw_and_consistent(new)
    assert len(np.unique(components(new.n_particles, new.cells))) == 2
    c = new.x[new.cells].mean(axis=1)
    assert not np.any((c[:, 0] > 0.65) & (c[:, 0] < 1.15)), "a triangle bridges the gap"
    assert rep.volume_after < 0.85 * rep.volume_before


# -------------------------------------------------------------------- insertion and removal
def test_insertion_splits_the_longest_interior_edge_of_every_flagged_triangle():
    x = rect_points(nx=4, ny=2, jitter=0.1, seed=2)
    cells = delaunay_mesh(x)
    h_max = 0.4
    L = edge_lengths(x, cells)
    on_b = boundary_particles(len(x), cells)
    E = np.array([[0, 1], [0, 2], [1, 2]])
    k = np.argmax(L, axis=1)
    a, b = cells[np.arange(len(cells)), E[k, 0]], cells[np.arange(len(cells)), E[k, 1]]
    want = (L.max(axis=1) > h_max) & ~(on_b[a] & on_b[b])
    mids = 0.5 * (x[a[want]] + x[b[want]])
    assert len(mids) > 0
    new, rep = remesh(solver_like(x, cells), RemeshCriteria(h_max=h_max))
    assert_ccw_and_consistent(new)
    # each such edge got a particle at its midpoint and is no longer an edge
    d = np.linalg.norm(new.x[:, None, :] - mids[None], axis=2).min(axis=0)
    assert np.all(d < 1e-12) and rep.inserted == len(np.unique(mids, axis=0))
    old_id = new.ids  # the old particles keep their ids
    got = {tuple(sorted(e)) for e in old_id[edges(new.cells)]}
    assert not any(tuple(sorted((i, j))) in got for i, j in zip(a[want], b[want], strict=True))
    assert float(volumes(new.x, new.cells).sum()) == pytest.approx(2.0, rel=1e-12)


def test_repeated_insertion_with_boundary_refinement_reaches_h_max():
    x = rect_points(nx=4, ny=2, jitter=0.1, seed=2)
    cloud = solver_like(x, delaunay_mesh(x))
    h_max = 0.2
    for _ in range(6):
        cloud, _ = remesh(cloud, RemeshCriteria(h_max=h_max, refine_boundary=True))
        if edge_lengths(cloud.x, cloud.cells).max() <= h_max:
            break
    assert edge_lengths(cloud.x, cloud.cells).max() <= h_max
    assert_ccw_and_consistent(cloud)
    # straight sides stay straight: the area is the rectangle's and boundary particles lie on it
    assert float(volumes(cloud.x, cloud.cells).sum()) == pytest.approx(2.0, rel=1e-12)
    b = cloud.x[boundary_particles(cloud.n_particles, cloud.cells)]
    side = np.minimum.reduce([np.abs(b[:, 0]), np.abs(b[:, 0] - 2), np.abs(b[:, 1]), np.abs(b[:, 1] - 1)])
    assert side.max() < 1e-12
    assert cloud.nodal["u"].shape == (cloud.n_particles, 2)


def test_removal_takes_a_close_interior_particle_and_never_a_boundary_one():
    x = rect_points(nx=8, ny=4, jitter=0.0)
    h = 0.25
    # (closer than remove_fraction 0.3 × the local size ≈ 0.25)
    inner = np.array([[0.5 + 0.2 * h, 0.5, 0.0]])  # 0.2 h from the interior particle (0.5, 0.5)
    on_side = np.array([[1.0 + 0.2 * h, 0.0, 0.0]])  # 0.2 h from the boundary particle (1, 0)
    x = np.vstack([x, inner, on_side])
    x[:, :2] += 1e-3 * np.random.default_rng(5).uniform(-1, 1, (len(x), 2)) * \
        ((x[:, 0] > 0) & (x[:, 0] < 2) & (x[:, 1] > 0) & (x[:, 1] < 1))[:, None]
    cells = delaunay_mesh(x)
    cloud = solver_like(x, cells)
    on_b = boundary_particles(len(x), cells)
    assert on_b[-1] and not on_b[-2]
    new, rep = remesh(cloud, RemeshCriteria())
    gone = np.setdiff1d(cloud.ids, new.ids)
    assert len(gone) == 1 and not on_b[gone[0]] and rep.removed == 1
    assert np.isin(cloud.ids[on_b], new.ids).all()
    assert float(volumes(new.x, new.cells).sum()) == pytest.approx(2.0, rel=1e-12)


# --------------------------------------------------------------------------------- transfer
def test_transfer_is_exact_for_linear_nodal_and_constant_cell_fields():
    x = rect_points(seed=4)
    cells = delaunay_mesh(x)
    rng = np.random.default_rng(4)
    pts = np.column_stack([rng.uniform(0, 2, (200, 1)), rng.uniform(0, 1, (200, 1)), np.zeros((200, 1))])
    lin = np.column_stack([1.0 + 2.0 * x[:, 0] - 3.0 * x[:, 1], 0.5 * x[:, 1]])
    got = interpolate_nodal(x, cells, {"u": lin}, pts)["u"]
    exact = np.column_stack([1.0 + 2.0 * pts[:, 0] - 3.0 * pts[:, 1], 0.5 * pts[:, 1]])
    assert np.abs(got - exact).max() < 1e-12
    # a new mesh of other particles
    y = rect_points(nx=11, ny=6, jitter=0.2, seed=7)
    new_cells = delaunay_mesh(y)
    c = len(cells)
    J = 1.1
    const = {"b": np.tile((J ** (2 / 3) * np.eye(3)).ravel(), (c, 1)), "J": np.full(c, J), "ep": np.full(c, 0.37)}
    for rule in ("closest", "sampled", "nodal"):
        out = transfer_cells(x, cells, const, y, new_cells, rule)
        for k, v in const.items():
            assert out[k].shape == (len(new_cells),) + v.shape[1:]
            assert np.allclose(out[k], v[0], rtol=1e-12, atol=0), (rule, k)


def test_sampled_transfer_conserves_the_area_mean_of_a_linear_cell_field():
    x = rect_points(seed=4)
    cells = delaunay_mesh(x)
    y = rect_points(nx=11, ny=6, jitter=0.2, seed=7)
    new_cells = delaunay_mesh(y)
    g = x[cells].mean(axis=1)
    ep = 0.1 + 0.2 * g[:, 0] + 0.1 * g[:, 1]
    A_old, A_new = volumes(x, cells), volumes(y, new_cells)
    mean_old = float(A_old @ ep / A_old.sum())
    for level, tol in ((1, 5e-3), (3, 1e-3)):
        out = transfer_cells(x, cells, {"ep": ep}, y, new_cells, "sampled", level=level)
        mean_new = float(A_new @ out["ep"] / A_new.sum())
        assert abs(mean_new - mean_old) < tol * mean_old, (level, mean_new, mean_old)


# ------------------------------------------------------------------------------ sliver control
def test_an_interior_needle_against_the_boundary_is_removed():
    x = rect_points(nx=8, ny=4, jitter=0.0)
    h = 0.25
    x = np.vstack([x, [[0.5 + 0.5 * h, 0.002 * h, 0.0]]])  # just above the bottom edge (0.5, 0)–(0.75, 0)
    x[:, :2] += 1e-3 * np.random.default_rng(6).uniform(-1, 1, (len(x), 2)) * \
        ((x[:, 0] > 0) & (x[:, 0] < 2) & (x[:, 1] > 0.1) & (x[:, 1] < 1))[:, None]
    g = rect_points(nx=8, ny=4, jitter=0.0)
    ring = boundary_faces(delaunay_mesh(g))
    cells = triangulate(x, ring)
    assert radius_ratio(x, cells).min() < 0.05  # the constrained Delaunay has the needle
    cloud = solver_like(x, cells)
    new, rep = remesh(cloud, RemeshCriteria(min_quality=0.05))
    assert radius_ratio(new.x, new.cells).min() >= 0.05
    assert cloud.ids[-1] not in new.ids and rep.peeled == 0
    assert float(volumes(new.x, new.cells).sum()) == pytest.approx(2.0, rel=1e-12)
    assert_ccw_and_consistent(new)


def test_a_boundary_cap_is_regenerated_away_with_the_area_kept():
    x = rect_points(nx=8, ny=4, jitter=0.0)
    cells = delaunay_mesh(x)
    # a boundary particle just outside the midpoint of the bottom edge (0.5, 0)–(0.75, 0): the old
    # mesh has the cap (a, m, b) on that edge
    a, b = [int(np.flatnonzero(np.all(np.isclose(x[:, :2], p), axis=1))[0]) for p in ((0.5, 0.0), (0.75, 0.0))]
    x = np.vstack([x, [[0.625, -1e-4, 0.0]]])
    cells = np.vstack([cells, [[a, len(x) - 1, b]]])
    assert volumes(x, cells).min() > 0 and radius_ratio(x, cells).min() < 0.01
    area = float(volumes(x, cells).sum())
    new, rep = remesh(solver_like(x, cells), RemeshCriteria(min_quality=0.05))
    assert radius_ratio(new.x, new.cells).min() >= 0.05
    assert rep.peeled == 0 and new.n_particles == len(x)
    assert float(volumes(new.x, new.cells).sum()) == pytest.approx(area, rel=1e-12)


def test_a_boundary_cap_of_a_free_boundary_loses_its_apex():
    """α-shape or clipped tessellation (the boundary is the tessellation's): a cap of three
    boundary particles has no interior particle to lose and cannot be repaired; its apex goes
    (the boundary moves by the cap's altitude), on the kept boundary it stays. A needle on two
    close boundary particles loses one of them."""
    from pfemx.remesh.stages import _sliver_candidates

    x = rect_points(nx=8, ny=4, jitter=0.0)
    cells = delaunay_mesh(x)
    a, b = [int(np.flatnonzero(np.all(np.isclose(x[:, :2], p), axis=1))[0]) for p in ((0.5, 0.0), (0.75, 0.0))]
    x = np.vstack([x, [[0.625, -1e-4, 0.0]]])
    m = len(x) - 1
    cells = np.vstack([cells, [[a, m, b]]])
    cloud = solver_like(x, cells)
    bad = radius_ratio(x, cells) < 0.05
    assert bad.sum() == 1 and boundary_particles(len(x), cells)[[a, m, b]].all()
    cand, gone, _ = _sliver_candidates(cloud, bad, np.empty(0, dtype=np.int64), 0.05, free_boundary=True)
    assert list(cand) == [m] and gone[m] and gone.sum() == 1
    cand, gone, _ = _sliver_candidates(cloud, bad, np.empty(0, dtype=np.int64), 0.05, free_boundary=False)
    assert len(cand) == 0 and not gone.any()
    # a fixed apex (a probe) stays
    fixed = Cloud(x, cells, cloud.nodal, cloud.cell_data, fixed=np.arange(len(x)) == m)
    cand, _, _ = _sliver_candidates(fixed, bad, np.empty(0, dtype=np.int64), 0.05, free_boundary=True)
    assert len(cand) == 0
    # a needle on two boundary particles 1e-3 h apart (an interior third vertex): one of the close
    # pair goes, not the interior vertex (which would only leave the next needle on the same pair)
    x = rect_points(nx=8, ny=4, jitter=0.0)
    x = np.vstack([x, [[0.5 + 2.5e-4, 0.0, 0.0]]])
    cells = delaunay_mesh(x)
    cloud = solver_like(x, cells)
    bad = radius_ratio(x, cells) < 0.05
    pair = {len(x) - 1, int(np.flatnonzero(np.all(np.isclose(x[:, :2], (0.5, 0.0)), axis=1))[0])}
    assert bad.any() and all(pair & set(c) for c in cells[bad])
    cand, _, _ = _sliver_candidates(cloud, bad, np.empty(0, dtype=np.int64), 0.05, free_boundary=True)
    assert len(cand) >= 1 and set(cand) <= pair


# ------------------------------------------------------------------------------- fallbacks
def test_a_boundary_crossing_itself_falls_back_to_the_clipped_tessellation():
    x = rect_points(nx=8, ny=4, jitter=0.1, seed=8)
    cells = delaunay_mesh(x)
    # two neighbouring particles of the bottom side swap places and sink: the bottom polyline
    # crosses itself, and the boundary cannot be recovered
    i = int(np.flatnonzero(np.all(np.isclose(x[:, :2], (1.0, 0.0)), axis=1))[0])
    j = int(np.flatnonzero(np.all(np.isclose(x[:, :2], (1.25, 0.0)), axis=1))[0])
    y = x.copy()
    y[i, :2], y[j, :2] = (1.25, -0.05), (1.0, -0.05)
    cloud = solver_like(y, cells)
    with pytest.raises(RemeshError):
        remesh(cloud, RemeshCriteria())
    new, rep = remesh_with_fallbacks(cloud, RemeshCriteria())
    assert rep.fallback == "clipped" and rep.first_error
    assert_ccw_and_consistent(new)
    assert new.n_particles == len(x)


# ----------------------------------------------------------------------------- whole pipeline
@pytest.mark.parametrize("criteria", [RemeshCriteria(h_max=0.12, alpha=1.6),
                                      RemeshCriteria(h_max=0.12, refine_boundary=True, transfer="nodal"),
                                      RemeshCriteria(h_max=0.12, smooth_threshold=0.05, transfer="closest")])
def test_full_regeneration_of_a_2d_solid_state(criteria):
    x = rect_points(nx=10, ny=5, jitter=0.2, seed=9)
    cloud = solver_like(x, delaunay_mesh(x))
    fixed = np.zeros(len(x), bool)
    fixed[[3, 40]] = True
    cloud.fixed = fixed
    new, rep = remesh_with_fallbacks(cloud, criteria)
    assert rep.fallback is None and rep.inserted > 0
    assert rep.smoothed > 0 if criteria.smooth_threshold < 0.5 else rep.smoothed == 0
    assert_ccw_and_consistent(new)
    assert new.nodal["u"].shape == (new.n_particles, 2) and new.nodal["T"].shape == (new.n_particles,)
    assert new.nodal["region:left"].shape == (new.n_particles,)
    assert np.isin(cloud.ids[fixed], new.ids[new.fixed]).all()
    fresh = new.ids[~np.isin(new.ids, cloud.ids)]
    assert len(fresh) >= rep.inserted - rep.removed and np.all(fresh > cloud.ids.max())
    assert new.cell_data["b"].shape == (new.n_cells, 9) and new.cell_data["J"].shape == (new.n_cells,)
    assert np.allclose(new.cell_data["b"], np.eye(3).ravel(), atol=1e-12)
    assert np.allclose(new.cell_data["J"], 1.0, atol=1e-12)
    ep = new.cell_data["ep"]
    assert ep.min() >= cloud.cell_data["ep"].min() - 1e-12 and ep.max() <= cloud.cell_data["ep"].max() + 1e-12
    assert radius_ratio(new.x, new.cells).min() >= criteria.min_quality
    if criteria.alpha is None:  # the rectangle's boundary is kept (refined on its straight sides)
        assert float(volumes(new.x, new.cells).sum()) == pytest.approx(2.0, rel=1e-12)


def test_hermite_midpoints_of_a_polygonal_circle_and_its_half_on_a_symmetry_line():
    R, N = 1.0, 16
    t = 2 * np.pi * np.arange(N) / N
    x = np.column_stack([R * np.cos(t), R * np.sin(t), np.zeros(N)])
    ring = np.column_stack([np.arange(N), (np.arange(N) + 1) % N])
    ref = refine_polyline(x, ring, ring)
    r = np.linalg.norm(ref.points[:, :2], axis=1)
    straight = R * np.cos(np.pi / N)
    assert np.abs(r - R).max() < 0.02 * (R - straight)
    assert len(ref.faces) == 2 * N and np.all(ref.points[:, 2] == 0)
    # the upper half of an ellipse (semi-axes 1, 0.5), closed by its major axis on the symmetry
    # line y = 0, which it crosses at right angles: with the line declared, the end edges' tangents
    # there are exact (without it, that of the circle through the neighbours, mirrored)
    t = np.pi * np.arange(17) / 16
    half = np.column_stack([np.cos(t), 0.5 * np.sin(t), np.zeros(17)])
    poly = np.column_stack([np.arange(17), (np.arange(17) + 1) % 17])  # the arc, then the axis back
    arc = poly[:-1]

    def err(p):
        return np.abs(p[:, 0] ** 2 + (p[:, 1] / 0.5) ** 2 - 1.0)
    plain = err(refine_polyline(half, poly, arc).points)
    sym = err(refine_polyline(half, poly, arc, symmetry_planes=(((0.0, 1.0), 0.0),)).points)
    straight = err(0.5 * (half[arc[:, 0]] + half[arc[:, 1]]))
    assert np.all(sym < 0.2 * straight) and np.all(plain < 0.2 * straight)
    assert np.all(sym[[0, -1]] < 0.6 * plain[[0, -1]])
    assert np.array_equal(sym[1:-1], plain[1:-1])  # only the ends on the line change


# ------------------------------------------------------------------ cavities, size field, ZZ
def test_bowyer_watson_cavity_of_a_point_is_the_triangles_whose_circle_holds_it():
    from pfemx.remesh.particles import cavities, circumcenters
    from pfemx.remesh.transfer import face_neighbours, locate

    x = rect_points(nx=8, ny=4, jitter=0.2, seed=11)
    cells = delaunay_mesh(x)
    p = np.array([[0.93, 0.41, 0.0]])
    centres = circumcenters(x, cells)
    r2 = np.sum((x[cells[:, 0]] - centres) ** 2, axis=1)
    host, _ = locate(x, cells, p)
    q, off, members = cavities(x, cells, p, host, centres, r2, face_neighbours(cells))
    inside = np.flatnonzero(np.sum((p[0] - centres) ** 2, axis=1) < r2)
    assert np.array_equal(members[off[0]:off[1]], inside)
    # the new triangles are those of the Delaunay with p inserted around p
    y = np.vstack([x, p])
    t = delaunay_mesh(y)
    star = t[np.any(t == len(x), axis=1)]
    assert q[0] == pytest.approx(radius_ratio(y, star).min(), rel=1e-12)


def test_patch_recovery_reproduces_a_linear_field_on_triangles():
    from pfemx.remesh.estimator import patch_errors, recover

    x = rect_points(nx=10, ny=5, jitter=0.2, seed=9)
    cells = delaunay_mesh(x)
    g = x[cells].mean(axis=1)
    star = recover(x, cells, 1.0 + 2.0 * g[:, 0] - g[:, 1])
    assert np.abs(star - (1.0 + 2.0 * x[:, 0] - x[:, 1])).max() < 1e-12
    assert patch_errors(x, cells, 1.0 + 2.0 * g[:, 0] - g[:, 1])[0].max() < 1e-12


def test_size_field_insertion_reaches_the_field_on_a_2d_body():
    from pfemx.remesh.sizing import SizeField

    x = rect_points(nx=10, ny=5, jitter=0.2, seed=9)
    cloud = solver_like(x, delaunay_mesh(x))
    criteria = RemeshCriteria(size=SizeField(edge=None, far=0.12), refine_boundary=True)
    for _ in range(6):
        cloud, rep = remesh(cloud, criteria)
        if rep.inserted == 0:
            break
    assert rep.inserted == 0  # no edge exceeds the field any more
    assert edge_lengths(cloud.x, cloud.cells).max() <= 0.12 * (1 + 1e-12)
    assert_ccw_and_consistent(cloud)
    assert float(volumes(cloud.x, cloud.cells).sum()) == pytest.approx(2.0, rel=1e-12)


def test_a_mesh_with_clockwise_triangles_is_regenerated_as_its_counter_clockwise_twin():
    # DOLFINx does not orient a 2D mesh's triangles: half of a box mesh's are clockwise
    x = rect_points(seed=1)
    cells = delaunay_mesh(x)
    mixed = cells.copy()
    mixed[::2] = mixed[::2][:, [0, 2, 1]]
    a, _ = remesh(solver_like(x, cells), RemeshCriteria(h_max=0.2))
    b, rep = remesh(solver_like(x, mixed), RemeshCriteria(h_max=0.2))
    assert rep.fallback is None and rep.volume_before == pytest.approx(2.0, rel=1e-12)
    assert np.array_equal(a.cells, b.cells) and np.array_equal(a.x, b.x)
    for k in a.cell_data:
        assert np.array_equal(a.cell_data[k], b.cell_data[k]), k


def test_peeling_keeps_a_2d_cap_that_would_orphan_its_apex_or_pinch_the_boundary():
    from pfemx.remesh.quality import peel_boundary_slivers

    x = rect_points(nx=8, ny=4, jitter=0.0)
    cells = delaunay_mesh(x)
    a, b = [int(np.flatnonzero(np.all(np.isclose(x[:, :2], p), axis=1))[0]) for p in ((0.5, 0.0), (0.75, 0.0))]
    x = np.vstack([x, [[0.625, -1e-4, 0.0]]])
    capped = np.vstack([cells, [[a, len(x) - 1, b]]])  # the apex is in the cap only
    out, removed = peel_boundary_slivers(x, capped, 0.05)
    assert removed == 0 and np.array_equal(out, capped)
    # a strip one triangle thick whose top particle 4 dips onto the bottom edge: its two caps
    # (0, 1, 4), (1, 2, 4) hold particle 1 alone, and one of them peeled would make 4 a pinch
    X = np.array([[0, 0], [1, 0], [2, 0], [0, 1], [1, 1e-3], [2, 1]], dtype=float)
    y = np.column_stack([X, np.zeros(6)])
    strip = np.array([[0, 1, 4], [0, 4, 3], [1, 2, 4], [2, 5, 4]])
    assert np.all(volumes(y, strip) > 0) and radius_ratio(y, strip).min() < 0.05
    out, removed = peel_boundary_slivers(y, strip, 0.05)
    assert removed == 0 and np.array_equal(out, strip)


def test_boundary_edges_run_clockwise_are_refused_with_a_message():
    x = rect_points(nx=4, ny=2, jitter=0.1)
    f = boundary_faces(delaunay_mesh(x))
    with pytest.raises(RemeshError, match="counter-clockwise"):
        triangulate(x, f[:, ::-1])


def test_boundary_refinement_of_a_disk_keeps_it_round_and_the_reference_position_of_new_particles():
    N, R = 24, 1.0
    t = 2 * np.pi * np.arange(N) / N
    ring = np.column_stack([R * np.cos(t), R * np.sin(t)])
    rng = np.random.default_rng(12)
    r, s = np.sqrt(rng.uniform(0, 0.8, 60)), rng.uniform(0, 2 * np.pi, 60)
    X = np.vstack([ring, np.column_stack([r * np.cos(s), r * np.sin(s)])])
    x = np.column_stack([X, np.zeros(len(X))])
    cloud = solver_like(x, delaunay_mesh(x))
    cloud.nodal["u"] = np.column_stack([0.1 * x[:, 0] + 0.02 * x[:, 1], -0.05 * x[:, 1]])
    h_edge = 2 * R * np.sin(np.pi / N)
    new, rep = remesh(cloud, RemeshCriteria(h_max=0.9 * h_edge, refine_boundary=True))
    assert rep.fallback is None and rep.inserted >= N
    assert_ccw_and_consistent(new)
    added = ~np.isin(new.ids, cloud.ids)
    on_b = boundary_particles(new.n_particles, new.cells)
    fresh = np.flatnonzero(added & on_b)
    assert len(fresh) == N  # every boundary edge split once
    rad = np.linalg.norm(new.x[fresh, :2], axis=1)
    assert np.abs(rad - R).max() < 0.02 * R * (1 - np.cos(np.pi / N))  # on the circle, not on the chord
    # the reference position X = x − u of a new particle is the mean of its edge's ends'
    ends = np.argsort(np.linalg.norm(new.x[fresh, None, :2] - ring[None], axis=2), axis=1)[:, :2]
    X_ref = x[:, :2] - cloud.nodal["u"]
    X_new = new.x[fresh, :2] - new.nodal["u"][fresh]
    np.testing.assert_allclose(X_new, X_ref[ends].mean(axis=1), rtol=0, atol=1e-12)
