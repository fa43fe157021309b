"""Cutting tools on plane-strain bodies (``geometry.dimension = 2``, ``formulation.plane = "strain"``).

The tool is its profile in the plane (rake and flank lines joined by the tip circle): the scene
gives ``tip``, ``cutting_direction``, ``feed_direction`` and ``velocity`` with two components and
the forces come per unit thickness [N/mm]. Checked here:

* validation: two components, no ``width``/``inclination``, no axisymmetric body;
* patch test: a block pressed on the rake face carries the load through the tool, every particle
  of the face penetrating the same depth (the 3D patch test's numbers per unit thickness);
* the block indented by the tip: the force is minus the sum of the particle forces κ A_I⟨−g⟩n
  (eq. 39) and the contact is symmetric under the tip;
* the assembled tangent of the contact and friction terms against finite differences;
* a block dragged over the rake face slides at Ff = μ Fc.
"""

import copy
import dataclasses
import re

import numpy as np
import pytest
from scenes import scene
from tangent import tool_operators

import pfemx
from pfemx._dolfinx import MPI
from pfemx.effects.tools import cutting_tool
from pfemx.geometry import create_body
from pfemx.scene import SceneError, scene_from_dict
from pfemx.simulation import PHASES, _Model
from pfemx.tools import Zone

P, E = 10.0, 1000.0  # MPa

#: rake face y = 0 (γ = 0, c = +y, f = +x) over x > −2: the tip far to the side
ANVIL = {"name": "anvil", "radius": 0.5, "rake_angle": 0.0, "flank_angle": 10.0, "tip": [-2.0, -0.5],
         "cutting_direction": [0.0, 1.0], "feed_direction": [1.0, 0.0], "region": "bottom"}


def _block(divisions=(4, 4), formulation="u-p", tool=None, **sections):
    """A 1 × 1 mm plane-strain block over the tool; x = 0 a symmetry line."""
    d = {
        "title": "block 2d",
        "geometry": {"type": "box", "dimension": 2, "lower": [0.0, 0.0], "upper": [1.0, 1.0],
                     "divisions": list(divisions)},
        "regions": {"x0": {"plane": {"axis": "x", "value": 0.0}}, "top": {"plane": {"axis": "y", "value": 1.0}},
                    "bottom": {"plane": {"axis": "y", "value": 0.0}}},
        "material": {"law": "neo_hookean", "E": E, "nu": 0.3},
        "formulation": {"type": formulation, "plane": "strain"},
        "bc": [{"region": "x0", "type": "symmetry"}, {"region": "top", "type": "pressure", "value": f"{P}*t"}],
        "contact": {"tool": [dict(tool or ANVIL)]},
        "time": {"end": 1.0, "dt": 0.5},
        "solver": {"rtol": 1e-12},
        "output": {"fields": False},
    }
    d.update(sections)
    return d


# ------------------------------------------------------------------------------ validation
@pytest.mark.unit
def test_2d_tool_takes_the_profile_in_its_plane():
    s = scene_from_dict(_block())
    (t,) = s.tools
    assert t.tip == (-2.0, -0.5, 0.0) and t.cutting_direction == (0.0, 1.0, 0.0) and t.velocity == (0.0, 0.0, 0.0)


@pytest.mark.unit
@pytest.mark.parametrize(("edit", "key", "expected"), [
    ({"tip": [-2.0, -0.5, 0.0]}, "contact.tool[0].tip", r"expected a list of 2 numbers"),
    ({"velocity": [1.0, 0.0, 0.0]}, "contact.tool[0].velocity", r"expected a list of 2 numbers"),
    ({"width": 1.0}, "contact.tool[0].width", r"does not apply to a 2D body"),
    ({"inclination": 10.0}, "contact.tool[0].inclination", r"does not apply to a 2D body"),
], ids=["tip", "velocity", "width", "inclination"])
def test_bad_2d_tool_names_the_key(edit, key, expected):
    with pytest.raises(SceneError, match=rf"^scene key '{re.escape(key)}'.*{expected}"):
        scene_from_dict(_block(tool={**ANVIL, **edit}))


@pytest.mark.unit
def test_axisymmetric_body_refuses_a_tool():
    d = _block()
    d["formulation"]["plane"] = "axisymmetric"
    with pytest.raises(SceneError, match=r"^scene key 'contact.tool'.*plane-strain or 3D body"):
        scene_from_dict(d)


# ------------------------------------------------------------------------------ patch test
@pytest.mark.integration
@pytest.mark.parametrize("formulation", ["u", "u-p"])
def test_2d_tool_patch_uniform_pressure(formulation):
    d = _block(formulation=formulation)
    d["output"]["probes"] = {"c0": [0.0, 0.0], "mid": [0.5, 0.0], "c1": [1.0, 0.0], "corner": [1.0, 1.0]}
    r = pfemx.run(scene(d), progress=False)
    h = r.history
    assert r.completed and "Fz_anvil" not in h
    width = 1 + h["corner_ux"]  # the current top (homogeneous state)
    # the tool carries the load per unit thickness: −P w along y (its cutting direction)
    assert -h["Fy_anvil"][-1] == pytest.approx(P * width[-1], rel=1e-9)
    assert h["Fc_anvil"][-1] == -h["Fy_anvil"][-1] and abs(h["Fx_anvil"][-1]) < 1e-9
    assert h["Ff_anvil"][-1] == h["Fx_anvil"][-1]
    # the same depth at every particle of the face, P w/(κ w_n) (κ per unit area of the step's start)
    kappa = 1000.0 * E / r.summary["h_min"]
    pen = np.array([-h[f"{k}_uy"][-1] for k in ("c0", "mid", "c1")])
    np.testing.assert_allclose(pen, P * width[-1] / (kappa * width[-2]), rtol=1e-8)
    assert h["penetration_max"][-1] == pytest.approx(pen.max(), rel=1e-9)


# ------------------------------------------------------------------------------ rounded tip
R_TIP, GAP0, V_TOOL, NX = 1.0, 0.01, 0.03, 16


def _tip_up(gamma=10.0, alpha=6.0):
    """(c, f) in the plane turning the bisector of the tip sector (between n_r and n_f) to +y."""
    psi = np.radians(90.0 - 0.5 * (gamma - 90.0 - alpha))
    return [float(np.cos(psi)), float(np.sin(psi))], [float(-np.sin(psi)), float(np.cos(psi))]


def indentation_block(**tool_keys) -> dict:
    """Block 1 × 0.5 held on its top; the tip (bisector +y) starts GAP0 below the bottom and rises
    at V_TOOL: contact from t = 1/3 s, 0.02 mm deep at 1 s (10 steps). ``tool_keys`` are added to
    the tool's table."""
    c, f = _tip_up()
    tool = {"name": "tool", "radius": R_TIP, "rake_angle": 10.0, "flank_angle": 6.0, "tip": [0.5, -R_TIP - GAP0],
            "cutting_direction": c, "feed_direction": f, "velocity": [0.0, V_TOOL], "region": "bottom",
            **tool_keys}
    d = _block(divisions=(NX, 4), tool=tool)
    d["geometry"]["upper"] = [1.0, 0.5]
    d["regions"]["top"] = {"plane": {"axis": "y", "value": 0.5}}
    d["bc"] = [{"region": "top", "type": "displacement", "ux": 0.0, "uy": 0.0}]
    d["time"] = {"end": 1.0, "dt": 0.1, "dt_max": 0.1}
    d["solver"] = {"rtol": 1e-10}
    return d


@pytest.mark.integration
def test_2d_tip_indentation_force_is_the_sum_of_the_particle_forces():
    """The rounded tip rising into a block (:func:`indentation_block`): the force is minus the sum
    of the particle forces κ L⟨−g⟩n."""
    d = indentation_block()
    c = d["contact"]["tool"][0]["cutting_direction"]
    xs = np.linspace(0.0, 1.0, NX + 1)
    d["output"]["probes"] = {f"b{i}": [float(x), 0.0] for i, x in enumerate(xs)}
    sc = scene(d)
    r = pfemx.run(sc, progress=False)
    assert r.completed
    h = r.history

    def positions(step):
        return np.array([[x + h[f"b{i}_ux"][step], h[f"b{i}_uy"][step], 0.0] for i, x in enumerate(xs)])

    t = sc.tools[0]
    proj = dataclasses.replace(cutting_tool(t), tip=t.tip_at(1.0)).closest_point(positions(-1))
    p = 1000.0 * E / r.summary["h_min"] * np.maximum(-proj.gap, 0.0)  # pressure per particle [MPa]
    contact = p > 0
    assert 5 <= contact.sum() <= 9 and np.all(proj.zone[contact] == Zone.TIP)
    mid = NX // 2
    assert np.argmax(p) == mid and np.all(np.diff(p[: mid + 1]) >= 0) and np.all(np.diff(p[mid:]) <= 0)
    np.testing.assert_allclose(p, p[::-1], atol=0.05 * p.max())  # symmetric (to the mesh's diagonals)
    # contributory lengths L_I of the bottom edge on the configuration the last step started from
    e = np.linalg.norm(np.diff(positions(-2), axis=0), axis=1)  # the bottom edges' lengths
    L = 0.5 * (np.r_[e, 0.0] + np.r_[0.0, e])
    force = ((L * p)[:, None] * proj.normal[:, :2]).sum(axis=0)  # on the workpiece, per unit thickness
    np.testing.assert_allclose([h["Fx_tool"][-1], h["Fy_tool"][-1]], -force, rtol=1e-6, atol=1e-6 * abs(force[1]))
    assert h["Fc_tool"][-1] == pytest.approx(-(h["Fx_tool"][-1] * c[0] + h["Fy_tool"][-1] * c[1]), rel=1e-12)
    assert h["Fc_tool"][-1] > 0 and h["Ff_tool"][-1] > 0


# ------------------------------------------------------------------------------ tangent vs FD
@pytest.mark.integration
@pytest.mark.parametrize("zone", ["rake", "tip", "friction"])
def test_2d_contact_tangent_matches_finite_differences(zone):
    R, D0 = 0.6, 0.03
    if zone == "tip":  # the tip circle 0.08 mm into the bottom face at its centre (3 particles), bisector +y
        D0 = 0.08
        c, f = _tip_up()
        tool = {"name": "t", "radius": R, "rake_angle": 10.0, "flank_angle": 6.0, "tip": [0.5, D0 - R],
                "cutting_direction": c, "feed_direction": f}
    else:  # the rake face tilted by 4° under the bottom face, D0 deep at its centre
        a = np.radians(4.0)
        c, f = [-np.sin(a), np.cos(a)], [np.cos(a), np.sin(a)]
        tool = {"name": "t", "radius": R, "rake_angle": 0.0, "flank_angle": 10.0, "cutting_direction": c,
                "feed_direction": f, "tip": (np.array([0.5, D0]) - R * np.array(c) - 2.0 * np.array(f)).tolist()}
        if zone == "friction":
            tool["friction"] = 0.3
    d = _block(divisions=(4, 4), tool=tool)
    d["bc"] = []
    sc = scene(d)
    model = _Model(sc, create_body(MPI.COMM_WORLD, sc.geometry, sc.base_dir), dict.fromkeys(PHASES, 0.0))
    mech, tools = model.mech, model.find("tools")
    term = tools.terms[0]
    set_iterate, R_of, J = tool_operators(mech, tools)
    tools.update(1.0, 0.0)  # a step of 1 s with the tool at rest: the slip is the displacement

    rng = np.random.default_rng(5)
    du0 = 2e-3 * rng.uniform(-1, 1, len(mech.u_map))
    if zone == "friction":  # slide along +x by 5 µm: past the elastic slip μ p/ε_T, on the cone
        du0.reshape(-1, 2)[:, 0] += 5e-3
    delta = np.zeros(mech.w.x.array.size)
    delta[mech.u_map] = rng.uniform(-1, 1, len(mech.u_map))
    set_iterate(du0)
    Jd = J(delta)
    proj = term.now.closest_point(tools.positions()[term.nodes])
    want = Zone.TIP if zone == "tip" else Zone.RAKE
    active = (proj.gap < 0) & (proj.zone == want)
    assert active.sum() >= 3 and np.abs(proj.gap).min() > 1e-3  # away from the kink at g = 0
    eps = 1e-6
    fd = (R_of(du0 + eps * delta[mech.u_map]) - R_of(du0 - eps * delta[mech.u_map])) / (2 * eps)
    assert np.linalg.norm(fd - Jd) < 1e-6 * np.linalg.norm(Jd)
    if zone == "tip":  # the curvature term −κ⟨−g⟩∇∇g of eq. (40) is what makes it agree
        set_iterate(du0)
        term.H.x.array[:] = 0.0
        assert np.linalg.norm(fd - J(delta)) > 1e-3 * np.linalg.norm(Jd)
    if zone == "friction":  # the friction term is in the residual and its tangent
        set_iterate(du0)
        t_k = term.t_k.x.array.reshape(-1, 2)
        assert np.abs(t_k[:, 0]).max() > 0.1 * P
        term.D.x.array[:] = 0.0
        assert np.linalg.norm(fd - J(delta)) > 1e-3 * np.linalg.norm(Jd)
    model.destroy()


# ------------------------------------------------------------------------------ friction
MU = 0.3


@pytest.mark.integration
def test_2d_dragged_block_slides_at_mu_times_the_normal_force():
    """Pressed by P on the rake face (t ≤ 1), then its top dragged along +x by 0.06 mm."""
    d = _block(tool={**ANVIL, "friction": MU})
    d["bc"] = [{"region": "top", "type": "traction", "value": [0.0, f"-{P}*min(t, 1)"]},
               {"region": "top", "type": "displacement", "ux": "0.06*max(t - 1, 0)"}]
    d["time"] = {"end": 2.0, "dt": 0.125, "dt_max": 0.125}
    d["solver"] = {"rtol": 1e-12, "atol": 1e-10, "linesearch": "bt"}
    r = pfemx.run(scene(copy.deepcopy(d)), progress=False)
    assert r.completed, r.summary["message"]
    h = r.history
    N = -h["Fy_anvil"]
    ratio = h["Fx_anvil"] / N
    assert np.all(N > 0) and np.all(ratio <= MU * (1 + 1e-9))  # never beyond the cone
    assert abs(ratio[-1] / MU - 1) < 2e-3  # sliding at the end
    assert N[-1] == pytest.approx(P * 1.0, rel=2e-2)  # the traction's total per unit thickness
    assert h["Ff_anvil"][-1] == h["Fx_anvil"][-1]
