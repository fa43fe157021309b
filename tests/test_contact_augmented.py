"""Augmented-Lagrangian contact (``augmented = true``, docs/contact.md): the multiplier λ carried
from step to step makes the penetration that of the step's pressure change, (p − λₙ)/κ, instead
of p/κ; held loads end with no penetration; ``max_penetration`` bounds it by Uzawa updates within
the step; the wall or tool still carries the load exactly, with the same tangent (quadratic Newton)."""

import copy

import numpy as np
import pytest
from scenes import scene
from test_contact_wall import _pressed_block
from test_tool_contact import _anvil

import pfemx
from pfemx.scene import SceneError, scene_from_dict

# tier (tests/conftest.py): every test here runs a scene or assembles forms
pytestmark = pytest.mark.integration

P = 10.0  # MPa, the pressure on the block's top (both base scenes)


def _augmented(d: dict, **keys) -> dict:
    """The scene with its wall or tool augmented (``keys`` added to it) and the load ramped over
    [0, 1] s in four steps, then held until 2 s."""
    d = copy.deepcopy(d)
    (obstacle,) = d["contact"].get("wall", []) + d["contact"].get("tool", [])
    obstacle.update({"augmented": True, **keys})
    d["bc"][-1]["value"] = f"{P}*min(t, 1.0)"
    d["time"] = {"end": 2.0, "dt": 0.25, "dt_max": 0.25}
    return d


def _penalty(r) -> float:
    return 1000.0 * 1000.0 / r.summary["h_min"]  # κ = 1000 E / h_min [N/mm³], E = 1000 MPa


@pytest.mark.parametrize(("base", "force"), [(_pressed_block, "F_floor"), (_anvil, "Fc_anvil")])
def test_multiplier_carried_from_step_to_step(base, force):
    r = pfemx.run(scene(_augmented(base())), progress=False)
    assert r.completed
    h = r.history
    kappa = _penalty(r)
    t = h["time"]
    area = (1 + h["top_ux"]) * (1 + h["top_uy"])  # the loaded section (homogeneous state)
    # equilibrium is exact whatever the multiplier: the obstacle carries the load
    np.testing.assert_allclose(h[force], P * np.minimum(t, 1.0) * area, rtol=1e-9)
    # each step penetrates by its own pressure change (a plain penalty: by the whole pressure).
    # Pressures are per area of the step's mesh (updated Lagrangian): with Aₖ the loaded area after
    # step k, the multiplier of step k is λₖ = P tₖ Aₖ/Aₖ₋₁ and κ g = P tₖ₊₁ Aₖ₊₁/Aₖ − λₖ
    A = np.r_[1.0, area]
    load = P * np.minimum(t, 1.0)
    lam = np.r_[0.0, load[:-1] * A[1:-1] / A[:-2]]
    gap = (load * A[1:] / A[:-1] - lam) / kappa  # < 0: lifted off by round-off-sized amounts
    np.testing.assert_allclose(h["penetration_max"], np.maximum(gap, 0.0), rtol=1e-6, atol=1e-12)
    ramp = (t > 0.3) & (t < 1.01)  # ≈ P/4 of the plain penalty's P t
    np.testing.assert_allclose(h["penetration_max"][ramp], 0.25 * P / kappa, rtol=3e-3)
    # held load: the first step at constant load takes the multiplier to the pressure, so the
    # body leaves nothing in the obstacle but the round-off of the area change (≪ the penalty's P/κ)
    held = t > 1.26
    assert np.all(h["penetration_max"][held] < 1e-3 * P / kappa)


@pytest.mark.parametrize(("base", "force"), [(_pressed_block, "F_floor"), (_anvil, "Fc_anvil")])
def test_max_penetration_bounds_the_step(base, force):
    probe = pfemx.run(scene(_augmented(base())), progress=False)
    bound = 0.02 * P / _penalty(probe)  # 2 % of the plain penalty's penetration at full load
    r = pfemx.run(scene(_augmented(base(), max_penetration=bound)), progress=False)
    assert r.completed
    h = r.history
    assert np.all(h["penetration_max"] <= bound)
    area = (1 + h["top_ux"]) * (1 + h["top_uy"])
    np.testing.assert_allclose(h[force], P * np.minimum(h["time"], 1.0) * area, rtol=1e-9)
    # the Uzawa updates cost Newton iterations on the ramp: each update divides the penetration
    # by about κ/(κ + K) (K the block's stiffness per area, ≪ κ): a few solves per step, each short
    ramp = (h["time"] > 0.3) & (h["time"] < 1.01)
    assert np.all(h["newton_iterations"][ramp] > probe.history["newton_iterations"][ramp])
    assert np.all(h["newton_iterations"] <= 40)


def test_max_penetration_needs_augmented():
    d = _pressed_block()
    d["contact"]["wall"][0]["max_penetration"] = 1e-6
    with pytest.raises(SceneError, match=r"contact.wall\[0\]\.max_penetration.*needs augmented = true"):
        scene_from_dict(d)
    d["contact"]["wall"][0].update({"augmented": True, "max_penetration": -1.0})
    with pytest.raises(SceneError, match=r"max_penetration.*must be > 0 \[mm\]"):
        scene_from_dict(d)
    d["contact"]["wall"][0].update({"augmented": "yes", "max_penetration": 1e-6})
    with pytest.raises(SceneError, match=r"augmented.*expected true or false"):
        scene_from_dict(d)


def test_augmented_wall_keeps_quadratic_newton():
    """The multiplier is a constant of the step: the tangent of the shifted penalty is exact, so
    Newton stays quadratic (to ‖R‖ ≤ 1e-13 N in at most 4 iterations, rate ≥ 1.8 where measurable)."""
    d = _augmented(_pressed_block())
    d["solver"] = {"rtol": 1e-13, "atol": 1e-13}
    r = pfemx.run(scene(d), progress=False)
    assert r.completed
    assert max(row["newton_iterations"] for row in r.rows) <= 4
    rates = []
    for res in (row["residual_history"] for row in r.rows):
        res = res[res > 1e-11]  # above round-off
        if len(res) >= 3:
            rates.append(np.log(res[2] / res[1]) / np.log(res[1] / res[0]))
    assert rates and min(rates) > 1.8, rates


def test_multiplier_crosses_a_regeneration():
    """λ is per-particle state: a regeneration (same particles, new tessellation) keeps it, so a held
    load still leaves no penetration after it."""
    d = _augmented(_pressed_block())
    d["remesh"] = {"every": 2}
    r = pfemx.run(scene(d), progress=False)
    assert r.completed
    h = r.history
    kappa = _penalty(r)
    held = h["time"] > 1.26
    # a particle a regeneration inserts starts without a converged pressure of its own: the step
    # after an insertion may penetrate like the penalty's (≤ P/κ; with Δt 3 ulps longer 3
    # particles are inserted on the contact face: 0.25 P/κ), and the multipliers then settle again
    # within 1 % of P/κ (4.2e-9 / 5.2e-9 mm there, ~1e-16 mm without an insertion)
    fresh = np.r_[False, h["inserted"][:-1] > 0]
    assert np.all(h["penetration_max"][held & ~fresh] < 1e-2 * P / kappa)
    assert np.all(h["penetration_max"][held] <= P / kappa)
    if not h["inserted"].any():  # the same particles throughout: no penetration left at all
        assert np.all(h["penetration_max"][held] < 1e-3 * P / kappa)
