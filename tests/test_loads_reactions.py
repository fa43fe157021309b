"""Reactions: the reaction of a condition is the force of the dofs it constrains, each shared dof
counted once (for the first condition that constrains it), free components 0."""

import copy

import numpy as np
import pytest
from scenes import BLOCK, scene

import pfemx


def _run(d: dict):
    r = pfemx.run(scene(d), progress=False)
    assert r.completed, r.message
    return r.history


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
