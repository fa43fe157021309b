"""Surface loads and reactions: a dead load keeps its total force under large stretch, every
load reports its applied resultant, and a reaction is the force of its own condition only.

The bar is the unit cube of tests/scenes.py on three symmetry planes (a homogeneous state, exact
for P1), so the current area of the face x = 1 is (1 + u_y)(1 + u_z) of its corner particle.
"""

import copy

import numpy as np
import pytest
from scenes import BLOCK, scene

import pfemx
from pfemx.materials.hyperelastic import uniaxial_stress_neo_hookean
from pfemx.scene import SceneError

T0 = 350.0  # MPa: the end traction; per reference area it stretches the cube by 53 %


def _bar(load: dict, reactions=("x1", "x0")) -> dict:
    d = copy.deepcopy(BLOCK)
    d["bc"] = [{"region": r, "type": "symmetry"} for r in ("x0", "y0", "z0")]
    d["bc"].append({"region": "x1", **load})
    d["output"]["reactions"] = list(reactions)
    d["output"]["probes"] = {"corner": [1.0, 1.0, 1.0]}
    return d


def _run(d: dict):
    r = pfemx.run(scene(d), progress=False)
    assert r.completed, r.message
    return r.history


def _area(h) -> np.ndarray:
    """Current area of the face x = 1 [mm²] (homogeneous lateral contraction)."""
    return (1.0 + h["corner_uy"]) * (1.0 + h["corner_uz"])


@pytest.fixture(scope="module")
def dead():
    return _run(_bar({"type": "traction", "value": [f"{T0}*t", 0.0, 0.0], "area": "reference"}))


def test_a_traction_per_reference_area_applies_its_total_force_under_large_stretch(dead):
    h = dead
    assert h["corner_ux"][-1] > 0.5  # large stretch: the face has shrunk by 22 %
    assert _area(h)[-1] < 0.8
    F = T0 * h["time"]  # t₀ A₀ with A₀ = 1 mm²
    np.testing.assert_allclose(h["load_x1_x"], F, rtol=1e-10, atol=0.0)
    assert np.all(h["load_x1_y"] == 0.0) and np.all(h["load_x1_z"] == 0.0)
    # a loaded region named in output.reactions reports the force its condition applies
    np.testing.assert_allclose(h["R_x1_x"], h["load_x1_x"], rtol=1e-14, atol=0.0)
    # and the support carries it (to the solver's tolerance)
    np.testing.assert_allclose(h["R_x0_x"], -F, rtol=1e-7)


def test_the_dead_load_stretch_is_the_uniaxial_solution_for_the_nominal_stress(dead):
    s = scene(_bar({"type": "traction", "value": [0.0, 0.0, 0.0]}))
    lam = 1.0 + dead["corner_ux"][-1]
    lt, sigma = uniaxial_stress_neo_hookean(lam, s.material.mu, s.material.kappa)
    assert 1.0 + dead["corner_uy"][-1] == pytest.approx(lt, rel=1e-7)
    assert sigma * lt**2 == pytest.approx(T0, rel=1e-6)  # nominal stress P = σ a/A₀ = t₀


def test_a_dead_load_keeps_its_total_through_regenerations():
    """A regenerated mesh inserts and removes particles; the loaded face's particles still tile
    the face x = 1 at t = 0 (their reference positions X = x − U), so the total stays t₀ A₀."""
    d = _bar({"type": "traction", "value": [f"{T0}*t", 0.0, 0.0], "area": "reference"})
    d["geometry"]["divisions"] = [3, 3, 3]
    d["remesh"] = {"every": 1}
    h = _run(d)
    assert h["inserted"].sum() > 0 and h["removed"].sum() > 0
    np.testing.assert_allclose(h["load_x1_x"], T0 * h["time"], rtol=1e-10, atol=0.0)


def test_a_traction_per_current_area_follows_the_shrinking_face():
    h = _run(_bar({"type": "traction", "value": [f"{T0}*t", 0.0, 0.0]}))
    A = _area(h)
    assert A[-1] < 0.85
    np.testing.assert_allclose(h["load_x1_x"], T0 * h["time"] * A, rtol=1e-10)
    np.testing.assert_allclose(h["R_x1_x"], h["load_x1_x"], rtol=1e-14)
    np.testing.assert_allclose(h["R_x0_x"], -h["load_x1_x"], rtol=1e-7)


def test_a_follower_pressure_reports_its_resultant_as_the_region_reaction():
    p = 150.0  # MPa: compresses the cube along x, so the face grows (by 9 %)
    h = _run(_bar({"type": "pressure", "value": f"{p}*t"}))
    A = _area(h)
    assert A[-1] > 1.08
    F = -p * h["time"] * A  # along −n = −x
    np.testing.assert_allclose(h["load_x1_x"], F, rtol=1e-10)
    assert np.abs(h["load_x1_y"]).max() < 1e-12 * np.abs(F).max()
    np.testing.assert_allclose(h["R_x1_x"], F, rtol=1e-14)
    assert h["R_x1_y"][-1] == h["load_x1_y"][-1] and h["R_x1_z"][-1] == h["load_x1_z"][-1]
    np.testing.assert_allclose(h["R_x0_x"], -F, rtol=1e-7)


# ---------------------------------------------------------------------------------- reactions
def _clamped(order=("clamp", "ground")) -> dict:
    """A block clamped at x = 0 (all components), on the ground z = 0 (u_z = 0), pulled at x = 1:
    the edge x = 0, z = 0 is constrained in z by both the clamp and the ground."""
    d = copy.deepcopy(BLOCK)
    d["geometry"]["divisions"] = [3, 2, 2]
    conds = {"clamp": {"region": "x0", "type": "displacement", "ux": 0.0, "uy": 0.0, "uz": 0.0},
             "ground": {"region": "z0", "type": "symmetry"}}
    d["bc"] = [conds[k] for k in order] + [{"region": "x1", "type": "displacement", "ux": "0.3*t"}]
    d["time"] = {"end": 1.0, "dt": 0.5}
    d["solver"] = {"rtol": 1e-12, "atol": 1e-12}
    d["output"]["reactions"] = ["x0", "z0", "x1"]
    return d


@pytest.fixture(scope="module")
def clamped():
    return {order: _run(_clamped(order)) for order in (("clamp", "ground"), ("ground", "clamp"))}


def test_the_reactions_of_all_conditions_balance_each_shared_dof_counted_once(clamped):
    for h in clamped.values():
        scale = np.abs(h["R_x1_x"]).max()
        assert scale > 10.0
        for c in "xyz":
            total = h[f"R_x0_{c}"] + h[f"R_z0_{c}"] + h[f"R_x1_{c}"]
            assert np.abs(total).max() < 1e-9 * scale, (c, total)


def test_a_free_component_has_no_reaction(clamped):
    h = clamped["clamp", "ground"]
    for c in "yz":  # the pull prescribes u_x only; the ground u_z only
        assert np.all(h[f"R_x1_{c}"] == 0.0)
    for c in "xy":
        assert np.all(h[f"R_z0_{c}"] == 0.0)


def test_a_dof_shared_by_two_conditions_belongs_to_the_first(clamped):
    a, b = clamped["clamp", "ground"], clamped["ground", "clamp"]
    # the same solution: the forces of the constrained dofs do not depend on the order
    np.testing.assert_allclose(a["R_x1_x"], b["R_x1_x"], rtol=1e-10)
    np.testing.assert_allclose(a["R_x0_z"] + a["R_z0_z"], b["R_x0_z"] + b["R_z0_z"], rtol=1e-9,
                               atol=1e-9 * np.abs(a["R_x1_x"]).max())
    # the shared edge's z force moves from the clamp to the ground when the ground comes first
    moved = a["R_x0_z"] - b["R_x0_z"]
    assert np.abs(moved).min() > 1e-3 * np.abs(a["R_x1_x"]).max()
    np.testing.assert_allclose(b["R_z0_z"] - a["R_z0_z"], moved, rtol=1e-8)


# ---------------------------------------------------------------------------------- the scene key
@pytest.mark.unit
def test_the_traction_area_key_reads_and_defaults_to_current():
    assert scene(_bar({"type": "traction", "value": [1.0, 0.0, 0.0]})).bcs[-1].area == "current"
    s = scene(_bar({"type": "traction", "value": [1.0, 0.0, 0.0], "area": "reference"}))
    assert s.bcs[-1].area == "reference"


@pytest.mark.unit
@pytest.mark.parametrize(("load", "message"), [
    ({"type": "traction", "value": [1.0, 0.0, 0.0], "area": "initial"}, r"expected one of \['current', 'reference'\]"),
    ({"type": "pressure", "value": 1.0, "area": "reference"}, "not a key of a 'pressure' condition"),
])
def test_a_wrong_area_is_refused(load, message):
    with pytest.raises(SceneError, match=message) as e:
        scene(_bar(load))
    assert e.value.key == "bc[3].area"
