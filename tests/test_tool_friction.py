"""Coulomb friction at rigid tools (penalty-regularized stick/slip, docs/contact.md): the return
map kernel without a mesh (cone, stick/slip, objectivity, tangent plane, FD tangent), the
assembled tangent against finite differences, a block pressed onto a tool face and dragged
over it (tangential force μN in sliding, below in sticking; frictional heat = share × μN × slip
distance in an insulated block; quadratic Newton in sliding), the machining sign of the forces,
the scene keys, and a frictionless tool building nothing of it."""

import copy
import re

import numpy as np
import pytest
from scenes import BLOCK, CUTTER, cube, scene, toml
from tangent import tool_operators

import pfemx
from pfemx._dolfinx import MPI
from pfemx.geometry import create_body
from pfemx.scene import SceneError, scene_from_text
from pfemx.simulation import PHASES, _Model
from pfemx.tools import CuttingTool, Projection, coulomb_return_map, rotate_onto_tangent_plane

EPS = np.finfo(float).eps
KAPPA, EPS_T, MU = 2.0e3, 5.0e2, 0.3  # N/mm³, N/mm³, -


# ------------------------------------------------------------------------------ kernel
def _flat(n: int, gap=-0.01, normal=(0.0, 0.0, 1.0)) -> Projection:
    nn = np.tile(np.asarray(normal, float) / np.linalg.norm(normal), (n, 1))
    return Projection(np.full(n, gap), nn, np.zeros(n, np.int8), np.zeros((n, 3, 3)), np.zeros((n, 3)))


@pytest.mark.unit
def test_return_map_sticks_inside_the_cone_and_slides_on_it():
    p_n = KAPPA * 0.01  # 20 MPa, limit μ p = 6 MPa
    small, large = np.array([[1e-3, 0.0, 0.0]]), np.array([[0.1, 0.05, 0.0]])
    s = coulomb_return_map(np.zeros((1, 3)), _flat(1), small, KAPPA, EPS_T, MU)
    assert s.stick[0] and s.dissipation[0] == 0.0 and s.pressure[0] == pytest.approx(p_n)
    np.testing.assert_allclose(s.traction, -EPS_T * small)  # elastic: ε_T Δg against the slip
    s = coulomb_return_map(np.zeros((1, 3)), _flat(1), large, KAPPA, EPS_T, MU)
    assert not s.stick[0]
    assert np.linalg.norm(s.traction) == pytest.approx(MU * p_n, rel=1e-14)
    np.testing.assert_allclose(s.traction[0] / np.linalg.norm(s.traction), -large[0] / np.linalg.norm(large))
    # dissipation = traction × the irreversible slip (the slip beyond the elastic μp/ε_T)
    irr = np.linalg.norm(large) - MU * p_n / EPS_T
    assert s.dissipation[0] == pytest.approx(MU * p_n * irr, rel=1e-12)
    # the normal component of the relative displacement is not slip
    s = coulomb_return_map(np.zeros((1, 3)), _flat(1), np.array([[0.0, 0.0, 0.3]]), KAPPA, EPS_T, MU)
    assert np.all(s.traction == 0.0) and s.stick[0]


@pytest.mark.unit
def test_history_enters_the_trial_and_reversal_unloads_elastically():
    # a particle sliding along +x carries t = −μp e_x; a small step back (−x) unloads elastically
    p_n = KAPPA * 0.01
    t_old = np.array([[-MU * p_n, 0.0, 0.0]])
    s = coulomb_return_map(t_old, _flat(1), np.array([[-1e-3, 0.0, 0.0]]), KAPPA, EPS_T, MU)
    assert s.stick[0]
    np.testing.assert_allclose(s.traction, [[-MU * p_n + EPS_T * 1e-3, 0.0, 0.0]])
    # continuing along +x keeps it on the cone with no extra elastic slip
    s = coulomb_return_map(t_old, _flat(1), np.array([[1e-3, 0.0, 0.0]]), KAPPA, EPS_T, MU)
    assert not s.stick[0] and s.dissipation[0] == pytest.approx(MU * p_n * 1e-3, rel=1e-12)


@pytest.mark.unit
def test_random_states_obey_the_cone_and_are_tangent():
    rng = np.random.default_rng(0)
    n = 400
    normal = rng.normal(size=(n, 3))
    normal /= np.linalg.norm(normal, axis=1)[:, None]
    proj = Projection(rng.uniform(-0.02, 0.01, n), normal, np.zeros(n, np.int8), np.zeros((n, 3, 3)), np.zeros((n, 3)))
    s = coulomb_return_map(rng.normal(size=(n, 3)) * 5, proj, rng.normal(size=(n, 3)) * 1e-2, KAPPA, EPS_T, MU)
    assert 50 < s.stick.sum() < 300 and (~s.stick & (proj.gap < 0)).sum() > 50  # both regimes present
    assert np.all(np.linalg.norm(s.traction, axis=1) <= MU * s.pressure * (1 + 1e-12))
    assert np.abs(np.einsum("ni,ni->n", s.traction, normal)).max() < 1e-12 * max(1.0, np.abs(s.traction).max())
    out = proj.gap > 0
    assert np.all(s.traction[out] == 0) and np.all(s.tangent[out] == 0) and np.all(s.dissipation >= 0)
    assert np.all(s.dissipation[s.stick] == 0)


@pytest.mark.unit
def test_return_map_is_objective():
    """Turning the whole state (history, normal, curvature, slip) by a rotation Q turns the traction
    by Q and the tangent by Q · Qᵀ."""
    rng = np.random.default_rng(1)
    tool = CuttingTool(radius=0.5, rake_angle=10.0, flank_angle=6.0)
    ang = rng.uniform(-2.5, -0.6, 30)  # points inside the tip zone, 0.01 deep
    x = np.c_[0.49 * np.cos(ang), 0.49 * np.sin(ang), rng.uniform(-1, 1, 30)]
    p = tool.closest_point(x)
    t_old, slip = rng.normal(size=(30, 3)), rng.normal(size=(30, 3)) * 1e-2
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    for mu in (MU, 1e3):  # slip and stick
        a = coulomb_return_map(t_old, p, slip, KAPPA, EPS_T, mu)
        pr = Projection(p.gap, p.normal @ Q.T, p.zone, Q @ p.hessian @ Q.T, p.point @ Q.T)
        b = coulomb_return_map(t_old @ Q.T, pr, slip @ Q.T, KAPPA, EPS_T, mu)
        np.testing.assert_allclose(b.traction, a.traction @ Q.T, atol=1e-12)
        np.testing.assert_allclose(b.tangent, Q @ a.tangent @ Q.T, atol=1e-9 * np.abs(a.tangent).max())
        np.testing.assert_array_equal(a.stick, b.stick)


@pytest.mark.unit
def test_history_is_turned_onto_the_current_tangent_plane():
    rng = np.random.default_rng(2)
    n = rng.normal(size=(20, 3))
    n /= np.linalg.norm(n, axis=1)[:, None]
    t_tan = np.cross(n, rng.normal(size=(20, 3)))  # tangent to the current plane: unchanged
    np.testing.assert_allclose(rotate_onto_tangent_plane(t_tan, n)[0], t_tan, atol=1e-14)
    # a traction tangent to a plane turned by θ about an axis in both planes (a particle that slid
    # over a curved tool face) is turned by θ: same length, now tangent, in the same great circle
    theta = 0.2
    e1, e2 = np.array([1.0, 0, 0]), np.array([0, 0, 1.0])
    t_old = np.array([[3.0, 0.0, 0.0]])  # tangent to the plane of normal e2
    n_new = np.array([[-np.sin(theta), 0.0, np.cos(theta)]])
    t_new = rotate_onto_tangent_plane(t_old, n_new)[0]
    np.testing.assert_allclose(t_new, [3.0 * np.array([np.cos(theta), 0.0, np.sin(theta)])], atol=1e-14)
    assert np.linalg.norm(t_new) == pytest.approx(3.0) and abs(t_new @ n_new[0]) < 1e-14
    assert e1 @ e2 == 0  # (the axes of the picture)
    # a history along the normal has no tangential part
    assert np.all(rotate_onto_tangent_plane(n, n)[0] == 0.0)


@pytest.mark.unit
@pytest.mark.parametrize("mu", [MU, 1e3], ids=["slip", "stick"])
@pytest.mark.parametrize("zone", ["rake", "tip"])
def test_kernel_tangent_matches_finite_differences(zone, mu):
    """D = ∂t_T/∂x through the slip, the rotated history and the pressure, with the tool's own
    closest-point projection (the tip: curvature of n)."""
    rng = np.random.default_rng(3)
    tool = CuttingTool(radius=0.5, rake_angle=10.0, flank_angle=6.0, cutting_direction=(1, 0, 0),
                       feed_direction=(0, 1, 0))
    m = 25
    if zone == "tip":
        ang = rng.uniform(-2.5, -0.6, m)
        x = np.c_[0.49 * np.cos(ang), 0.49 * np.sin(ang), rng.uniform(-1, 1, m)]
    else:  # on the rake face, far from the tip
        x = (rng.uniform(1.0, 2.0, m)[:, None] * (-np.sin(np.radians(10)) * np.array([1, 0, 0])
                                                  + np.cos(np.radians(10)) * np.array([0, 1, 0]))
             + (0.5 - 0.01) * tool.rake_normal + np.c_[np.zeros(m), np.zeros(m), rng.uniform(-1, 1, m)])
    x0, t_old = x.copy(), rng.normal(size=(m, 3))
    shift = 0.5 * rng.normal(size=3) / np.sqrt(3)  # ε_T × 0.5 mm ≫ μ p + ‖t_old‖: slip

    def state(y):
        return coulomb_return_map(t_old, tool.closest_point(y), y - x0 - shift, KAPPA, EPS_T, mu)

    s = state(x)
    assert np.all(s.pressure > 0) and (np.all(s.stick) if mu > 1 else not np.any(s.stick))
    h = 1e-7
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        fd = (state(x + e).traction - state(x - e).traction) / (2 * h)
        np.testing.assert_allclose(fd, s.tangent[:, :, k], atol=1e-7 * np.abs(s.tangent).max())
    if zone == "tip" and mu < 1:  # slip tangent is not symmetric (μ t̂ ⊗ ∂p/∂x)
        assert np.abs(s.tangent - s.tangent.transpose(0, 2, 1)).max() > 0.1 * np.abs(s.tangent).max()


# ------------------------------------------------------------------------------ assembled tangent
@pytest.mark.parametrize("mu", [MU, 1e3], ids=["slip", "stick"])
@pytest.mark.parametrize("zone", ["rake", "tip"])
def test_assembled_tangent_matches_finite_differences(zone, mu):
    from test_tool_contact import _fd_tool

    d = copy.deepcopy(BLOCK)
    d["geometry"]["divisions"] = [4, 4, 4]
    # the tool slides along its edge (−y, no change of the geometry) by 0.3 mm in the step: with
    # μ = 0.3 every contact particle slips, with μ = 1000 every one sticks (history ~5 MPa)
    tool = dict(_fd_tool(zone), friction=mu, velocity=[0.0, 30.0, 0.0])
    d["contact"] = {"tool": [tool]}
    sc = scene(d)
    model = _Model(sc, create_body(MPI.COMM_WORLD, sc.geometry, sc.base_dir), dict.fromkeys(PHASES, 0.0))
    mech, tools = model.mech, model.find("tools")
    tools.update(0.01)  # the tool moved by velocity × 0.01 s in the step
    term = tools.terms[0]
    rng = np.random.default_rng(4)
    term.t_n.x.array[:] = 5.0 * rng.normal(size=term.t_n.x.array.size)  # a traction history [MPa]
    _, R, J = tool_operators(mech, tools)
    du0 = 2e-3 * rng.uniform(-1, 1, len(mech.u_map))
    delta = rng.uniform(-1, 1, len(mech.u_map))
    R(du0)
    full = np.zeros(mech.w.x.array.size)
    full[mech.u_map] = delta
    Jd = J(full)
    p = term.now.closest_point(tools.positions()[term.nodes])
    s = coulomb_return_map(term.t_n.x.array.reshape(-1, 3)[mech.g2v[term.nodes]], p,
                           mech.nodal(tools.du_k.x.array, 3)[term.nodes] - term.shift, term.kappa, term.eps_t, mu)
    active = p.gap < 0
    assert active.sum() >= 3 and np.abs(p.gap).min() > 1e-3  # away from the kink at g = 0
    assert np.all(s.stick[active]) if mu > 1 else not np.any(s.stick)
    h = 1e-7
    fd = (R(du0 + h * delta) - R(du0 - h * delta)) / (2 * h)
    assert np.linalg.norm(fd - Jd) < 1e-6 * np.linalg.norm(Jd)
    model.destroy()


# ------------------------------------------------------------------------------ block dragged over a tool face
P, SHARE = 10.0, 0.6  # MPa, heat partition
RHO, C = 7.8e-9, 0.46e9  # seed Table 1 (N s²/mm⁴, mm²/(s² K))


def _drag(nu=0.3, thermal=False, predictor="previous", total=0.06, dt=0.125, mu=MU):
    """Unit block on the horizontal rake face of a tool (γ = 0, c = +z, f = +x: the face z = 0
    over x > −2), a dead traction −P e_z on its top over t ∈ [0, 1], then the top dragged along
    +x by ``total`` over t ∈ [1, 2]; y = 0 is a symmetry plane."""
    d = copy.deepcopy(BLOCK)
    d["geometry"]["divisions"] = [4, 4, 2]
    d["material"]["nu"] = nu
    d["regions"] = {"y0": {"plane": {"axis": "y", "value": 0.0}}, "top": {"plane": {"axis": "z", "value": 1.0}},
                    "bottom": {"plane": {"axis": "z", "value": 0.0}}}
    d["bc"] = [{"region": "y0", "type": "symmetry"},
               {"region": "top", "type": "traction", "value": [0.0, 0.0, f"-{P}*min(t, 1)"]},
               {"region": "top", "type": "displacement", "ux": f"{total}*max(t - 1, 0)"}]
    tool = {"name": "anvil", "radius": 0.5, "rake_angle": 0.0, "flank_angle": 10.0, "tip": [-2.0, 0.5, -0.5],
            "cutting_direction": [0, 0, 1], "feed_direction": [1, 0, 0], "region": "bottom"}
    if mu:
        tool.update(friction=mu, heat_partition=SHARE)
    d["contact"] = {"tool": [tool]}
    d["time"] = {"end": 2.0, "dt": dt, "dt_max": dt}
    # bt: Newton on stick/slip from the spreading of the pressed face (Poisson) needs a line search
    d["solver"] = {"rtol": 1e-12, "atol": 1e-10, "predictor": predictor, "linesearch": "bt"}
    d["output"] = {"fields": False, "probes": {f"b{i}{j}": [i / 4, j / 4, 0.0] for i in range(5) for j in range(5)}}
    if thermal:  # insulated: no [[thermal.bc]]
        d["material"]["density"] = RHO
        d["thermal"] = {"conductivity": 45.0, "capacity": C}
    return d


@pytest.fixture(scope="module")
def dragged():
    r = pfemx.run(scene(_drag(thermal=True)), progress=False)
    assert r.completed, r.summary["message"]
    return r


def _bottom_ux(h):
    return np.array([h[f"b{i}{j}_ux"] for i in range(5) for j in range(5)])  # (25 particles, steps)


def test_dragged_block_slides_at_mu_times_the_normal_force(dragged):
    h = dragged.history
    N = -h["Fz_anvil"]  # the block presses the tool down
    ratio = h["Fx_anvil"] / N  # the sliding block drags the tool along +x
    assert np.all(N > 0) and np.all(ratio <= MU * (1 + 1e-9))  # never beyond the cone
    ux = _bottom_ux(h)
    drag = h["time"] > 1.0 + 1e-12
    # sliding: every bottom particle moves with the top (the last steps), Fx = μ N within 1 %
    step_top = 0.06 * np.diff(np.maximum(h["time"] - 1.0, 0.0))
    sliding = np.r_[False, (step_top > 0) & np.all(np.abs(np.diff(ux, axis=1) - step_top) < 0.1 * step_top, axis=0)]
    assert sliding[-3:].all() and sliding.sum() >= 3, sliding
    np.testing.assert_allclose(ratio[sliding], MU, rtol=1e-2)
    assert abs(ratio[-1] / MU - 1) < 2e-3
    # sticking: the first drag step moves the top by 7.5 µm (or less after cutbacks), the bottom
    # centre particle stays within the elastic slip μ p/ε_T ≈ 1e-6 mm, and Fx < μ N
    first = np.flatnonzero(drag)[0]
    assert abs(ux[12, first] - ux[12, first - 1]) < 1e-5 and ratio[first] < 0.5 * MU
    assert ratio[first] > 2 * abs(ratio[first - 1])  # the drag loads the contact tangentially


def test_frictional_heat_of_an_insulated_block(dragged):
    h = dragged.history
    ux = _bottom_ux(h)
    N = -h["Fz_anvil"]
    # the heat equation stores exactly the share of the frictional heat put into the workpiece
    # (to the change of the contributory areas between the step's mesh and the moved one)
    np.testing.assert_allclose(h["heat_content"][-1], SHARE * h["friction_heat_anvil"][-1], rtol=2e-3)
    np.testing.assert_allclose(h["tool_heat_anvil"], (1 - SHARE) * h["friction_heat_anvil"], rtol=1e-12)
    # frictional power of the step: the heat accumulates it
    dQ = np.diff(np.r_[0.0, h["friction_heat_anvil"]])
    np.testing.assert_allclose(dQ, h["friction_power_anvil"] * h["dt"], rtol=1e-12, atol=1e-15)
    # physics: over the drag the heat is μ N × the slip distance of the bottom face (mean of its
    # particles' x displacement, the tool being fixed), within a few %
    drag = h["time"] > 1.0 + 1e-12
    start = np.flatnonzero(drag)[0] - 1
    slip = ux[:, -1].mean() - ux[:, start].mean()
    heat = h["heat_content"][-1] - h["heat_content"][start]
    assert heat == pytest.approx(SHARE * MU * N[-1] * slip, rel=0.03)
    # in full sliding (the last steps) it is exact to the penalty's elastic slip
    s = np.diff(ux[:, -3:], axis=1).mean(axis=0)
    q = np.diff(h["heat_content"][-3:])
    np.testing.assert_allclose(q, SHARE * MU * N[-2:] * s, rtol=1e-2)
    assert h["theta_max"][-1] > h["theta_min"][-1] >= 293.15 - 1e-9


def test_newton_converges_quadratically_while_sliding():
    # ν = 0 (no spreading of the pressed face) and no predictor: every drag step starts stuck
    # at the last state and Newton passes the stick→slip switch, then converges quadratically
    r = pfemx.run(scene(_drag(nu=0.0, predictor="zero", total=0.08, dt=0.25)), progress=False)
    assert r.completed
    h = r.history
    N = -h["Fz_anvil"]
    last = r.rows[-1]["residual_history"]
    assert abs(h["Fx_anvil"][-1] / N[-1] / MU - 1) < 1e-3  # sliding
    # round-off of the residual: a penalty force κ A_I g from a gap computed out of coordinates of
    # size R ~ 1 mm errs by ε R κ A_I ≈ 6e-11 N (the converged residuals measure 1e-11 … 7e-11);
    # iterates below 100 × that are not used
    floor = 100 * EPS * 1000.0 * 1000.0 / r.summary["h_min"] * 0.25**2
    # quadratic convergence, ‖R_k+1‖ ≤ C ‖R_k‖², checked on the terminal pair of iterates above the
    # floor of every sliding step, scale-free: K = (‖R_n‖/‖R_0‖) / (‖R_n−1‖/‖R_0‖)². Measured over
    # time steps shifted by −2 … +5 ulps (a cutback or two moves every step): K ≤ 2.3, for ‖R_n−1‖
    # from 1e-4 to 7e-2 N (quadratic: ‖R_n‖/‖R_n−1‖ falls in proportion to ‖R_n−1‖). With the pressure
    # coupling μ t̂⊗∂p/∂x dropped from the slip tangent the rate is linear (‖R_k+1‖/‖R_k‖ ≈ 0.02–0.05
    # whatever ‖R_k‖) and K ≥ 7.8e3. The three-point order log(e2/e1)/log(e1/e0) is not used: its
    # first iterate is the step's pre-asymptotic one (just after the stick/slip set settles, C ≈ 0.05
    # instead of ≈ 0.5), so it reads 1.5–1.7 when the terminal iterate clears the floor and 3.5–5 when
    # it does not (issue 13).
    sliding = (h["time"] > 1.0 + 1e-12) & (np.abs(h["Fx_anvil"] / N / MU - 1) < 1e-3)
    assert sliding.sum() >= 3 and len(r.rows) == len(sliding), h["time"]
    K = []
    for row, slides in zip(r.rows, sliding, strict=True):
        if slides:
            e = row["residual_history"]
            res = e[e > floor]
            assert len(res) >= 3, e  # the step took Newton iterations above round-off
            K.append((res[-1] / res[0]) / (res[-2] / res[0]) ** 2)
    assert max(K) <= 20.0, (K, last)


# ------------------------------------------------------------------------------ scene and registry
#: one box with a frictional, unnamed and fixed cutter (friction the last key: tests append keys to the tool table)
_TOOL = {k: v for k, v in CUTTER.items() if k not in ("name", "velocity")} | {"friction": 0.4}
TOOL = toml(cube(time={"end": 1.0, "dt": 0.5}, contact={"tool": [_TOOL]}))


@pytest.mark.unit
def test_friction_keys_parsed_with_defaults():
    (t,) = scene_from_text(TOOL).tools
    assert (t.friction, t.tangential_penalty, t.heat_partition) == (0.4, None, 1.0)
    (t,) = scene_from_text(TOOL.replace("friction = 0.4", "")).tools
    assert t.friction == 0.0
    (t,) = scene_from_text(TOOL + "tangential_penalty = 1e5\nheat_partition = 0.25\n").tools
    assert (t.tangential_penalty, t.heat_partition) == (1e5, 0.25)


@pytest.mark.unit
@pytest.mark.parametrize(("edit", "key", "expected"), [
    ("friction = -0.1", "friction", r"must be >= 0"),
    ("friction = \"high\"", "friction", r"expected a number"),
    ("friction = 0.4\ntangential_penalty = 0.0", "tangential_penalty", r"must be > 0 \[N/mm\^3\]"),
    ("friction = 0.4\nheat_partition = 1.5", "heat_partition", r"the fraction .* must lie in \[0, 1\], got 1.5"),
], ids=["negative", "type", "penalty", "partition"])
def test_bad_friction_keys_name_the_key(edit, key, expected):
    text = TOOL.replace("friction = 0.4", edit)
    full = f"contact.tool[0].{key}"
    with pytest.raises(SceneError, match=rf"^scene key '{re.escape(full)}' \(bad\.toml, line \d+\): {expected}"):
        scene_from_text(text, source="bad.toml")


def test_frictionless_tool_builds_nothing_of_friction(dragged):
    d = _drag(thermal=True, mu=0.0)
    d["time"]["end"] = 0.25
    r = pfemx.run(scene(d), progress=False)
    assert r.completed
    with_mu = dragged.summary
    assert "tool_friction" in with_mu["forms"] and "tool_traction" in with_mu["spaces"]
    assert "tool_friction" not in r.summary["forms"] and "tool_traction" not in r.summary["spaces"]
    assert set(with_mu["forms"]) - set(r.summary["forms"]) == {"tool_friction"}
    assert set(with_mu["spaces"]) - set(r.summary["spaces"]) == {"tool_traction"}
    assert not any(k.startswith(("friction_", "tool_heat")) for k in r.history)
    assert {"friction_power_anvil", "friction_heat_anvil", "tool_heat_anvil"} <= set(dragged.history)
    # nothing heats the workpiece without friction
    assert abs(r.history["heat_content"][-1]) < 1e-12
