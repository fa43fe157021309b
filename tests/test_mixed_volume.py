"""The mixed field's volume ratio (history columns J_mixed_min / J_mixed_max, finite strain):
in a homogeneous state it equals the element det F; in a nearly incompressible Cook membrane it
stays at 1 where the element J of the P1/P1 solution does not."""

import numpy as np
import pytest
from scenes import scene, uniaxial

import pfemx
from pfemx.benchmarks.cook import cook_scene

# tier (tests/conftest.py): every test here runs a scene
pytestmark = pytest.mark.integration


@pytest.mark.parametrize("formulation", ["u-p", "u-phi"])
def test_homogeneous_state_mixed_ratio_equals_element_J(formulation):
    r = pfemx.run(scene(uniaxial(formulation, 1.5, dt=0.25)), progress=False)
    h = r.history
    assert r.completed
    J = h["volume"] / r.summary["initial_volume"]  # homogeneous: every cell's J
    np.testing.assert_allclose(h["J_min"], J, rtol=1e-9)
    np.testing.assert_allclose(h["J_mixed_min"], J, rtol=1e-9)
    np.testing.assert_allclose(h["J_mixed_max"], J, rtol=1e-9)
    assert J[-1] > 1.05  # ν = 0.3: the stretch changes the volume


def test_displacement_and_small_strain_runs_have_no_mixed_columns():
    r = pfemx.run(scene(uniaxial("u", 1.1, dt=0.5)), progress=False)
    assert r.completed
    assert "J_min" in r.history and "J_mixed_min" not in r.history and "J_mixed_max" not in r.history
    d = uniaxial("u-p", 1.001, dt=0.5)
    d["formulation"]["kinematics"] = "linear"
    d["material"]["law"] = "linear_elastic"
    r = pfemx.run(scene(d), progress=False)
    assert r.completed and not {"J_min", "J_mixed_min", "J_mixed_max"} & set(r.history)


@pytest.mark.parametrize("formulation", ["u-p", "u-phi"])
def test_thermal_expansion_enters_the_pressure_ratio(formulation):
    """With [thermal] expansion the u–p pressure pairs with τ_vol(J)/J − 3ακ(θ − θ_ref)/J: the ratio
    inverts that, at the θ the step was solved with (an adiabatic bar cooling by ≈ 0.04 K a step)."""
    d = uniaxial(formulation, 1.001, dt=0.25)
    d["material"] = {"law": "neo_hookean", "E": 206.9e3, "nu": 0.29, "density": 7.8e-9}
    d["thermal"] = {"conductivity": 0.0, "capacity": 0.46e9, "expansion": 1e-5, "initial_temperature": 293.15}
    d["solver"] = {"rtol": 1e-11}
    r = pfemx.run(scene(d), progress=False)
    h = r.history
    assert h["theta_max"][-1] < 293.15 - 0.1  # thermoelastic cooling: the thermal pressure acts
    J = h["volume"] / r.summary["initial_volume"]
    # 3α Δθ of one step is 1.3e-6: taking θ after the heat step would show as that mismatch
    np.testing.assert_allclose(h["J_mixed_min"], J, rtol=1e-12)
    np.testing.assert_allclose(h["J_mixed_max"], J, rtol=1e-12)


@pytest.mark.parametrize("formulation", ["u-p", "u-phi"])
def test_near_incompressible_cook_mixed_ratio_stays_at_one(formulation):
    s = cook_scene(4, formulation, nu=0.49999, kinematics="finite")
    r = pfemx.run(s, progress=False)
    assert r.completed
    h = r.history
    # the mixed field keeps the volume: measured J_mixed in [0.999995, 1.000002] for both
    mixed = max(np.abs(h["J_mixed_min"] - 1).max(), np.abs(h["J_mixed_max"] - 1).max())
    assert mixed < 1e-4, mixed
    # while single elements of the P1/P1 solution compress by much more: measured J_min = 0.969
    assert 1 - h["J_min"].min() > 100 * mixed, (h["J_min"].min(), mixed)
