"""Contact with rigid parametric tools (seed §3, eqs. 36–41; docs/contact.md): the scene's
``[[contact.tool]]`` validation, a contact patch test on a tool face used as an anvil (uniform
pressure, penetration ∝ 1/κ), a block indented by the rounded tip (symmetric pressure, maximum
under the tip) by a tool that moves as tip + velocity·t, quadratic Newton convergence, and the
assembled tangent against finite differences in the rake, flank and tip zones."""

import copy
import dataclasses
import re
import tomllib

import numpy as np
import pytest
from scenes import BLOCK, CUTTER, cube, scene, toml
from tangent import tool_operators

import pfemx
from pfemx._dolfinx import MPI
from pfemx.effects.tools import cutting_tool
from pfemx.geometry import create_body
from pfemx.scene import SceneError, scene_from_dict, scene_from_text
from pfemx.simulation import PHASES, _Model
from pfemx.tools import Zone, contributory_area

P = 10.0  # MPa
EPS = np.finfo(float).eps


def _frame(target_deg: float, profile_deg: float):
    """(c, f) in the x–z plane that send the profile direction at ``profile_deg`` (measured from c
    towards f) to the direction at ``target_deg`` from +x towards +z; the edge c × f is −y."""
    psi = np.radians(target_deg - profile_deg)
    return [np.cos(psi), 0.0, np.sin(psi)], [-np.sin(psi), 0.0, np.cos(psi)]


def _tip_up(gamma: float, alpha: float):
    """Cutting/feed directions turning the bisector of the tip sector (between n_r and n_f) to +z."""
    return _frame(90.0, 0.5 * (gamma - 90.0 - alpha))


# ------------------------------------------------------------------------------ scene validation
#: the cutter as a [contact] section alone: appended to a scene, it declares a second tool
TOOL = toml({"contact": {"tool": [CUTTER]}})

#: a 2 × 2 × 2 cube with the cutter (the last section: the text edits below append to it)
BASE = toml(cube((2, 2, 2), regions={"bottom": {"plane": {"axis": "z", "value": 0.0}}},
                 time={"end": 1.0, "dt": 0.5}, contact={"tool": [CUTTER]}))


@pytest.mark.unit
def test_tool_section_parsed_with_defaults():
    s = scene_from_text(BASE)
    (t,) = s.tools
    assert "contact" in s.effects and s.walls == ()
    assert (t.name, t.radius, t.rake_angle, t.flank_angle) == ("cutter", 0.05, 8.0, 6.0)
    assert (t.width, t.inclination, t.penalty, t.penalty_factor, t.region) == (None, 0.0, None, 1000.0, None)
    assert t.tip_at(2e-3) == pytest.approx((2.0, 0.0, 1.0))
    raw = tomllib.loads(BASE)
    del raw["contact"]["tool"][0]["name"], raw["contact"]["tool"][0]["velocity"]
    raw["contact"]["wall"] = [{"point": [0, 0, 0], "normal": [0, 0, 1]}]
    s = scene_from_dict(raw)
    assert s.tools[0].name == "tool0" and s.tools[0].velocity == (0.0, 0.0, 0.0) and len(s.walls) == 1


@pytest.mark.unit
@pytest.mark.parametrize(("line", "edit", "key", "expected"), [
    ("radius = 0.05", "radius = -0.05", "radius", r"must be > 0"),
    ("flank_angle = 6.0", "flank_angle = 85.0", "flank_angle", r"wedge angle .* = -3.0 degrees must lie in \(0, 180\)"),
    ("rake_angle = 8.0", "rake_angle = 95.0", "rake_angle", r"must lie in \(-90, 90\) degrees"),
    ("feed_direction = [0.0, 0.0, 1.0]", "feed_direction = [0.1, 0.0, 1.0]", "feed_direction",
     r"must be orthogonal to cutting_direction"),
    ("cutting_direction = [1.0, 0.0, 0.0]", "cutting_direction = [0.0, 0.0, 0.0]", "cutting_direction",
     r"must not be the zero vector"),
    ("tip = [0.0, 0.0, 1.0]", "tip = [0.0, 1.0]", "tip", r"expected a list of 3 numbers"),
    ("radius = 0.05", "radius = 0.05\nwidth = 0.0", "width", r"must be > 0 \[mm\]"),
    ("radius = 0.05", "radius = 0.05\ninclination = 90.0", "inclination", r"must lie in \(-90, 90\)"),
    ("radius = 0.05", "radius = 0.05\npenalty = -1.0", "penalty", r"must be > 0 \[N/mm\^3\]"),
    ("radius = 0.05", "radius = 0.05\nregion = \"botom\"", "region", r"unknown region 'botom'"),
    ("radius = 0.05", "radius = 0.05\nspeed = 1.0", "speed", r"unknown key"),
    ('name = "cutter"', 'name = "the cutter"', "name", r"expected a name made of letters"),
    ("radius = 0.05\n", "", "radius", r"is required but missing"),
], ids=["radius", "wedge", "rake-range", "orthogonal", "zero-direction", "tip", "width", "inclination", "penalty",
        "region", "unknown", "name", "missing"])
def test_bad_tool_names_key_line_and_expectation(line, edit, key, expected):
    text = BASE.replace(line, edit, 1)
    assert text != BASE
    full = f"contact.tool[0].{key}"
    message = rf"^scene key '{re.escape(full)}' \(bad\.toml(, line \d+)?\): {expected}"
    with pytest.raises(SceneError, match=message) as info:
        scene_from_text(text, source="bad.toml")
    needle = edit.splitlines()[-1] if edit else "[[contact.tool]]"  # a missing key: the table's header
    assert info.value.line == text.splitlines().index(needle) + 1


@pytest.mark.unit
def test_bad_contact_tables():
    with pytest.raises(SceneError, match=r"^scene key 'contact': declares no contact body"):
        scene_from_text(BASE.split("[contact]")[0] + "[contact]\n")
    with pytest.raises(SceneError, match=r"^scene key 'contact.tool': tool names must be distinct"):
        scene_from_text(BASE + TOOL.replace("[contact]\n", ""))
    with pytest.raises(SceneError, match=r"^scene key 'contact.tool': expected an array of tables"):
        scene_from_text(BASE.split("[contact]")[0] + "[contact]\ntool = 1\n")


# ------------------------------------------------------------------------------ patch test
def _anvil(penalty_factor=1000.0, formulation="u-p", kinematics="finite"):
    """Unit block on the horizontal rake face of a tool (γ = 0, c = +z), pressed by P on its top."""
    d = copy.deepcopy(BLOCK)
    d["regions"] = {"x0": {"plane": {"axis": "x", "value": 0.0}}, "y0": {"plane": {"axis": "y", "value": 0.0}},
                    "top": {"plane": {"axis": "z", "value": 1.0}}, "bottom": {"plane": {"axis": "z", "value": 0.0}}}
    d["formulation"] = {"type": formulation, "kinematics": kinematics}
    d["bc"] = [{"region": "x0", "type": "symmetry"}, {"region": "y0", "type": "symmetry"},
               {"region": "top", "type": "pressure", "value": f"{P}*t"}]
    # rake face z = 0 over x > −2: the tip far to the side, the block wholly in the rake zone
    d["contact"] = {"tool": [{"name": "anvil", "radius": 0.5, "rake_angle": 0.0, "flank_angle": 10.0,
                              "tip": [-2.0, 0.5, -0.5], "cutting_direction": [0, 0, 1], "feed_direction": [1, 0, 0],
                              "penalty_factor": penalty_factor, "region": "bottom"}]}
    d["time"] = {"end": 1.0, "dt": 0.5}
    d["solver"] = {"rtol": 1e-12}
    d["output"] = {"fields": False, "probes": {"c00": [0, 0, 0], "c11": [1, 1, 0], "mid": [0.5, 0.5, 0],
                                               "c10": [1, 0, 0], "e": [0.5, 0, 0], "top": [1, 1, 1]}}
    return d


@pytest.mark.parametrize(("formulation", "kinematics"), [("u-p", "finite"), ("u", "linear")])
def test_contact_patch_uniform_pressure(formulation, kinematics):
    r = pfemx.run(scene(_anvil(formulation=formulation, kinematics=kinematics)), progress=False)
    h = r.history
    assert r.completed
    finite = kinematics == "finite"
    area = (1 + h["top_ux"][-1]) * (1 + h["top_uy"][-1]) if finite else 1.0  # loaded section
    # the tool carries the load: the force on it is −P A along z (its cutting direction); the
    # cutting force Fc is the one the tool exerts on the workpiece along c (machining convention)
    assert -h["Fz_anvil"][-1] == pytest.approx(P * area, rel=1e-9)
    assert h["Fc_anvil"][-1] == -h["Fz_anvil"][-1] > 0 and abs(h["Fx_anvil"][-1]) < 1e-9
    assert h["Ff_anvil"][-1] == h["Fx_anvil"][-1]
    # uniform contact pressure κ⟨−g⟩ (per unit area of the step's configuration): the same
    # penetration at every particle of the face (corners, edge, middle)
    kappa = 1000.0 * 1000.0 / r.summary["h_min"]
    area_n = (1 + h["top_ux"][-2]) * (1 + h["top_uy"][-2]) if finite else 1.0
    pen = np.array([-h[f"{k}_uz"][-1] for k in ("c00", "c11", "mid", "c10", "e")])
    pressure = kappa * pen * area_n / area  # per unit current area
    assert np.ptp(pressure) / P < 1e-9
    assert abs(pressure.mean() / P - 1) < 1e-2  # the patch test proper (exact here: 1e-9)
    np.testing.assert_allclose(pressure, P, rtol=1e-8)
    assert h["penetration_max"][-1] == pytest.approx(pen.max(), rel=1e-9)


def test_penetration_falls_as_penalty_grows():
    pens = np.array([pfemx.run(scene(_anvil(f)), progress=False).history["penetration_max"][-1]
                     for f in (1e2, 1e3, 1e4)])
    # ∝ 1/κ (the contact area changes with the penetration by ~ pen·ν/h, far below 1e-6 here)
    np.testing.assert_allclose(pens[:-1] / pens[1:], 10.0, rtol=1e-6)


# ------------------------------------------------------------------------------ rounded tip
R_TIP, GAP0, V_TOOL, NX = 1.0, 0.01, 0.03, 16
GAMMA, ALPHA = 10.0, 6.0


@pytest.fixture(scope="module")
def indentation():
    """Block 1 × 0.25 × 0.5 held on its top; the tip (bisector +z, edge along y) starts GAP0 below
    the bottom face and rises at V_TOOL: contact from t = GAP0/V_TOOL = 1/3 s, 0.02 mm deep at 1 s."""
    d = copy.deepcopy(BLOCK)
    d["geometry"] = {"type": "box", "lower": [0, 0, 0], "upper": [1, 0.25, 0.5], "divisions": [NX, 1, 4]}
    d["regions"] = {"top": {"plane": {"axis": "z", "value": 0.5}}, "bottom": {"plane": {"axis": "z", "value": 0.0}},
                    "y0": {"plane": {"axis": "y", "value": 0.0}}, "y1": {"plane": {"axis": "y", "value": 0.25}}}
    d["bc"] = [{"region": "top", "type": "displacement", "ux": 0.0, "uy": 0.0, "uz": 0.0},
               {"region": "y0", "type": "symmetry"}, {"region": "y1", "type": "symmetry"}]
    c, f = _tip_up(GAMMA, ALPHA)
    d["contact"] = {"tool": [{"name": "tool", "radius": R_TIP, "rake_angle": GAMMA, "flank_angle": ALPHA,
                              "tip": [0.5, 0.1, -R_TIP - GAP0], "cutting_direction": c, "feed_direction": f,
                              "velocity": [0.0, 0.0, V_TOOL], "region": "bottom"}]}
    d["time"] = {"end": 1.0, "dt": 0.1, "dt_max": 0.1}
    d["solver"] = {"rtol": 1e-10}
    xs = np.linspace(0.0, 1.0, NX + 1)
    probes = {f"{row}{i}": [float(x), y, 0.0] for row, y in (("b", 0.0), ("t", 0.25)) for i, x in enumerate(xs)}
    d["output"] = {"fields": False, "probes": probes}  # both rows of particles of the bottom face
    sc = scene(d)
    r = pfemx.run(sc, progress=False)
    assert r.completed
    h = r.history
    def positions(step):
        return np.array([[p[k] + h[f"{name}_u{c}"][step] for k, c in enumerate("xyz")] for name, p in probes.items()])

    tool = sc.tools[0]
    proj = dataclasses.replace(cutting_tool(tool), tip=tool.tip_at(1.0)).closest_point(positions(-1))
    proj = type(proj)(*(a.reshape(2, NX + 1, *a.shape[1:]) for a in proj))  # rows y = 0 and y = 0.25
    # contributory areas A_I on the configuration the last step started from (the mesh of the step):
    # the box mesh splits the bottom square i along (b_i, t_(i+1))
    b, t = np.arange(NX), np.arange(NX) + NX + 1
    faces = np.r_[np.c_[b, b + 1, t + 1], np.c_[b, t + 1, t]]
    areas = contributory_area(positions(-2), faces).reshape(2, NX + 1)
    kappa = 1000.0 * sc.material.E / r.summary["h_min"]
    return r, proj, kappa, areas


def test_tip_pressure_symmetric_and_largest_under_the_tip(indentation):
    r, proj, kappa, areas = indentation
    p = kappa * np.maximum(-proj.gap, 0.0)  # contact pressure per particle [MPa], rows y = 0, 0.25
    contact = p > 0
    assert 5 <= contact.sum(axis=1).min() and contact.sum(axis=1).max() <= 9 and np.all(proj.zone[contact] == Zone.TIP)
    mid = NX // 2
    assert np.all(np.argmax(p, axis=1) == mid)  # largest under the tip
    assert np.all(np.diff(p[:, : mid + 1]) >= 0) and np.all(np.diff(p[:, mid:]) <= 0)  # falls away from it
    # symmetric about the tip: mirrored particles carry the same pressure (to the 3 % asymmetry of
    # the tetrahedra of the box mesh, which are not mirror-symmetric), and no net lateral force
    np.testing.assert_allclose(p, p[:, ::-1], atol=0.05 * p.max())
    h = r.history
    assert abs(h["Fx_tool"][-1]) < 1e-3 * abs(h["Fz_tool"][-1])
    # the force on the tool is minus the sum of the particle forces κ A_I⟨−g⟩n (eq. 39) over the face
    f = ((areas * p)[..., None] * proj.normal).sum(axis=(0, 1))
    np.testing.assert_allclose([h["Fx_tool"][-1], h["Fz_tool"][-1]], -f[[0, 2]], rtol=1e-6, atol=1e-6 * abs(f[2]))


def test_moving_tool_follows_tip_plus_velocity_times_t(indentation):
    r, *_ = indentation
    h = r.history
    t = h["time"]
    before = t < GAP0 / V_TOOL - 1e-9
    assert before.sum() == 3 and np.all(h["Fz_tool"][before] == 0.0) and np.all(h["penetration_max"][before] == 0.0)
    assert np.all(-h["Fz_tool"][~before] > 0.0) and np.all(np.diff(-h["Fz_tool"][~before]) > 0)
    # the particle under the tip (the deepest one, see above) is penetration_max inside the tip
    # circle of centre C(t) = tip + velocity·t: ‖x − C(t)‖ = R − penetration_max at every step
    mid = f"b{NX // 2}"
    x = np.c_[0.5 + h[f"{mid}_ux"], h[f"{mid}_uy"], h[f"{mid}_uz"]][~before]
    C = np.array([0.5, 0.1, -R_TIP - GAP0]) + np.outer(t[~before], [0.0, 0.0, V_TOOL])
    dist = np.hypot(*(x - C)[:, [0, 2]].T)  # in the profile plane (the edge is along y)
    np.testing.assert_allclose(dist, R_TIP - h["penetration_max"][~before], rtol=0, atol=1e-12)
    # machining convention: Fc is the force of the tool on the workpiece along its cutting
    # direction (−F·c, F on the tool), Ff the feed force on the tool along f (F·f)
    c, f = _tip_up(GAMMA, ALPHA)
    F = np.c_[h["Fx_tool"], h["Fy_tool"], h["Fz_tool"]]
    np.testing.assert_allclose(h["Fc_tool"], -F @ c, atol=1e-12)
    np.testing.assert_allclose(h["Ff_tool"], F @ f, atol=1e-12)
    # the tool rises into the block: the block pushes it back down, against +z ...
    assert np.all(F[~before, 2] < 0)
    # ... which is against c and along f here (c has a +z part, f a −z part): the tool pushes the
    # workpiece along its cutting direction (Fc > 0) and the workpiece pushes it along +f (Ff > 0)
    assert c[2] > 0 > f[2] and np.all(h["Fc_tool"][~before] > 0) and np.all(h["Ff_tool"][~before] > 0)


# ------------------------------------------------------------------------------ Newton
def _punch(radius, depth, penalty_factor, divisions):
    """Unit block held on its top; a tip (bisector +z) touching the bottom face at t = 0 rises by
    ``depth`` in one step. The contact patch stays inside the tip zone."""
    d = copy.deepcopy(BLOCK)
    d["geometry"]["divisions"] = list(divisions)
    d["regions"] = {"top": {"plane": {"axis": "z", "value": 1.0}}, "bottom": {"plane": {"axis": "z", "value": 0.0}}}
    d["bc"] = [{"region": "top", "type": "displacement", "ux": 0.0, "uy": 0.0, "uz": 0.0}]
    c, f = _tip_up(GAMMA, ALPHA)
    d["contact"] = {"tool": [{"name": "punch", "radius": radius, "rake_angle": GAMMA, "flank_angle": ALPHA,
                              "tip": [0.5, 0.5, -radius], "cutting_direction": c, "feed_direction": f,
                              "velocity": [0.0, 0.0, depth], "region": "bottom", "penalty_factor": penalty_factor}]}
    d["time"] = {"end": 1.0, "dt": 1.0}
    d["solver"] = {"rtol": 1e-14, "atol": 1e-12}
    return d


@pytest.mark.parametrize(("radius", "depth", "penalty_factor", "divisions"), [
    (5.0, 0.05, 1000.0, (4, 4, 2)),  # stiff penalty, whole face in contact
    (0.6, 0.1, 3.0, (6, 6, 3)),  # soft penalty: penetration ≈ 2 % of R, the curvature term matters
], ids=["stiff", "soft-curved"])
def test_newton_converges_quadratically_on_a_contact_step(radius, depth, penalty_factor, divisions):
    r = pfemx.run(scene(_punch(radius, depth, penalty_factor, divisions)), progress=False)
    assert r.completed and -r.history["Fz_punch"][-1] > 0
    # round-off floor of the residual: the gap is computed from coordinates of size ~R, so each
    # contact particle's force κ A_I g carries an error ≈ ε R κ A_I; drop iterates below 100 × that
    h_face = 1.0 / divisions[0]
    floor = 100 * EPS * radius * penalty_factor * 1000.0 / r.summary["h_min"] * h_face**2
    res = r.rows[0]["residual_history"]
    res = res[res > floor]
    assert len(res) >= 4, res
    e0, e1, e2 = res[-3:]
    order = np.log(e2 / e1) / np.log(e1 / e0)
    assert order >= 1.8, (order, r.rows[0]["residual_history"])


# ------------------------------------------------------------------------------ tangent vs FD
R_FD, D0, TILT = 0.6, 0.03, 4.0


def _fd_tool(zone: str) -> dict:
    """A tool whose ``zone`` touches the bottom face of the unit block at its centre, D0 deep, with
    the zone's normal tilted by TILT from +z (the penetration varies over the face)."""
    normal_deg = {"rake": GAMMA, "flank": -90.0 - ALPHA, "tip": 0.5 * (GAMMA - 90.0 - ALPHA)}[zone]
    along_deg = {"rake": 90.0 + GAMMA, "flank": 180.0 - ALPHA}.get(zone)  # along the face, away from the tip
    c, f = (np.array(v) for v in _frame(90.0 + TILT, normal_deg))
    n = np.array([np.cos(np.radians(90.0 + TILT)), 0.0, np.sin(np.radians(90.0 + TILT))])
    tip = np.array([0.5, 0.5, 0.0]) - (R_FD - D0) * n
    if along_deg is not None:  # the whole face of the block in the face's zone
        tip -= 2.0 * (np.cos(np.radians(along_deg)) * c + np.sin(np.radians(along_deg)) * f)
    return {"name": "t", "radius": R_FD, "rake_angle": GAMMA, "flank_angle": ALPHA, "tip": tip.tolist(),
            "cutting_direction": c.tolist(), "feed_direction": f.tolist()}


@pytest.mark.parametrize("zone", ["rake", "flank", "tip"])
def test_contact_tangent_matches_finite_differences(zone):
    d = copy.deepcopy(BLOCK)
    d["geometry"]["divisions"] = [4, 4, 4]
    d["contact"] = {"tool": [_fd_tool(zone)]}
    sc = scene(d)
    model = _Model(sc, create_body(MPI.COMM_WORLD, sc.geometry, sc.base_dir), dict.fromkeys(PHASES, 0.0))
    mech, tools = model.mech, model.find("tools")
    term = tools.terms[0]
    set_iterate, R, J = tool_operators(mech, tools)
    rng = np.random.default_rng(3)
    du0 = 2e-3 * rng.uniform(-1, 1, len(mech.u_map))  # an iterate away from the mesh configuration
    delta = np.zeros(mech.w.x.array.size)
    delta[mech.u_map] = rng.uniform(-1, 1, len(mech.u_map))
    set_iterate(du0)
    Jd = J(delta)
    proj = term.now.closest_point(tools.positions()[term.nodes])
    active = (proj.gap < 0) & (proj.zone == Zone[zone.upper()])
    assert active.sum() >= 3 and np.abs(proj.gap).min() > 1e-3  # well away from the kink at g = 0
    rows = mech.u_map.reshape(-1, 3)[mech.g2v[term.nodes[active]]].ravel()
    eps = 1e-6
    fd = (R(du0 + eps * delta[mech.u_map]) - R(du0 - eps * delta[mech.u_map])) / (2 * eps)
    err = np.linalg.norm(fd[rows] - Jd[rows]) / np.linalg.norm(Jd[rows])
    assert err < 1e-6, err
    assert np.linalg.norm(fd - Jd) < 1e-6 * np.linalg.norm(Jd)
    if zone == "tip":  # the curvature term −κ⟨−g⟩∇∇g of eq. (40) is what makes it agree
        set_iterate(du0)
        term.H.x.array[:] = 0.0
        bad = J(delta)
        assert np.linalg.norm(fd[rows] - bad[rows]) > 1e-3 * np.linalg.norm(Jd[rows])
    model.destroy()
