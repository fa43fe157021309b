"""Rigid walls on 2D bodies (``geometry.dimension = 2``): plane strain and axisymmetry.

* Patch test: a pressure on the top of a block (plane strain) or a cylinder (axisymmetric)
  passes through the wall under it: the wall force is the load (per unit thickness, or the total
  over the revolved face) and every particle of the contact face penetrates the same depth —
  in axisymmetry the particle on the axis too, which a vertex rule weighted by its own radius
  (r = 0) would leave without contact area.
* A block (plane strain) and a disc-shaped cylinder (axisymmetric) bounce off a wall: it never
  passes through, the contact force is positive while it touches, and most of the kinetic
  energy comes back.
* The augmented-Lagrangian wall holds a particle on the axis at the pressure it converged to.
"""


import numpy as np
import pytest
from scenes import scene

import pfemx

# tier (tests/conftest.py): every test here runs a scene
pytestmark = pytest.mark.integration

P = 10.0  # MPa
E = 1000.0  # MPa


def _pressed(plane, formulation="u-p", wall=None, divisions=(4, 3)):
    """A 1 × 1 mm block (plane strain) or cylinder of radius 1 mm (axisymmetric, x = r) resting on
    the wall y = 0, the top pressed by P·t; x = 0 is a symmetry line (the axis)."""
    d = {
        "title": "pressed",
        "geometry": {"type": "box", "dimension": 2, "lower": [0.0, 0.0], "upper": [1.0, 1.0],
                     "divisions": list(divisions)},
        "regions": {"x0": {"plane": {"axis": "x", "value": 0.0}}, "top": {"plane": {"axis": "y", "value": 1.0}},
                    "bottom": {"plane": {"axis": "y", "value": 0.0}}},
        "material": {"law": "neo_hookean", "E": E, "nu": 0.3},
        "formulation": {"type": formulation, "plane": plane},
        "bc": [{"region": "x0", "type": "symmetry"}, {"region": "top", "type": "pressure", "value": f"{P}*t"}],
        "contact": {"wall": [{"name": "floor", "point": [0.0, 0.0], "normal": [0.0, 1.0], "penalty_factor": 1000.0,
                              "region": "bottom", **(wall or {})}]},
        "time": {"end": 1.0, "dt": 0.5},
        "solver": {"rtol": 1e-12},
        "output": {"fields": False, "probes": {"axis": [0.0, 0.0], "mid": [0.5, 0.0], "rim": [1.0, 0.0],
                                               "corner": [1.0, 1.0]}},
    }
    return d


@pytest.mark.parametrize("formulation", ["u", "u-p"])
@pytest.mark.parametrize("plane", ["strain", "axisymmetric"])
def test_2d_wall_patch_uniform_pressure(plane, formulation):
    r = pfemx.run(scene(_pressed(plane, formulation)), progress=False)
    h = r.history
    assert r.completed
    width = 1 + h["corner_ux"]  # the current top (homogeneous state): width, or radius
    area = width if plane == "strain" else np.pi * width**2  # N/mm per unit thickness, or mm²
    assert h["F_floor"][-1] == pytest.approx(P * area[-1], rel=1e-9)  # the wall carries the load
    # the same depth at every particle of the face (the axis too), κ g per unit area of the
    # configuration the step started from
    kappa = 1000.0 * E / r.summary["h_min"]
    pen = np.array([-h[f"{k}_uy"][-1] for k in ("axis", "mid", "rim")])
    np.testing.assert_allclose(pen, P * area[-1] / (kappa * area[-2]), rtol=1e-8)


def test_2d_augmented_wall_holds_the_axis_at_the_converged_pressure():
    # the multiplier takes the pressure of the first step, so the second step's penetration is
    # that of the pressure change only: (P − P/2)·A₁/(κ A₀) instead of P A₁/(κ A₀) (per step, as in
    # tests/test_contact_augmented.py), at every particle of the face
    r = pfemx.run(scene(_pressed("axisymmetric", wall={"augmented": True})), progress=False)
    h = r.history
    kappa = 1000.0 * E / r.summary["h_min"]
    area = np.pi * (1 + h["corner_ux"]) ** 2
    assert h["F_floor"][-1] == pytest.approx(P * area[-1], rel=1e-9)
    pen = np.array([-h[f"{k}_uy"][-1] for k in ("axis", "mid", "rim")])
    lam = 0.5 * P * area[-2] / np.pi  # the first step's pressure per area of its start (π mm² at t = 0)
    np.testing.assert_allclose(pen, (P * area[-1] / area[-2] - lam) / kappa, rtol=1e-6)


GAP = 0.005  # mm: the bouncing body touches the wall after 5 µs


def bounce_scene(plane, divisions=(4, 4)):
    """A 1 × 1 mm block (plane strain) or cylinder of radius 1 mm (axisymmetric) at 1 m/s towards
    the wall y = 0 of penalty factor 1, GAP above it; Δt 0.2 µs, 20 µs."""
    return {
        "title": "bounce",
        "geometry": {"type": "box", "dimension": 2, "lower": [0.0, GAP], "upper": [1.0, 1.0 + GAP],
                     "divisions": list(divisions)},
        "regions": {"x0": {"plane": {"axis": "x", "value": 0.0}}},
        "material": {"law": "neo_hookean", "E": E, "nu": 0.3, "density": 1e-9},
        "formulation": {"type": "u", "plane": plane},
        "dynamics": {"initial_velocity": [0.0, -1000.0]},
        "bc": [{"region": "x0", "type": "symmetry"}],
        "contact": {"wall": [{"name": "floor", "point": [0.0, 0.0], "normal": [0.0, 1.0], "penalty_factor": 1.0}]},
        "time": {"end": 2e-5, "dt": 2e-7},
        "output": {"fields": False, "probes": {"axis": [0.0, GAP], "rim": [1.0, GAP]}},
    }


@pytest.mark.parametrize("plane", ["strain", "axisymmetric"])
def test_2d_body_bounces_off_a_wall(plane):
    # a soft penalty (factor 1) and a step that resolves the contact (≈ 12 steps of 0.2 µs): the
    # implicit Newmark rule then keeps K + W within 2 % (measured +0.9 %); with a contact over
    # two steps (factor 100, Δt 2 µs) a penalty wall gives the block 4.6× its kinetic energy
    # back (3D alike, docs/scenes.md "contact")
    gap = GAP
    r = pfemx.run(scene(bounce_scene(plane)), progress=False)
    h = r.history
    assert r.completed
    h_min = r.summary["h_min"]
    for k in ("axis", "rim"):  # never through the wall by more than 1 % of h, the axis included
        assert (gap + h[f"{k}_uy"]).min() > -0.01 * h_min, k
    assert h["penetration_max"].max() < 0.01 * h_min  # measured 1.2e-3 h
    assert h["F_floor"].min() >= 0.0 and (h["F_floor"] > 0).sum() >= 8 and h["F_floor"][-1] == 0.0  # touched, left
    # K + W after the contact (the penalty's own ½κg² is held while it touches, outside W)
    energy = (h["kinetic_energy"] + h["strain_energy"]) / h["kinetic_energy"][0]
    assert abs(energy[-1] - 1) < 0.02 and energy.max() < 1.02
    # momentum: the wall's impulse reverses the block's velocity, 1 < ∫F dt / (m v) ≤ 2 (the part
    # of the energy left in vibration slows the rebound; measured 1.87 and 1.80)
    mass = 1e-9 * (1.0 if plane == "strain" else np.pi)  # N s²/mm (per mm of thickness, or the total)
    impulse = np.sum(h["F_floor"] * h["dt"])
    assert 1.5 < impulse / (mass * 1000.0) <= 2.0 + 1e-6
