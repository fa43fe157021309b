"""The frozen contact set of a tool (``active_set = "frozen"``, :mod:`pfemx.effects.tools`).

The set 𝒜 of particles the penalty acts on is fixed through a Newton solve, with the pressure
κ a (−g) extended to g > 0 (a tension), and checked after it. Checked here:

* validation: the mode's values and the tolerance's rules, one line each;
* the residual of a frozen set is smooth: the tangent matches central differences of it for a
  particle the differences carry across the tool's surface (with the default set they do not);
* the outer check: a particle of 𝒜 pulled off the tool (in tension) leaves it, one outside that
  penetrates joins it, and the check then finds nothing to change;
* a patch and an indentation whose set is right: the converged answer is the plain penalty's.
"""

import copy

import numpy as np
import pytest
from scenes import scene
from tangent import tool_operators
from test_tool_contact_2d import ANVIL, _block, indentation_block

import pfemx
from pfemx._dolfinx import MPI
from pfemx.geometry import create_body
from pfemx.scene import SceneError, scene_from_dict
from pfemx.simulation import PHASES, _Model

P = 10.0  # MPa, the top pressure of the block (test_tool_contact_2d)


def _frozen(tool: dict, mode: str = "frozen", **keys) -> dict:
    return {**tool, "active_set": mode, **keys}


# ------------------------------------------------------------------------------ validation
@pytest.mark.unit
@pytest.mark.parametrize(("edit", "expected"), [
    ({"active_set": "fixed"}, r"active_set'.*expected one of \['iterate', 'frozen', 'grow'\], got 'fixed'"),
    ({"active_set": "frozen", "active_set_tolerance": 1.0}, r"active_set_tolerance'.*must lie in \(0, 1\)"),
    ({"active_set_tolerance": 1e-3}, r"active_set_tolerance'.*needs active_set = \"frozen\" or \"grow\""),
], ids=["mode", "tolerance", "needs-frozen"])
def test_bad_active_set_keys_are_one_line(edit, expected):
    with pytest.raises(SceneError, match=rf"^scene key 'contact.tool\[0\]\.{expected}") as err:
        scene_from_dict(_block(tool={**ANVIL, **edit}))
    assert "\n" not in str(err.value)


@pytest.mark.unit
def test_default_set_follows_the_iterate():
    (t,) = scene_from_dict(_block()).tools
    assert t.active_set == "iterate" and t.active_set_tolerance == 0.01
    (t,) = scene_from_dict(_block(tool=_frozen(ANVIL, "grow", active_set_tolerance=1e-3))).tools
    assert t.active_set == "grow" and t.active_set_tolerance == 1e-3


# ------------------------------------------------------------------------------ smooth residual
def _model(tool: dict):
    """The 4 × 4 block over ``tool`` built alone (no run), its mechanics and Tools effect."""
    d = _block(divisions=(4, 4), tool=tool)
    d["bc"] = []
    sc = scene(d)
    model = _Model(sc, create_body(MPI.COMM_WORLD, sc.geometry, sc.base_dir), dict.fromkeys(PHASES, 0.0))
    return model, model.mech, model.find("tools")


#: the rake face tilted by 4° under the bottom face (test_tool_contact_2d's "rake" zone)
_A = np.radians(4.0)
_C, _F = [-np.sin(_A), np.cos(_A)], [np.cos(_A), np.sin(_A)]
TILTED = {"name": "t", "radius": 0.6, "rake_angle": 0.0, "flank_angle": 10.0, "cutting_direction": _C,
          "feed_direction": _F, "tip": (np.array([0.5, 0.03]) - 0.6 * np.array(_C) - 2.0 * np.array(_F)).tolist()}


def _on_the_surface(mech, tools, du0, k):
    """``du0`` with boundary particle ``k`` of the tool moved along its normal onto g = 1e-9 mm."""
    term = tools.terms[0]
    x = tools.positions()[term.nodes[k]]
    p = term.now.closest_point(x[None])
    du = du0.reshape(-1, 2).copy()
    du[mech.g2v[term.nodes[k]]] += (1e-9 - p.gap[0]) * p.normal[0, :2]
    return du.ravel()


@pytest.mark.integration
@pytest.mark.parametrize("mode", ["frozen", "iterate"])
def test_frozen_set_residual_is_smooth_across_the_surface(mode):
    """A particle of 𝒜 on the tool's surface (g = 1e-9 mm): differences of ±1e-6 carry it to either
    side. The frozen set's residual is smooth there, so its tangent matches them; the default's
    has the kink of ⟨−g⟩ and its tangent (one side's) does not."""
    model, mech, tools = _model(_frozen(TILTED) if mode == "frozen" else TILTED)
    term = tools.terms[0]
    set_iterate, R_of, J = tool_operators(mech, tools)
    tools.update(1.0, 0.0)
    rng = np.random.default_rng(5)
    du0 = 2e-3 * rng.uniform(-1, 1, len(mech.u_map))
    set_iterate(du0)
    g0 = term.now.closest_point(tools.positions()[term.nodes]).gap
    k = int(np.argmin(np.abs(g0)))  # the particle nearest the surface goes onto it
    du0 = _on_the_surface(mech, tools, du0, k)
    set_iterate(du0)
    proj = term.now.closest_point(tools.positions()[term.nodes])
    assert abs(proj.gap[k] - 1e-9) < 1e-12 and (proj.gap < 0).sum() >= 3
    if mode == "frozen":  # 𝒜: every particle of the face that touches or penetrates, and k
        term.active.x.array[tools._maps[0][term.nodes]] = (proj.gap < 1e-6).astype(float)
    delta = np.zeros(mech.w.x.array.size)
    delta[mech.u_map] = rng.uniform(-1, 1, len(mech.u_map))
    normal_step = abs(delta[mech.u_map].reshape(-1, 2)[mech.g2v[term.nodes[k]]] @ proj.normal[k, :2])
    eps = 1e-6
    assert normal_step * eps > 1e-2 * 1e-6  # the differences cross g = 0 at particle k
    set_iterate(du0)
    Jd = J(delta)
    fd = (R_of(du0 + eps * delta[mech.u_map]) - R_of(du0 - eps * delta[mech.u_map])) / (2 * eps)
    err = np.linalg.norm(fd - Jd) / np.linalg.norm(Jd)
    if mode == "frozen":
        assert err < 1e-6
    else:
        assert err > 1e-3
    model.destroy()


# ------------------------------------------------------------------------------ outer check
@pytest.mark.integration
def test_outer_check_releases_tension_and_adds_penetration():
    """The block on the rake face y = 0: pushed 1 µm in, every bottom particle joins 𝒜 (there
    from the start: g = 0 < ε); lifted 1 µm off, 𝒜 holds it in tension until the check releases
    every one of them; pushed in again, the check adds them back."""
    model, mech, tools = _model(_frozen(ANVIL))
    term = tools.terms[0]
    m1 = tools._maps[0]
    set_iterate, _, _ = tool_operators(mech, tools)
    tools.update(1.0, 0.0)
    lift = np.zeros(len(mech.u_map))
    lift.reshape(-1, 2)[:, 1] = 1e-3  # mm, the block rigidly off the face
    set_iterate(-lift)
    tools.choose_sets()
    bottom = term.active.x.array[m1[term.nodes]] > 0.5
    assert bottom.sum() == 5  # the bottom edge's particles (4 divisions)
    assert not tools.update_sets()  # pressed: nothing to change

    def force_y():
        set_iterate(lift)
        return tools.forces()["Fy_anvil"]

    assert force_y() > 0.0  # the frozen set pulls the lifted block down: the tool is pulled up
    assert tools.update_sets()  # every particle of 𝒜 is in tension beyond ε: released
    assert not np.any(term.active.x.array > 0.5)
    assert force_y() == 0.0 and not tools.update_sets()
    set_iterate(-lift)
    assert tools.update_sets()  # pushed in again: the penetrating particles join
    assert np.array_equal(term.active.x.array[m1[term.nodes]] > 0.5, bottom)
    assert not tools.update_sets() and tools.judge(1.0) is None
    set_iterate(lift)
    assert "still wrong at 5 particles" in tools.judge(1.0)
    model.destroy()


# ------------------------------------------------------------------------------ same answer
@pytest.mark.integration
@pytest.mark.parametrize("mode", ["frozen", "grow"])
def test_frozen_set_patch_gives_the_penalty_answer(mode):
    """The block pressed by P on the rake face: 𝒜 (the bottom edge) is right from the start, so
    the frozen run is the plain penalty's to round-off, without an outer pass."""
    d = _block()
    d["output"]["probes"] = {"c0": [0.0, 0.0], "mid": [0.5, 0.0], "c1": [1.0, 0.0]}
    plain = pfemx.run(scene(copy.deepcopy(d)), progress=False)
    d["contact"]["tool"] = [_frozen(ANVIL, mode)]
    frozen = pfemx.run(scene(d), progress=False)
    assert plain.completed and frozen.completed
    for k in ("Fx_anvil", "Fy_anvil", "penetration_max", "c0_uy", "mid_uy", "c1_ux"):
        np.testing.assert_allclose(frozen.history[k], plain.history[k], rtol=1e-9, atol=1e-14)
    assert np.array_equal(frozen.history["newton_iterations"], plain.history["newton_iterations"])


@pytest.mark.integration
@pytest.mark.parametrize("mode", ["frozen", "grow"])
def test_frozen_set_indentation_gives_the_penalty_answer(mode):
    """The rounded tip rising into the block (test_tool_contact_2d's indentation): the contact zone
    grows step by step, the outer check (growing: the iterate) adds the particles the tip reaches,
    and the converged forces and gaps are the plain penalty's to round-off (here no particle at
    the edge of the zone lies within the band of τ = 1 % of the peak pressure)."""
    d = indentation_block()
    d["output"]["probes"] = {"mid": [0.5, 0.0], "side": [0.375, 0.0]}
    plain = pfemx.run(scene(copy.deepcopy(d)), progress=False)
    d["contact"]["tool"] = [_frozen(d["contact"]["tool"][0], mode)]
    frozen = pfemx.run(scene(d), progress=False)
    assert plain.completed and frozen.completed
    hp, hf = plain.history, frozen.history
    assert hp["Fy_tool"][-1] < 0 and hp["mid_uy"][-1] > 1e-2  # the tip 0.02 mm into the block
    scale = np.abs(hp["Fy_tool"]).max()
    for k in ("Fx_tool", "Fy_tool"):
        np.testing.assert_allclose(hf[k], hp[k], rtol=0, atol=1e-8 * scale)
    np.testing.assert_allclose(hf["penetration_max"], hp["penetration_max"], rtol=1e-6, atol=0)
    for k in ("mid_uy", "side_uy", "side_ux"):
        np.testing.assert_allclose(hf[k], hp[k], rtol=0, atol=1e-12)  # mm
