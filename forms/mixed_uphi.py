"""Mixed u–φ formulation with PPP stabilization, seed eqs. 3–5, 18–23.

φ is the independent volumetric deformation; the stress is evaluated with
F̆ = (φ/J)^(1/3) F (eq. 5), so b̆ = (φ/J)^(2/3) b, det F̆ = φ and b̄ is unchanged:

    σ̆ = τ̆ / φ,  τ̆ = τ_vol(φ) I + τ_dev(b̄ᵉ)   (elastic: φ U'(φ) I + μ dev b̄ᵉ),
    ∫_{Vₜ} σ̆ : ∇ₜη dVₜ = ∫_{Vₙ} (det f) σ̆ f⁻ᵀ : ∇ₙη dVₙ           (eq. 20)

Constraint (eq. 4 on the reference volume, scaled by κ so both rows carry stress units):

    κ ∫_{V₀} q (J − φ) dV₀ − αs (κ²/μ) ∫_{Vₜ} (φ − Π₀φ)(q − Π₀q) dVₜ = 0    (eqs. 19, 23)

The projection term is evaluated on φ − 1 (identical, as it vanishes on constants): with
φ ≈ 1 and the large weight κ²/μ, evaluating it on φ itself loses the small difference
∫φq dx₂ − ∫φq dx₁ to cancellation and leaves a residual floor far above round-off.

Note on eq. 23: with p = κφ the stabilization αs/μ of the pressure (eq. 17) becomes
αs κ²/μ on φ; this makes u–φ and u–p coincide in the small-strain limit, where
σ = 2μ dev ε + κφ I and the constraint is κ ∫ q (tr ε − φ).
"""

import ufl

from .kinematics import grad3, isochoric, left_cauchy_green, small_strain, step_gradient
from .ppp import projection_term


def _finite(du, b_n, J_n, plane=None):
    f = step_gradient(du, plane)
    J = ufl.det(f) * J_n
    return f, J, isochoric(left_cauchy_green(f, b_n), J)


def residual(du, phi, v, q, *, kinematics, b_n, J_n, U_n, material, alpha, dx1, dx2, plane=None):
    """Momentum + stabilized volumetric-constraint residual of the step; ``material``:
    :class:`pfemx.constitutive.Constitutive`."""
    mu, kappa = material.mu, material.kappa
    if kinematics == "linear":
        eps = small_strain(U_n + du, plane)
        sigma = material.sigma_dev(eps) + kappa * phi * ufl.Identity(3)
        R_u = ufl.inner(sigma, small_strain(v, plane)) * dx1
        R_phi = (mu * (ufl.tr(eps) * q * dx1 - phi * q * dx2)
                 - projection_term(phi, q, dx1, dx2, alpha * kappa))
        return R_u + R_phi
    f, J, b_bar = _finite(du, b_n, J_n, plane)
    jf = ufl.det(f)
    sigma = (material.tau_vol(phi) * ufl.Identity(3) + material.tau_dev(b_bar)) / phi
    R_u = ufl.inner(jf * sigma * ufl.inv(f).T, grad3(v, plane)) * dx1
    R_phi = (mu * J / J_n * q * dx1 - mu * phi / J_n * q * dx2
             - projection_term(phi - 1, q, dx1, dx2, jf * alpha * kappa))
    return R_u + R_phi


def cauchy(du, phi, *, kinematics, b_n, J_n, U_n, material, tau_dev, plane=None):
    """Cauchy stress σ̆ [MPa] (for output) with the Kirchhoff deviator ``tau_dev``."""
    if kinematics == "linear":
        eps_e = material.elastic_strain(small_strain(U_n + du, plane))  # ε − εᵖ under J2
        return material.law.sigma_dev(eps_e) + material.kappa * phi * ufl.Identity(3)
    _f, _J, b_bar = _finite(du, b_n, J_n, plane)
    return (material.tau_vol(phi) * ufl.Identity(3) + tau_dev(b_bar)) / phi
