"""Thermal coupling: adiabatic heating by plastic work, thermoelastic cooling, heat-flux balance,
and a scene without [thermal] building no temperature field."""

import copy

import numpy as np
import pytest
from scenes import scene, uniaxial
from scipy.integrate import solve_ivp

import pfemx
from pfemx.materials.hardening import Voce

RHO, C, CHI = 7.8e-9, 0.46e9, 0.9  # seed Table 1 (N s²/mm⁴, mm²/(s² K), -)
THETA0 = 293.15
VOCE = {"hardening": "voce", "sigma_y": 450.0, "K_inf": 715.0, "delta": 16.93, "H": 129.24}


def _adiabatic_bar(softening: bool, steps: int, stretch=1.7, alpha=0.0):
    d = uniaxial("u-p", stretch, dt=1.0 / steps)
    d["material"] = {"law": "neo_hookean", "E": 206.9e3, "nu": 0.29, "density": RHO}
    d["plasticity"] = dict(VOCE, **({"w0": 0.002, "wh": 0.002} if softening else {}))
    d["thermal"] = {"conductivity": 0.0, "capacity": C, "expansion": alpha, "taylor_quinney": CHI,
                    "initial_temperature": THETA0}
    d["solver"] = {"rtol": 1e-11}
    return d


def _reference(ep: float, softening: bool) -> float:
    """θ(ēᵖ) from dθ/dē = χ σ_y(ē, θ)/(ρc), integrated to 1e-12 (independent of the FE code)."""
    law = Voce(450.0, 715.0, 16.93, 129.24, *( (0.002, 0.002) if softening else (0.0, 0.0)))
    sol = solve_ivp(lambda e, th: CHI * law(e, 0.0, 1.0, th)[0] / (RHO * C), [0, ep], [THETA0],
                    rtol=1e-12, atol=1e-12)
    return float(sol.y[0, -1])


@pytest.mark.unit
def test_reference_reproduces_the_derived_values():
    # benchmark notes (derived by hand from seed Table 1, w0 = 0.002): 14.7 / 31.7 / 48.8 / 82.2 K
    got = [_reference(e, True) - THETA0 for e in (0.1, 0.2, 0.3, 0.5)]
    np.testing.assert_allclose(got, [14.7, 31.7, 48.8, 82.2], atol=0.05)


def test_adiabatic_heating_without_softening():
    r = pfemx.run(scene(_adiabatic_bar(False, 40)), progress=False)
    h = r.history
    assert r.completed and h["ep_max"][-1] > 0.45
    assert h["theta_max"][-1] - h["theta_min"][-1] < 1e-8  # homogeneous
    dT, ref = h["theta_max"][-1] - THETA0, _reference(h["ep_max"][-1], False) - THETA0
    assert dT == pytest.approx(ref, rel=2e-3)


def test_adiabatic_heating_with_thermal_softening_converges_first_order():
    errs = []
    for steps in (20, 40):
        h = pfemx.run(scene(_adiabatic_bar(True, steps)), progress=False).history
        errs.append(abs((h["theta_max"][-1] - THETA0) / (_reference(h["ep_max"][-1], True) - THETA0) - 1))
    # the isothermal split lags the temperature by one step: first order in Δt
    assert errs[1] < 0.6 * errs[0] and errs[1] < 5e-3, errs


def test_thermoelastic_cooling_in_elastic_tension():
    # below yield: ΔT = −3ακ θ ln J / (ρc) to first order (benchmark notes: ≈ −αθ₀σ/(ρc) at yield)
    d = _adiabatic_bar(False, 4, stretch=1.001, alpha=1e-5)
    r = pfemx.run(scene(d), progress=False)
    h = r.history
    assert h["ep_max"][-1] == 0.0
    J = h["volume"][-1] / r.summary["initial_volume"]
    kappa = 206.9e3 / (3 * (1 - 2 * 0.29))
    expected = -3e-5 * kappa * THETA0 * np.log(J) / (RHO * C)
    assert h["theta_max"][-1] - THETA0 == pytest.approx(expected, rel=1e-3)
    sigma = h["R_x1_x"][-1] / ((1 + h["corner_uy"][-1]) * (1 + h["corner_uz"][-1]))
    assert h["theta_max"][-1] - THETA0 == pytest.approx(-1e-5 * THETA0 * sigma / (RHO * C), rel=0.02)


@pytest.mark.parametrize("formulation", ["u-p", "u-phi"])
def test_mixed_thermoelastic_volume_matches_the_element_one_in_homogeneous_tension(formulation):
    """thermal.thermoelastic_volume = "mixed" takes Δln J from p/κ (+ 3αΔθ) or ln φ: in a
    homogeneous elastic stretch the mixed and element volumes coincide, so must the cooling."""
    dT = {}
    for volume in ("element", "mixed"):
        d = _adiabatic_bar(False, 4, stretch=1.001, alpha=1e-5)
        d["formulation"] = {"type": formulation}
        d["thermal"]["thermoelastic_volume"] = volume
        h = pfemx.run(scene(d), progress=False).history
        assert h["ep_max"][-1] == 0.0
        dT[volume] = h["theta_max"][-1] - THETA0
    assert dT["element"] < -0.01  # cools by ≈ 0.1 K
    # φ is J (u–φ); p/κ is ln J up to O(ln J) relative (the neo-Hookean U'(J)): measured
    # 1e-11 and 4e-6 relative
    assert dT["mixed"] == pytest.approx(dT["element"], rel=1e-4)


@pytest.mark.unit
def test_mixed_thermoelastic_volume_needs_a_mixed_formulation():
    d = _adiabatic_bar(False, 4, stretch=1.001, alpha=1e-5)
    d["formulation"] = {"type": "u"}
    d["thermal"]["thermoelastic_volume"] = "mixed"
    with pytest.raises(pfemx.SceneError, match="thermal.thermoelastic_volume"):
        scene(d)


def test_heat_flux_balance():
    """An inward flux q̄ on one face of an insulated body: stored heat = q̄ A t exactly."""
    d = uniaxial("u", 1.0, dt=0.25)
    d["bc"] = [{"region": r, "type": "symmetry"} for r in ("x0", "y0", "z0")]
    d["material"]["density"] = RHO
    d["thermal"] = {"conductivity": 45.0, "capacity": C, "bc": [{"region": "x1", "type": "flux", "value": -5.0}]}
    h = pfemx.run(scene(d), progress=False).history
    np.testing.assert_allclose(h["heat_content"], 5.0 * 1.0 * h["time"], rtol=1e-10)
    assert h["theta_max"][-1] > h["theta_min"][-1] > THETA0  # hotter at the heated face


def test_no_thermal_section_builds_no_temperature():
    d = copy.deepcopy(_adiabatic_bar(False, 2, stretch=1.01))
    del d["thermal"]
    r = pfemx.run(scene(d), progress=False)
    assert "theta" not in r.summary["spaces"] and "thermal" not in r.summary["effects"]
    assert "heat_residual" not in r.summary["forms"] and "t_thermal" not in r.history
    r2 = pfemx.run(scene(_adiabatic_bar(False, 2, stretch=1.01)), progress=False)
    assert "theta" in r2.summary["spaces"] and "heat_residual" in r2.summary["forms"]
