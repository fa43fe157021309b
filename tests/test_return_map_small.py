"""Small-strain J2 return map on arrays (no mesh): the 1D elasto-plastic closed form, consistency,
deviatoric flow and the derivative of Δγ that makes the UFL tangent consistent."""

import numpy as np
import pytest
from scipy.optimize import brentq

from pfemx.materials.hardening import JohnsonCook, LinearHardening, Voce
from pfemx.materials.j2 import SQ23, deviator_norm
from pfemx.materials.j2_small import small_strain_return

# tier (tests/conftest.py): no DOLFINx model is built, no scene is run
pytestmark = pytest.mark.unit

E, NU = 206.9e3, 0.29
MU, KAPPA = E / (2 * (1 + NU)), E / (3 * (1 - 2 * NU))
SY, H = 450.0, 1290.0
LAWS = {
    "linear": LinearHardening(sigma_y=SY, H=H),
    "voce": Voce(sigma_y=SY, K_inf=715.0, delta=16.93, H=129.24),
    "johnson_cook": JohnsonCook(A=782.7, B=498.4, n=0.28, C=0.028, m=1.0, eps_dot_0=1e-4, theta_melt=1873.15),
}
THETA, DT = 293.15, 1e-3


def closed_form(law, eps):
    """Uniaxial stress σ(ε) [MPa] and ēᵖ of monotonic loading: E(ε − ēᵖ) = σ_y(ēᵖ) past yield."""
    sig, ep = E * eps, np.zeros_like(eps)
    for k, e in enumerate(eps):
        if E * e > SY:
            ep[k] = brentq(lambda x, e=e: E * (e - x) - law(np.array([x]), np.zeros(1), DT, THETA)[0][0],
                           0.0, e, xtol=1e-16, rtol=1e-15)
            sig[k] = E * (e - ep[k])
    return sig, ep


def _uniaxial_driver(law, strains, dt):
    """Homogeneous uniaxial stress: for each axial strain find the lateral one with σ₂₂ = 0."""
    eps_p, ep = np.zeros((1, 3, 3)), np.zeros(1)
    out = []
    for ex in strains:
        def state(et, ex=ex, eps_p=eps_p, ep=ep):
            eps = np.diag([ex, et, et])[None]
            rm = small_strain_return(eps, eps_p, ep, mu=MU, law=law, theta=THETA, dt=dt)
            return rm.s[0] + KAPPA * np.trace(eps[0]) * np.eye(3), rm

        et = brentq(lambda x: state(x)[0][1, 1], -ex, ex, xtol=1e-18, rtol=1e-15)
        sig, rm = state(et)
        eps_p, ep = rm.eps_p, rm.ep
        out.append((sig[0, 0], rm.ep[0], rm.plastic[0], np.trace(rm.eps_p[0])))
    return np.array(out)


@pytest.mark.parametrize("name", ["linear", "voce"])
def test_uniaxial_stress_follows_the_closed_form(name):
    law = LAWS[name]
    strains = np.linspace(2e-4, 0.05, 40)  # yield at σ_y0/E = 2.2e-3, steps of 1.3e-3
    sig, ep, plastic, tr = _uniaxial_driver(law, strains, DT).T
    assert plastic.sum() > 30
    sig_cf, ep_cf = closed_form(law, strains)
    np.testing.assert_allclose(sig, sig_cf, rtol=1e-10)
    np.testing.assert_allclose(ep, ep_cf, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(tr, 0.0, atol=1e-16)
    if name == "linear":  # σ = σ_y0 + H ēᵖ, ēᵖ = (Eε − σ_y0)/(E + H)
        on = plastic == 1.0
        np.testing.assert_allclose(ep[on], (E * strains[on] - SY) / (E + H), rtol=1e-9)
        np.testing.assert_allclose(sig[on], SY + H * ep[on], rtol=1e-12)


def _symmetric(rng, n: int, size: float) -> np.ndarray:
    """``n`` random symmetric 3×3 strains of entries ~ ``size``."""
    a = size * rng.standard_normal((n, 3, 3))
    return 0.5 * (a + a.transpose(0, 2, 1))


@pytest.mark.parametrize("name", list(LAWS))
def test_consistency_and_deviatoric_flow(name):
    law = LAWS[name]
    rng = np.random.default_rng(1)
    n = 400
    eps = _symmetric(rng, n, 0.004)
    eps_p_n = _symmetric(rng, n, 0.002)
    eps_p_n -= np.trace(eps_p_n, axis1=1, axis2=2)[:, None, None] / 3 * np.eye(3)
    ep_n = rng.uniform(0, 0.5, n)
    rm = small_strain_return(eps, eps_p_n, ep_n, mu=MU, law=law, theta=THETA, dt=DT)
    on = rm.plastic == 1.0
    assert 50 < on.sum() < n  # both branches exercised
    f = deviator_norm(rm.s, MU) - SQ23 * rm.sigma_y
    assert np.all(np.abs(f[on]) <= 1e-9 * rm.sigma_y[on])
    sy0, _ = law(ep_n, np.zeros(n), DT, THETA)
    assert np.all(deviator_norm(rm.s, MU)[~on] <= SQ23 * sy0[~on] * (1 + 1e-12))
    # s is Hooke's deviator of the elastic strain, the flow is deviatoric and ēᵖ grows by √(2/3)‖Δεᵖ‖
    e = eps - rm.eps_p
    np.testing.assert_allclose(rm.s, 2 * MU * (e - np.trace(e, axis1=1, axis2=2)[:, None, None] / 3 * np.eye(3)),
                               atol=1e-9 * MU * 1e-3)
    np.testing.assert_allclose(np.trace(rm.eps_p, axis1=1, axis2=2), 0.0, atol=1e-17)
    d = rm.eps_p - eps_p_n
    # atol: ēₙ ≤ 0.5, so ēₙ₊₁ − ēₙ carries a round-off of 1e-16
    np.testing.assert_allclose(rm.ep - ep_n, SQ23 * np.sqrt(np.einsum("nij,nij->n", d, d)), rtol=1e-12, atol=1e-15)
    assert np.all(rm.ep[~on] == ep_n[~on]) and np.all(rm.eps_p[~on] == eps_p_n[~on])


@pytest.mark.parametrize("name", list(LAWS))
def test_multiplier_derivative_matches_finite_differences(name):
    law = LAWS[name]
    rng = np.random.default_rng(2)
    n = 200
    eps = _symmetric(rng, n, 0.01)
    ep_n = rng.uniform(0.01, 0.4, n)
    zero = np.zeros((n, 3, 3))
    rm = small_strain_return(eps, zero, ep_n, mu=MU, law=law, theta=THETA, dt=DT, tol=1e-14)
    on = rm.plastic == 1.0
    assert on.sum() > 20
    h = 1e-7  # S alone: scale the strain (the trial deviator scales with it)
    gp = small_strain_return((1 + h) * eps, zero, ep_n, mu=MU, law=law, theta=THETA, dt=DT, tol=1e-14)
    gm = small_strain_return((1 - h) * eps, zero, ep_n, mu=MU, law=law, theta=THETA, dt=DT, tol=1e-14)
    np.testing.assert_allclose(((gp.dgamma - gm.dgamma) / (gp.S - gm.S))[on], rm.dg_dS[on], rtol=1e-6)
