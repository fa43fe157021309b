"""Mixed u–p formulation with PPP stabilization, seed eqs. 1, 2, 11–17.

Momentum (eq. 13), σ = s + p I with s the deviator from W(b̄):

    ∫_{Vₜ} (s + p I) : ∇ₜη dVₜ = ∫_{Vₙ} (τ_dev(b̄ᵉ) / Jₙ + det f · p I) f⁻ᵀ : ∇ₙη dVₙ

Pressure (eqs. 15–17), on the current volume, with τ_vol(J)/J = U'(J) (minus the thermal
expansion term when thermal coupling is on) the constitutive pressure:

    ∫_{Vₜ} q (τ_vol(J)/J − p)/κ dVₜ − (αs/μ) ∫_{Vₜ} (p − Π₀p)(q − Π₀q) dVₜ = 0

The stabilization enters with the sign that makes the pressure block negative definite,
as in PPP-stabilized Stokes (Bochev et al.). The small-strain limit reads
σ = 2μ dev ε + p I, ∫ q (tr ε − p/κ) − (αs/μ) s(p, q).
"""

import ufl

from .kinematics import grad3, isochoric, left_cauchy_green, small_strain, step_gradient
from .ppp import projection_term


def _finite(du, b_n, J_n, plane=None):
    f = step_gradient(du, plane)
    J = ufl.det(f) * J_n
    return f, J, isochoric(left_cauchy_green(f, b_n), J)


def residual(du, p, v, q, *, kinematics, b_n, J_n, U_n, material, alpha, dx1, dx2, plane=None):
    """Momentum + stabilized pressure residual of the step; ``material``: :class:`pfemx.constitutive.Constitutive`."""
    mu, kappa = material.mu, material.kappa
    if kinematics == "linear":
        eps = small_strain(U_n + du, plane)
        sigma = material.sigma_dev(eps) + p * ufl.Identity(3)
        R_u = ufl.inner(sigma, small_strain(v, plane)) * dx1
        R_p = ufl.tr(eps) * q * dx1 - p * q / kappa * dx2 - projection_term(p, q, dx1, dx2, alpha / mu)
        return R_u + R_p
    f, J, b_bar = _finite(du, b_n, J_n, plane)
    jf = ufl.det(f)  # dVₜ / dVₙ, constant per P1 element
    P = (material.tau_dev(b_bar) / J_n + jf * p * ufl.Identity(3)) * ufl.inv(f).T
    R_u = ufl.inner(P, grad3(v, plane)) * dx1
    R_p = (jf * material.tau_vol(J) / J / kappa * q * dx1 - jf * p * q / kappa * dx2
           - projection_term(p, q, dx1, dx2, jf * alpha / mu))
    return R_u + R_p


def cauchy(du, p, *, kinematics, b_n, J_n, U_n, material, tau_dev, plane=None):
    """Cauchy stress σ = s + p I [MPa] (for output) with the Kirchhoff deviator ``tau_dev``."""
    if kinematics == "linear":
        return material.law.sigma_dev(material.elastic_strain(small_strain(U_n + du, plane))) + p * ufl.Identity(3)
    _f, J, b_bar = _finite(du, b_n, J_n, plane)
    return tau_dev(b_bar) / J + p * ufl.Identity(3)
