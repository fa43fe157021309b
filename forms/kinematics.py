"""Kinematics and the uncoupled Neo-Hookean law in UFL (seed eqs. 5, 30).

Units: stresses in MPa; μ, κ are ``fem.Constant`` so a new step or mesh never recompiles.
"""

import ufl


def measures(mesh):
    """``dx1`` (one point: P1 gradients, DG0 history) and ``dx2`` (P1×P1 products)."""
    dx1 = ufl.Measure("dx", domain=mesh, metadata={"quadrature_degree": 1})
    dx2 = ufl.Measure("dx", domain=mesh, metadata={"quadrature_degree": 2})
    return dx1, dx2


def step_gradient(du):
    """f = I + ∇ₙΔu: deformation gradient of the step, relative to the mesh it is solved on."""
    return ufl.Identity(len(du)) + ufl.grad(du)


def left_cauchy_green(f, b_n):
    """b = f bₙ fᵀ: the left Cauchy–Green tensor at the end of the step (bₙ = Fₙ Fₙᵀ)."""
    return f * b_n * f.T


def dev(A):
    """Deviatoric part of a 3×3 tensor."""
    return A - ufl.tr(A) / 3 * ufl.Identity(3)


def isochoric(b, J):
    """b̄ = J^(-2/3) b (seed eq. 30's deviatoric split)."""
    return J ** (-2.0 / 3.0) * b


def dU(J, kappa):
    """U'(J) for U(J) = κ/2 (½(J² − 1) − ln J) (Simo & Miehe's volumetric energy) [MPa]."""
    return kappa / 2 * (J - 1 / J)


def U(J, kappa):
    """Volumetric energy per reference volume [MPa = N·mm/mm³]."""
    return kappa / 2 * ((J**2 - 1) / 2 - ufl.ln(J))


def W(b_bar, mu):
    """Isochoric Neo-Hookean energy per reference volume, W = μ/2 (tr b̄ − 3) [MPa]."""
    return mu / 2 * (ufl.tr(b_bar) - 3)


def kirchhoff_deviator(b_bar, mu):
    """dev τ = μ dev b̄ (seed eq. 30 for W above) [MPa]."""
    return mu * dev(b_bar)


def small_strain(u):
    """ε = sym ∇u (small-strain limit)."""
    return ufl.sym(ufl.grad(u))


def elastic_deviator(mu):
    """τ_dev(b̄ᵉ) = μ dev b̄ᵉ: the hyperelastic Kirchhoff deviator (seed eq. 30)."""
    return lambda b_bar: kirchhoff_deviator(b_bar, mu)


def volumetric_kirchhoff(kappa, thermal_pressure=None):
    """τ_vol(J) = J U'(J) − 3ακ(θ − θ_ref) [MPa]; the second term (``thermal_pressure``) comes from
    the coupling energy M(θ, J) = −3ακ(θ − θ_ref) ln J of seed eq. 31."""
    if thermal_pressure is None:
        return lambda J: J * dU(J, kappa)
    return lambda J: J * dU(J, kappa) - thermal_pressure
