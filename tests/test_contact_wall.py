"""Rigid plane contact by penalty: patch test (uniform pressure through the contact), penetration
p/κ falling as κ grows, and a block bouncing off a wall without passing through it."""

import copy

import numpy as np
import pytest
from scenes import BLOCK, scene

import pfemx

# tier (tests/conftest.py): every test here runs a scene or assembles forms
pytestmark = pytest.mark.integration

P = 10.0  # MPa


def _pressed_block(penalty_factor=1000.0, formulation="u-p"):
    d = copy.deepcopy(BLOCK)
    d["regions"] = {"x0": {"plane": {"axis": "x", "value": 0.0}}, "y0": {"plane": {"axis": "y", "value": 0.0}},
                    "top": {"plane": {"axis": "z", "value": 1.0}}, "bottom": {"plane": {"axis": "z", "value": 0.0}}}
    d["formulation"] = {"type": formulation}
    d["bc"] = [{"region": "x0", "type": "symmetry"}, {"region": "y0", "type": "symmetry"},
               {"region": "top", "type": "pressure", "value": f"{P}*t"}]
    d["contact"] = {"wall": [{"name": "floor", "point": [0, 0, 0], "normal": [0, 0, 1],
                              "penalty_factor": penalty_factor, "region": "bottom"}]}
    d["time"] = {"end": 1.0, "dt": 0.5}
    d["solver"] = {"rtol": 1e-12}
    d["output"] = {"fields": False, "probes": {"c00": [0, 0, 0], "c11": [1, 1, 0], "mid": [0.5, 0.5, 0],
                                               "c10": [1, 0, 0], "top": [1, 1, 1]}}
    return d


@pytest.mark.parametrize("formulation", ["u", "u-p"])
def test_contact_patch_uniform_pressure(formulation):
    r = pfemx.run(scene(_pressed_block(formulation=formulation)), progress=False)
    h = r.history
    assert r.completed
    area = (1 + h["top_ux"][-1]) * (1 + h["top_uy"][-1])  # current section (homogeneous state)
    assert h["F_floor"][-1] == pytest.approx(P * area, rel=1e-9)  # the wall carries the load
    # uniform contact pressure: every particle of the contact face penetrates the same depth,
    # κ·g per unit area of the configuration the step started from (the updated-Lagrangian mesh)
    kappa = 1000.0 * 1000.0 / r.summary["h_min"]
    area_n = (1 + h["top_ux"][-2]) * (1 + h["top_uy"][-2])
    pen = [-h[f"{k}_uz"][-1] for k in ("c00", "c11", "mid", "c10")]
    np.testing.assert_allclose(pen, P * area / (kappa * area_n), rtol=1e-8)


def test_penetration_falls_as_penalty_grows():
    pens = []
    for factor in (1e2, 1e3, 1e4):
        h = pfemx.run(scene(_pressed_block(factor)), progress=False).history
        pens.append(h["penetration_max"][-1])
    # pen ∝ 1/κ (to the 0.2 % by which the contact area itself changes with the penetration)
    np.testing.assert_allclose(np.array(pens[:-1]) / np.array(pens[1:]), 10.0, rtol=2e-3)


def _falling_block(gap: float, penalty_factor: float, end: float, dt: float) -> dict:
    """The unit block ``gap`` [mm] above the wall z = 0 at 1 m/s towards it (ρ 1e-9 N s²/mm⁴)."""
    d = copy.deepcopy(BLOCK)
    d["geometry"]["lower"] = [0, 0, gap]
    d["geometry"]["upper"] = [1, 1, 1 + gap]
    d["regions"] = {}
    d["material"] = {"law": "neo_hookean", "E": 1000.0, "nu": 0.3, "density": 1e-9}
    d["formulation"] = {"type": "u"}
    d["dynamics"] = {"initial_velocity": [0.0, 0.0, -1000.0]}
    d["contact"] = {"wall": [{"name": "floor", "point": [0, 0, 0], "normal": [0, 0, 1],
                              "penalty_factor": penalty_factor}]}
    d["time"] = {"end": end, "dt": dt}
    return d


def test_block_bounces_off_a_wall():
    d = _falling_block(0.05, 100.0, 4e-4, 2e-6)
    d["output"] = {"fields": False, "probes": {"c": [0.5, 0.5, 0.05]}}
    r = pfemx.run(scene(d), progress=False)
    h = r.history
    assert r.completed
    z = 0.05 + h["c_uz"]
    assert z.min() > -0.01 * r.summary["h_min"]  # never through the wall (by more than 1 % of h)
    assert h["F_floor"].max() > 0 and h["F_floor"][-1] == 0.0  # it touched, then left
    # it came back up. Not with its energy: this stiff wall (factor 100) stops the block within
    # two 2 µs steps, and implicit Newmark with a penalty that is not resolved in time gives it
    # back 4.6× its kinetic energy (the next test resolves the contact and conserves it)
    assert h["kinetic_energy"][-1] > 0.5 * h["kinetic_energy"][0]


def test_block_rebound_conserves_energy_when_the_contact_is_resolved():
    # a soft wall (factor 1) touched over ≈ 14 steps of 0.2 µs: K + W after the rebound within 2 %
    # of the impact's (measured 0.995–1.005 over the run), the impulse between 1.5 and 2 m v
    gap = 0.005  # mm: it touches after 5 µs
    d = _falling_block(gap, 1.0, 2e-5, 2e-7)
    r = pfemx.run(scene(d), progress=False)
    h = r.history
    assert r.completed and (h["F_floor"] > 0).sum() >= 8 and h["F_floor"][-1] == 0.0
    assert h["penetration_max"].max() < 0.01 * r.summary["h_min"]
    energy = (h["kinetic_energy"] + h["strain_energy"]) / h["kinetic_energy"][0]
    assert abs(energy[-1] - 1) < 0.02 and energy.max() < 1.02
    impulse = np.sum(h["F_floor"] * h["dt"]) / (1e-9 * 1000.0)  # / m v (mass 1e-9 N s²/mm)
    assert 1.5 < impulse <= 2.0 + 1e-6
