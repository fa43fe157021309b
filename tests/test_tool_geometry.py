"""Parametric rigid tools (seed §3, eqs. 36–41): exact gaps in each contact zone, a continuous
zone partition, gradient/Hessian and consistent penalty stiffness against finite differences,
rotation invariance, finite width, inclination, contributory areas and the default penalty."""

import numpy as np
import pytest

from pfemx.tools import CuttingTool, RigidPlane, Zone, contributory_area, default_penalty, penalty_force_and_stiffness

# tier (tests/conftest.py): no DOLFINx model is built, no scene is run
pytestmark = pytest.mark.unit

R = 0.05  # tip radius [mm]
KAPPA = 2.0e4  # nodal penalty [N/mm]


def _rotation(seed=1):
    q, r = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def _frame():
    """A cutting/feed pair not aligned with the axes, so no component can be silently dropped."""
    Q = _rotation(7)
    return Q[:, 0], Q[:, 1]


def _tool(**kw):
    c, f = _frame()
    args = {"radius": R, "rake_angle": 8.0, "flank_angle": 6.0, "tip": (0.3, -0.2, 0.1),
            "cutting_direction": c, "feed_direction": f}
    args.update(kw)
    return CuttingTool(**args)


def _profile_vectors(tool):
    """3D n_r, t_r, n_f, t_f of the profile (recomputed here from γ, α, not taken from the tool)."""
    g, a = np.radians(tool.rake_angle), np.radians(tool.flank_angle)
    e1, e2 = tool.frame[0], tool.frame[1]
    n_r, t_r = np.cos(g) * e1 + np.sin(g) * e2, -np.sin(g) * e1 + np.cos(g) * e2
    n_f, t_f = -np.sin(a) * e1 - np.cos(a) * e2, -np.cos(a) * e1 + np.sin(a) * e2
    return n_r, t_r, n_f, t_f


def _zone_points(tool, zone, d, m=7):
    """Points at signed distance d from the tool in the given zone, with their exact normal."""
    C, a = np.asarray(tool.tip), tool.edge
    n_r, t_r, n_f, t_f = _profile_vectors(tool)
    z = np.linspace(-0.3, 0.3, m)[:, None] * a  # anywhere along the edge (infinite tool)
    s = np.linspace(0.2, 3.0, m)[:, None] * R  # along the face, away from the tip
    if zone == Zone.RAKE:
        return C + R * n_r + s * t_r + d * n_r + z, np.tile(n_r, (m, 1))
    if zone == Zone.FLANK:
        return C + R * n_f + s * t_f + d * n_f + z, np.tile(n_f, (m, 1))
    # strictly inside the tip sector spanned by n_r and n_f
    phi = np.linspace(0.05, 0.95, m)[:, None] * np.arccos(n_r @ n_f)
    u = np.cos(phi) * n_r + np.sin(phi) * np.cross(a, n_r) * np.sign(np.cross(n_r, n_f) @ a)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return C + (R + d) * u + z, u


# --- exact gap, normal and zone ---------------------------------------------------------------

@pytest.mark.parametrize("zone", [Zone.RAKE, Zone.FLANK, Zone.TIP])
@pytest.mark.parametrize("d", [0.3, 0.02, -0.01])
def test_gap_and_normal_exact_in_each_zone(zone, d):
    tool = _tool()
    x, n = _zone_points(tool, zone, d * R)
    p = tool.closest_point(x)
    np.testing.assert_allclose(p.gap, d * R, atol=1e-14)
    np.testing.assert_allclose(p.normal, n, atol=1e-13)
    assert np.all(p.zone == zone)
    # x̄ = x − g n lies on the surface
    np.testing.assert_allclose(tool.signed_distance(p.point), 0.0, atol=1e-14)


def test_tip_hessian_is_the_in_plane_curvature():
    tool = _tool()
    x, n = _zone_points(tool, Zone.TIP, 0.4 * R)
    H = tool.closest_point(x).hessian
    a = tool.edge
    expected = (np.eye(3) - np.outer(a, a) - n[:, :, None] * n[:, None, :]) / (1.4 * R)
    np.testing.assert_allclose(H, expected, atol=1e-10)
    # flat faces carry no curvature
    for zone in (Zone.RAKE, Zone.FLANK):
        assert np.all(tool.closest_point(_zone_points(tool, zone, 0.4 * R)[0]).hessian == 0.0)


# --- the zones partition space continuously ----------------------------------------------------

def _assert_continuous(tool, path):
    """g is 1-Lipschitz along the path and has no jump where the zone changes."""
    p = tool.closest_point(path)
    step = np.linalg.norm(np.diff(path, axis=0), axis=1)
    assert np.all(np.abs(np.diff(p.gap)) <= step * (1 + 1e-9) + 1e-15)
    i = np.flatnonzero(p.zone[1:] != p.zone[:-1])
    assert i.size > 0
    lo, hi, zlo = path[i].copy(), path[i + 1].copy(), p.zone[i]
    for _ in range(60):  # bisect every zone border down to round-off
        mid = 0.5 * (lo + hi)
        same = tool.closest_point(mid).zone == zlo
        lo, hi = np.where(same[:, None], mid, lo), np.where(same[:, None], hi, mid)
    jump = np.abs(tool.signed_distance(hi) - tool.signed_distance(lo))
    assert np.all(jump <= 1e-9 * step[i]), jump.max()
    return p


def test_zones_partition_the_exterior_continuously():
    tool = _tool()
    C, (e1, e2, a) = np.asarray(tool.tip), tool.frame
    th = np.linspace(0.0, 2 * np.pi, 20001)[:, None]
    for rho in (1.5 * R, 4.0 * R):
        ring = C + rho * (np.cos(th) * e1 + np.sin(th) * e2) + 0.05 * a
        p = _assert_continuous(tool, ring)
        assert set(p.zone[p.gap > 0]) == {Zone.RAKE, Zone.FLANK, Zone.TIP}
        # this ring runs through the tool body behind the tip, where rake and flank meet
        assert np.any(p.gap < 0)


def test_finite_width_zones_are_continuous():
    tool = _tool(width=0.4)
    C, a = np.asarray(tool.tip), tool.edge
    th = np.linspace(0.0, 2 * np.pi, 20001)[:, None]
    n_r, _, n_f, _ = _profile_vectors(tool)
    bis = (n_r + n_f) / np.linalg.norm(n_r + n_f)
    # loops around the side edge of the tip, of the rake face and through the tool body
    for u in (bis, n_r, -bis):
        loop = C + 0.2 * a + 3 * R * (np.cos(th) * u + np.sin(th) * a)
        p = _assert_continuous(tool, loop)
        assert Zone.SIDE in set(p.zone)


# --- derivatives against finite differences ----------------------------------------------------

def _fd(fun, x, h=1e-6):
    """Central differences: column j of the result is ∂fun/∂x_j, shape fun(x).shape + (3,)."""
    cols = []
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        cols.append((fun(x + e) - fun(x - e)) / (2 * h))
    return np.stack(cols, axis=-1)


W = 0.4  # width of the finite tool [mm]


def _case(name, d):
    """(tool, points, zone): points at gap d in a profile zone, on a side face (gap d), or outside
    a side edge (zone 3, gap independent of d) of the tool of width W."""
    if name in ("RAKE", "FLANK", "TIP"):
        tool = _tool()
        return tool, _zone_points(tool, Zone[name], d)[0], Zone[name]
    tool = _tool(width=W)
    C, a = np.asarray(tool.tip), tool.edge
    n_r, t_r, n_f, t_f = _profile_vectors(tool)
    bis = (n_r + n_f) / np.linalg.norm(n_r + n_f)
    if name == "SIDE":  # in the profile, deeper than d, beyond or short of both sides
        base = C - 0.3 * R * (n_r + n_f) + np.linspace(0.0, 2.0, 4)[:, None] * R * (t_r + t_f)
        return tool, np.vstack([base + (0.5 * W + d) * a, base - (0.5 * W + d) * a]), Zone.SIDE
    # outside both the profile and the slab: the edges of the tip cylinder and of the rake face
    return tool, np.vstack([C + 1.5 * R * bis + (0.5 * W + 0.3 * R) * a,
                            C + 1.2 * R * n_r + 2.0 * R * t_r - (0.5 * W + 0.7 * R) * a]), Zone.SIDE


@pytest.mark.parametrize("name", ["RAKE", "FLANK", "TIP", "SIDE", "EDGE"])
@pytest.mark.parametrize("d", [0.3, -0.2])
def test_gradient_is_the_normal_and_hessian_its_derivative(name, d):
    tool, x, zone = _case(name, d * R)
    p = tool.closest_point(x)
    assert np.all(p.zone == zone)
    if name != "EDGE":
        np.testing.assert_allclose(p.gap, d * R, atol=1e-14)
    np.testing.assert_allclose(_fd(tool.signed_distance, x), p.normal, atol=1e-7)
    np.testing.assert_allclose(_fd(lambda y: tool.closest_point(y).normal, x), p.hessian, atol=1e-6 / R)
    np.testing.assert_allclose(p.hessian, np.swapaxes(p.hessian, 1, 2), atol=1e-12 / R)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", p.hessian, p.normal), 0.0, atol=1e-12 / R)


def test_normal_is_the_gradient_everywhere():
    """A cloud in and around a finite, inclined tool: n = ∇g and x̄ on the surface at |x − x̄| = |g|,
    away from the kinks of g (the medial surfaces inside the tool), where the zone changes."""
    tool = _tool(width=0.4, inclination=10.0)
    x = np.asarray(tool.tip) + np.random.default_rng(2).uniform(-0.3, 0.3, size=(20000, 3))
    p = tool.closest_point(x)
    h = 1e-6
    smooth = np.ones(len(x), dtype=bool)
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        smooth &= (tool.closest_point(x + e).zone == p.zone) & (tool.closest_point(x - e).zone == p.zone)
    assert smooth.mean() > 0.99
    np.testing.assert_allclose(_fd(tool.signed_distance, x[smooth], h), p.normal[smooth], atol=1e-7)
    np.testing.assert_allclose(tool.signed_distance(p.point), 0.0, atol=1e-14)
    np.testing.assert_allclose(np.linalg.norm(x - p.point, axis=1), np.abs(p.gap), atol=1e-14)


def _stiffness_error(tool, x, K):
    fd = _fd(lambda y: tool.penalty_force_and_stiffness(y, KAPPA)[0], x)
    return np.linalg.norm(fd + K) / np.linalg.norm(K)  # K = −∂f/∂x


@pytest.mark.parametrize("name", ["RAKE", "FLANK", "TIP", "SIDE"])
def test_penalty_stiffness_is_consistent(name):
    tool, x, _ = _case(name, -0.2 * R)  # penetrating: the contact is active
    p = tool.closest_point(x)
    f, K = tool.penalty_force_and_stiffness(x, KAPPA)
    # the force pushes the particle out of the tool, along the outward normal (eq. 37)
    np.testing.assert_allclose(f, KAPPA * (-p.gap)[:, None] * p.normal, rtol=1e-14)
    assert np.all(np.einsum("ni,ni->n", f, p.normal) > 0)
    assert _stiffness_error(tool, x, K) < 1e-6


def test_tip_stiffness_needs_the_curvature_term():
    tool = _tool()
    x, _ = _zone_points(tool, Zone.TIP, -0.2 * R)
    p = tool.closest_point(x)
    _, K = penalty_force_and_stiffness(p, KAPPA)
    assert _stiffness_error(tool, x, K) < 1e-6
    K_flat = KAPPA * p.normal[:, :, None] * p.normal[:, None, :]  # the face formula on the tip
    assert _stiffness_error(tool, x, K_flat) > 1e-2
    # and it is the seed's eq. (40) for the tip with the cylinder's in-plane projector (1 − a⊗a)
    rho = R + p.gap
    a = tool.edge
    seed = KAPPA * (R / rho[:, None, None] * p.normal[:, :, None] * p.normal[:, None, :]
                    + p.gap[:, None, None] / rho[:, None, None] * (np.eye(3) - np.outer(a, a)))
    np.testing.assert_allclose(K, seed, atol=1e-9 * KAPPA)


def test_no_force_outside_and_per_particle_penalty():
    tool = _tool()
    x = np.vstack([_zone_points(tool, z, d * R)[0] for z in (Zone.RAKE, Zone.TIP) for d in (0.1, -0.1)])
    kappa = np.linspace(1.0, 2.0, len(x)) * KAPPA
    f, K = tool.penalty_force_and_stiffness(x, kappa)
    out = tool.signed_distance(x) > 0
    assert np.all(f[out] == 0.0) and np.all(K[out] == 0.0)
    np.testing.assert_allclose(np.linalg.norm(f[~out], axis=1), 0.1 * R * kappa[~out], rtol=1e-12)


def test_rigid_plane_matches_the_wall_convention():
    plane = RigidPlane(point=(0.0, 0.0, 1.0), normal=(0.0, 0.0, 2.0))
    x = np.array([[0.3, 0.1, 1.2], [0.0, 5.0, 0.9]])
    p = plane.closest_point(x)
    np.testing.assert_allclose(p.gap, [0.2, -0.1], atol=1e-15)
    f, K = plane.penalty_force_and_stiffness(x, KAPPA)
    np.testing.assert_allclose(f, [[0, 0, 0], [0, 0, 0.1 * KAPPA]], atol=1e-9)
    np.testing.assert_allclose(K[1], KAPPA * np.diag([0, 0, 1.0]))
    assert np.all(K[0] == 0.0)


# --- invariance, width, inclination ------------------------------------------------------------

def test_rotation_invariance():
    Q = _rotation(3)
    tool = _tool(width=0.4, inclination=12.0)
    rot = _tool(width=0.4, inclination=12.0, tip=Q @ np.asarray(tool.tip),
                cutting_direction=Q @ np.asarray(tool.cutting_direction),
                feed_direction=Q @ np.asarray(tool.feed_direction))
    x = np.asarray(tool.tip) + np.random.default_rng(0).uniform(-0.4, 0.4, size=(2000, 3))
    p, q = tool.closest_point(x), rot.closest_point(x @ Q.T)
    np.testing.assert_allclose(q.gap, p.gap, atol=1e-13)
    np.testing.assert_array_equal(q.zone, p.zone)
    np.testing.assert_allclose(q.normal, p.normal @ Q.T, atol=1e-12)
    np.testing.assert_allclose(q.hessian, Q @ p.hessian @ Q.T, atol=1e-9)
    assert set(p.zone) == {0, 1, 2, 3}


def test_finite_width_points_beyond_the_side_are_outside():
    w = 0.4
    tool, infinite = _tool(width=w), _tool()
    C, a = np.asarray(tool.tip), tool.edge
    n_r, t_r, n_f, t_f = _profile_vectors(tool)
    inside = C - 0.5 * R * (n_r + n_f) + np.linspace(0, 4, 9)[:, None] * R * (t_r + t_f)  # in the profile
    assert np.all(infinite.signed_distance(inside) < 0)
    for sign in (1.0, -1.0):
        beyond = inside + sign * (0.5 * w + 0.03) * a
        p = tool.closest_point(beyond)
        np.testing.assert_allclose(p.gap, 0.03, atol=1e-14)
        np.testing.assert_allclose(p.normal, np.tile(sign * a, (len(p.gap), 1)), atol=1e-14)
        assert np.all(p.zone == Zone.SIDE)
    # outside the profile and beyond the side: distance to the side edge
    x, _ = _zone_points(tool, Zone.RAKE, 0.03)
    x = x - (x - C) @ a[:, None] * a + (0.5 * w + 0.04) * a
    np.testing.assert_allclose(tool.signed_distance(x), 0.05, atol=1e-14)
    # well within the slab, near the profile, nothing changes: |z| ≤ 0.05, |g| < 0.1 < w/2 − 0.05
    e1, e2, _ = tool.frame
    u = np.random.default_rng(1).uniform(-1.0, 1.0, size=(2000, 3)) * [0.3, 0.3, 0.05]
    y = C + u[:, :1] * e1 + u[:, 1:2] * e2 + u[:, 2:] * a
    y = y[np.abs(infinite.signed_distance(y)) < 0.1]
    assert len(y) > 500
    np.testing.assert_allclose(tool.signed_distance(y), infinite.signed_distance(y), atol=1e-15)


def test_inclination_rotates_the_edge_about_the_feed_direction():
    lam = 15.0
    tool, ortho = _tool(inclination=lam), _tool()
    c, f = np.asarray(tool.cutting_direction), np.asarray(tool.feed_direction)
    a0 = np.cross(c, f)
    np.testing.assert_allclose(tool.edge, np.cos(np.radians(lam)) * a0 + np.sin(np.radians(lam)) * c, atol=1e-15)
    assert tool.edge @ c == pytest.approx(np.sin(np.radians(lam)), abs=1e-15)  # oblique: edge not ⟂ c
    assert ortho.edge @ c == pytest.approx(0.0, abs=1e-15)
    assert tool.edge @ f == pytest.approx(0.0, abs=1e-15)  # the edge stays in the machined surface
    # the profile (normal rake γ, clearance α) lives in the plane normal to the inclined edge
    x, _ = _zone_points(tool, Zone.TIP, 0.3 * R)
    x = x + 2.0 * tool.edge  # far along the edge: only a straight, inclined edge keeps g
    np.testing.assert_allclose(tool.signed_distance(x), 0.3 * R, atol=1e-13)
    assert np.abs(ortho.signed_distance(x) - 0.3 * R).max() > 0.1
    Rf = _axis_rotation(f, np.radians(lam))
    np.testing.assert_allclose(tool.rake_normal, Rf @ ortho.rake_normal, atol=1e-15)
    np.testing.assert_allclose(tool.flank_normal, Rf @ ortho.flank_normal, atol=1e-15)


def _axis_rotation(u, t):
    K = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
    return np.eye(3) + np.sin(t) * K + (1 - np.cos(t)) * K @ K


def test_invalid_tools_are_refused():
    with pytest.raises(ValueError, match="orthogonal"):
        CuttingTool(R, 6.0, 7.0, cutting_direction=(1, 0, 0), feed_direction=(1, 1, 0))
    with pytest.raises(ValueError, match="wedge"):
        CuttingTool(R, 50.0, 45.0)
    with pytest.raises(ValueError, match="radius"):
        CuttingTool(0.0, 6.0, 7.0)


# --- contributory area and penalty -------------------------------------------------------------

def _box_surface(L=(2.0, 3.0, 4.0), n=(4, 5, 6)):
    """Closed triangulated surface of the box [0, L]: shared nodes, two triangles per quad."""
    pts, tris = [], []
    for ax in range(3):
        i, j = [k for k in range(3) if k != ax]
        u, v = np.meshgrid(np.linspace(0, L[i], n[i] + 1), np.linspace(0, L[j], n[j] + 1), indexing="ij")
        for side in (0.0, L[ax]):
            p = np.zeros((u.size, 3))
            p[:, i], p[:, j], p[:, ax] = u.ravel(), v.ravel(), side
            idx = np.arange(u.size).reshape(u.shape) + sum(len(q) for q in pts)
            q00, q10, q01, q11 = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel()
            tris += [np.c_[q00, q10, q11], np.c_[q00, q11, q01]]
            pts.append(p)
    x = np.vstack(pts)
    x, inv = np.unique(np.round(x, 12), axis=0, return_inverse=True)
    return x, inv.ravel()[np.vstack(tris)]


def test_contributory_areas_of_a_closed_box_sum_to_its_area():
    L, n = (2.0, 3.0, 4.0), (4, 5, 6)
    x, faces = _box_surface(L, n)
    assert len(x) == 2 + 2 * (n[0] * n[1] + n[1] * n[2] + n[2] * n[0])  # closed: V − E + F = 2
    A = contributory_area(x, faces)
    assert A.sum() == pytest.approx(2 * (L[0] * L[1] + L[1] * L[2] + L[2] * L[0]), rel=1e-13)
    # a node inside the face z = 0 owns one cell h_x·h_y
    k = np.flatnonzero((x[:, 2] == 0) & (x[:, 0] == 1.0) & (x[:, 1] == 1.2))
    assert A[k] == pytest.approx([(L[0] / n[0]) * (L[1] / n[1])], rel=1e-13)
    assert np.all(contributory_area(np.vstack([x, [[9, 9, 9]]]), faces)[-1] == 0.0)


def test_default_penalty_scales_with_the_contributory_area():
    E, p = 2.0e5, 300.0  # MPa
    A = np.array([0.0, 0.01, 0.02, 0.04])
    k = default_penalty(E, A)
    np.testing.assert_allclose(k, 1000.0 * E * A / 0.01 * 0.1, rtol=1e-14)  # ℓ = √A_min = 0.1 mm
    # uniform pressure → uniform penetration δ = p A_I/κ_I, with δ/ℓ = p/(1000 E)
    np.testing.assert_allclose(p * A[1:] / k[1:], 0.1 * p / (1000.0 * E), rtol=1e-14)
    np.testing.assert_allclose(default_penalty(E, A, length=1.0), 1000.0 * E * A / 0.01)  # seed, literally
    np.testing.assert_allclose(default_penalty(E, A, a_min=0.005, factor=10.0), 10.0 * E * A / 0.005 * np.sqrt(0.005))
