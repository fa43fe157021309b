"""Displacement-only formulation (the reference that locks at ν → 0.5).

Finite strain, updated Lagrangian (seed eq. 1 with p eliminated):

    ∫_{Vₙ} P : ∇ₙη dVₙ = ext,   P = τ f⁻ᵀ / Jₙ,   τ = τ_vol(J) I + τ_dev(b̄ᵉ),

with b = f bₙ fᵀ, J = det f · Jₙ (sign kept so an inverted element gives NaN, not a
plausible stress). Small-strain limit: ∫ σ(ε) : ε(η) dV with Hooke's σ.
"""

import ufl

from .kinematics import grad3, isochoric, left_cauchy_green, small_strain, step_gradient


def kirchhoff(du, b_n, J_n, tau_dev, tau_vol, plane=None):
    """τ = τ_vol(J) I + τ_dev(b̄ᵉ_tr) at the end of the step, and J (seed eq. 30) [MPa].

    ``tau_dev`` maps the isochoric trial b̄ᵉ to the Kirchhoff deviator (elastic: μ dev b̄ᵉ;
    J2: the returned deviator), ``tau_vol`` maps J to J U'(J) (plus thermal expansion).
    """
    f = step_gradient(du, plane)
    J = ufl.det(f) * J_n
    b_bar = isochoric(left_cauchy_green(f, b_n), J)
    return tau_vol(J) * ufl.Identity(3) + tau_dev(b_bar), J


def residual(du, v, *, kinematics, b_n, J_n, U_n, material, dx1, plane=None):
    """Internal virtual work of the step [N·mm]; ``material``: :class:`pfemx.constitutive.Constitutive`."""
    if kinematics == "linear":
        return ufl.inner(material.sigma(small_strain(U_n + du, plane)), small_strain(v, plane)) * dx1
    tau, _J = kirchhoff(du, b_n, J_n, material.tau_dev, material.tau_vol, plane)
    f = step_gradient(du, plane)
    return ufl.inner(tau * ufl.inv(f).T / J_n, grad3(v, plane)) * dx1


def cauchy(du, *, kinematics, b_n, J_n, U_n, material, tau_dev, plane=None):
    """Cauchy stress σ [MPa] (for output) with the Kirchhoff deviator ``tau_dev``."""
    if kinematics == "linear":  # σ(εᵉ) of the committed state: εᵉ = ε − εᵖ under J2
        return material.law.sigma(material.elastic_strain(small_strain(U_n + du, plane)))
    tau, J = kirchhoff(du, b_n, J_n, tau_dev, material.tau_vol, plane)
    return tau / J
