"""Newmark dynamics: free flight is exact, linear elastic vibration conserves energy and has the
analytic period; a quasi-static scene builds no mass."""

import copy

import numpy as np
import pytest
from scenes import BLOCK, scene

import pfemx

RHO = 7.8e-9  # N s²/mm⁴


def _bar(kinematics="linear", formulation="u", nu=0.0, steps_per_period=40, periods=1.0, v0=1e3):
    """Bar 0 ≤ x ≤ L clamped axially at x = 0, free at x = L, started in its first axial mode."""
    L, E = 10.0, 1000.0
    c = np.sqrt(E / RHO)
    omega = np.pi * c / (2 * L)
    T = 2 * np.pi / omega
    d = copy.deepcopy(BLOCK)
    d["geometry"] = {"type": "box", "lower": [0, 0, 0], "upper": [L, 1, 1], "divisions": [16, 1, 1]}
    d["regions"] = {"x0": {"plane": {"axis": "x", "value": 0.0}},
                    "y0": {"plane": {"axis": "y", "value": 0.0}}, "z0": {"plane": {"axis": "z", "value": 0.0}},
                    "tip": {"point": [L, 0.0, 0.0]}}
    d["material"] = {"law": "linear_elastic" if kinematics == "linear" else "neo_hookean", "E": E, "nu": nu,
                     "density": RHO}
    d["formulation"] = {"type": formulation, "kinematics": kinematics}
    d["bc"] = [{"region": r, "type": "symmetry"} for r in ("x0", "y0", "z0")]
    d["dynamics"] = {"initial_velocity": [f"{v0}*sin({np.pi / (2 * L)!r}*x)", 0.0, 0.0]}
    d["time"] = {"end": periods * T, "dt": T / steps_per_period}
    d["solver"] = {"rtol": 1e-12, "atol": 1e-12}
    d["output"] = {"probes": {"tip": [L, 0.0, 0.0]}, "fields": False}
    return d, T, omega, v0


@pytest.mark.parametrize("formulation", ["u", "u-p"])
def test_linear_vibration_conserves_energy_and_has_the_period(formulation):
    d, T, omega, v0 = _bar(formulation=formulation)
    r = pfemx.run(scene(d), progress=False)
    h = r.history
    E = h["kinetic_energy"] + h["strain_energy"]
    E0 = r.summary["initial_kinetic_energy"]
    # average acceleration conserves the discrete energy of a linear system exactly; for u–p that
    # energy also holds the PPP term (αs/2μ)‖p − Π₀p‖², which the physical strain energy omits
    np.testing.assert_allclose(E, E0, rtol=1e-9 if formulation == "u" else 1e-4)
    # tip displacement ≈ (v0/ω) sin(ωt): zero crossings give the period (FE + Newmark error ~1 %)
    u = np.r_[0.0, h["tip_ux"]]
    t = np.r_[0.0, h["time"]]
    down = np.flatnonzero((u[:-1] > 0) & (u[1:] <= 0))
    assert down.size >= 1
    k = down[0]
    t_cross = t[k] + (t[k + 1] - t[k]) * u[k] / (u[k] - u[k + 1])
    assert t_cross == pytest.approx(T / 2, rel=0.02)
    assert u.max() == pytest.approx(v0 / omega, rel=0.02)


def test_free_flight_is_exact():
    d = copy.deepcopy(BLOCK)
    d["material"]["density"] = RHO
    d["regions"] = {}
    d["dynamics"] = {"initial_velocity": [100.0, -50.0, 20.0]}
    d["time"] = {"end": 1e-3, "dt": 1e-4}
    d["output"] = {"probes": {"c": [1.0, 1.0, 1.0]}, "fields": False}
    r = pfemx.run(scene(d), progress=False)
    h = r.history
    np.testing.assert_allclose(h["c_ux"], 100.0 * h["time"], rtol=1e-12)
    np.testing.assert_allclose(h["c_uy"], -50.0 * h["time"], rtol=1e-12)
    np.testing.assert_allclose(h["kinetic_energy"], 0.5 * RHO * (100**2 + 50**2 + 20**2), rtol=1e-12)
    assert np.all(h["strain_energy"] < 1e-12 * h["kinetic_energy"][0])
    assert h["newton_iterations"].max() == 0  # the constant-acceleration predictor is the solution


def test_quasi_static_builds_no_mass_and_dynamic_does():
    d, *_ = _bar(periods=0.05)
    dyn = pfemx.run(scene(d), progress=False)
    assert "mass" in dyn.summary["forms"] and "velocity" in dyn.summary["spaces"]
    del d["dynamics"]
    qs = pfemx.run(scene(d), progress=False)
    assert "mass" not in qs.summary["forms"] and "velocity" not in qs.summary["spaces"]
    assert "kinetic_energy" not in qs.history


@pytest.mark.unit
def test_unstable_newmark_parameters_are_refused():
    d, *_ = _bar()
    d["dynamics"]["gamma"] = 0.4
    with pytest.raises(pfemx.SceneError, match="dynamics.beta.*not unconditionally stable"):
        scene(d)
