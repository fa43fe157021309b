"""Small-strain J2 plasticity (``kinematics = "linear"``) through the finite-element solver: a
homogeneous tension cube follows the 1D elasto-plastic closed form, the assembled tangent is the
derivative of the assembled residual, Newton is quadratic, εᵖ survives a state round trip, and a
vibrating bar that yields keeps its energy balance."""


import numpy as np
import pytest
from scenes import scene, uniaxial
from scipy.optimize import brentq
from tangent import assert_tangent_matches_fd, plastic_state
from test_dynamics import _bar

import pfemx
from pfemx.effects.plasticity import SmallStrainJ2
from pfemx.materials.hardening import hardening_law

# tier (tests/conftest.py): every test here runs a scene or assembles forms
pytestmark = pytest.mark.integration

E, NU = 206.9e3, 0.29
LAWS = {
    "linear": {"hardening": "linear", "sigma_y": 450.0, "H": 1290.0},
    "voce": {"hardening": "voce", "sigma_y": 450.0, "K_inf": 715.0, "delta": 16.93, "H": 129.24},
    "johnson_cook": {"hardening": "johnson_cook", "A": 782.7, "B": 498.4, "n": 0.28, "C": 0.028,
                     "eps_dot_0": 1e-4, "theta_melt": 1873.15},
}


def _plastic_cube(formulation, law, strain=0.02, dt=0.1):
    """The unit cube of tests/scenes.py on symmetry planes, x = 1 pulled to ε_xx = ``strain`` at t = 1."""
    d = uniaxial(formulation, 1.0 + strain, dt=dt)
    d["material"] = {"law": "linear_elastic", "E": E, "nu": NU}
    d["formulation"]["kinematics"] = "linear"
    d["plasticity"] = dict(LAWS[law])
    return d


def _closed_form(law, eps):
    """Uniaxial stress σ [MPa] and ēᵖ of monotonic loading: σ = E(ε − ēᵖ) = σ_y(ēᵖ) past yield."""
    p = dict(LAWS[law])
    sy = hardening_law(p.pop("hardening"), **p)
    sig, ep = E * eps, np.zeros_like(eps)
    for k, e in enumerate(eps):
        if E * e > p["sigma_y"]:
            ep[k] = brentq(lambda x, e=e: E * (e - x) - sy(np.array([x]), np.zeros(1), 1.0, 293.15)[0][0],
                           0.0, e, xtol=1e-16, rtol=1e-15)
            sig[k] = E * (e - ep[k])
    return sig, ep


@pytest.mark.parametrize("law", ["linear", "voce"])
@pytest.mark.parametrize("formulation", ["u", "u-p", "u-phi"])
def test_homogeneous_tension_follows_the_closed_form(formulation, law):
    d = _plastic_cube(formulation, law)
    d["solver"] = {"rtol": 1e-12}
    r = pfemx.run(scene(d), progress=False)
    assert r.completed
    h = r.history
    eps = 0.02 * h["time"]
    sig, ep = _closed_form(law, eps)
    assert (ep > 0).sum() >= 8 and ep[-1] > 0.015
    # the unit cube's section stays 1 mm² in the linear theory: σ_xx = R_x1_x
    np.testing.assert_allclose(h["R_x1_x"], sig, rtol=1e-8)
    np.testing.assert_allclose(h["ep_max"], ep, rtol=1e-8, atol=1e-14)
    # lateral contraction: elastic ν plus the isochoric plastic ½ ēᵖ
    np.testing.assert_allclose(h["corner_uy"], -(NU * sig / E + 0.5 * ep), rtol=1e-8, atol=1e-14)
    if law == "linear":  # σ = σ_y0 + H ēᵖ
        on = ep > 0
        np.testing.assert_allclose(h["R_x1_x"][on], 450.0 + 1290.0 * ep[on], rtol=1e-8)


@pytest.mark.parametrize("formulation", ["u", "u-p", "u-phi"])
def test_newton_is_quadratic_in_plastic_steps(formulation):
    """eₖ₊₁ ≤ C eₖ² with one C for every iteration of the run.

    The usual estimate log(e₂/e₁)/log(e₁/e₀) reads ≈ 1.5 here for both kinematics: it is 2 only
    for C eₖ ≪ 1, and the residuals of a step start at C e₀ ≈ 10⁻² (C ≈ 10⁻³ 1/N, e₀ ≈ 10 N).
    Linear convergence eₖ₊₁ = r eₖ would give C = r/eₖ → ∞ as eₖ falls (10⁴ 1/N at eₖ = 10⁻⁶ N
    for r = 0.01). Measured: C σ_y0 A ≤ 4.2 (σ_y0 A = 450 N, the yield force of the section).
    """
    d = _plastic_cube(formulation, "voce", strain=0.05, dt=0.2)
    d["geometry"]["divisions"] = [2, 2, 2]
    d["bc"][-1]["uy"] = "0.01*t*x"  # shear at x = 1: a state that is not homogeneous
    r = pfemx.run(scene(d), progress=False)
    assert r.completed
    C, smallest = [], np.inf
    for row in r.rows[1:]:
        res = row["residual_history"]
        # the internal forces are ≈ 500 N here and their round-off (≈ 1e-13 N) is where the last
        # iterate of a step may land: below 1e-12 of the first residual a ratio measures nothing
        res = res[res > 1e-12 * res[0]]
        C += list(res[1:] / res[:-1] ** 2)
        smallest = min(smallest, res[-1] / res[0])
    assert smallest < 1e-6  # the run reaches the asymptotic range
    assert C and max(C) * 450.0 < 10.0, max(C) * 450.0


@pytest.mark.parametrize("formulation", ["u", "u-p", "u-phi"])
def test_assembled_tangent_equals_finite_differences(formulation):
    """On a random plastic state the Jacobian matches central differences of the residual to 1e-6."""
    d = _plastic_cube(formulation, "johnson_cook")
    d["geometry"]["divisions"] = [2, 2, 2]
    rng = np.random.default_rng(3)
    mech, plast = plastic_state(scene(d), SmallStrainJ2, rng)
    # plastic_state: ēᵖ > 0; here also a traceless εᵖ
    ep = 0.002 * rng.standard_normal((plast.eps_p_n.x.array.size // 9, 3, 3))
    ep = 0.5 * (ep + ep.transpose(0, 2, 1))
    ep -= np.trace(ep, axis1=1, axis2=2)[:, None, None] / 3 * np.eye(3)
    plast.eps_p_n.x.array[:] = ep.ravel()
    scale = np.full(mech.w.x.array.size, 0.01)  # displacements [mm] of a unit cube; p [MPa] much larger
    if mech.scalar_name == "p":
        scale[mech.s_map] = 1000.0
    w0 = scale * rng.standard_normal(scale.size)
    assert_tangent_matches_fd(mech, plast, w0, scale, rng)


def test_unloading_is_elastic_and_the_state_round_trips(tmp_path):
    """Unloading from the plastic range follows the elastic line; a checkpoint after every step
    rebuilds the model from the cloud it wrote (εᵖ, ēᵖ per cell), and the run takes the same path
    to the last bit."""
    d = _plastic_cube("u-p", "linear", strain=0.01, dt=0.25)
    d["bc"][-1]["ux"] = {"t": [0.0, 1.0, 2.0], "value": [0.0, 0.01, 0.009]}
    d["time"] = {"end": 2.0, "dt": 0.25}
    r = pfemx.run(scene(d), progress=False)
    h = r.history
    k = np.searchsorted(h["time"], 1.0)
    assert h["ep_max"][-1] == pytest.approx(h["ep_max"][k], rel=1e-12)  # unloading is elastic
    # along the elastic line of slope E from the peak
    assert h["R_x1_x"][-1] == pytest.approx(h["R_x1_x"][k] - E * 0.001, rel=1e-8)
    d["output"]["checkpoint"] = 1
    rc = pfemx.run(scene(d), tmp_path / "run", progress=False)
    for col in ("R_x1_x", "ep_max", "plastic_work", "strain_energy", "von_mises_max", "corner_uy"):
        np.testing.assert_array_equal(rc.history[col], h[col], err_msg=col)


@pytest.mark.parametrize("formulation", ["u", "u-p"])
def test_yielding_vibration_keeps_the_energy_balance(formulation):
    """tests/test_dynamics.py's bar (E = 1000 MPa) in its first axial mode with σ_y0 = 1 MPa, a
    third of its elastic stress amplitude: K + W(εᵉ) + Wᵖ stays K₀ while most of it is dissipated
    (measured: 84 % dissipated in one period, balance within 0.29 %; the trapezoidal σ_y Δē of
    the plastic work is not the exact dissipation of the step, hence not round-off)."""
    d, _T, _omega, _v0 = _bar(formulation=formulation)
    d["plasticity"] = {"hardening": "linear", "sigma_y": 1.0, "H": 100.0}
    r = pfemx.run(scene(d), progress=False)
    h = r.history
    assert r.completed
    E0 = r.summary["initial_kinetic_energy"]
    assert h["plastic_work"][-1] > 0.8 * E0
    balance = (h["kinetic_energy"] + h["strain_energy"] + h["plastic_work"]) / E0
    assert np.abs(balance - 1).max() < 5e-3, (balance.min(), balance.max())
