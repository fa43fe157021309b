"""Kinematics in UFL (seed eq. 5): the step's deformation gradient, b, the isochoric split, ε.

The elastic laws are in :mod:`pfemx.forms.elastic`.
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


def small_strain(u):
    """ε = sym ∇u (small-strain limit)."""
    return ufl.sym(ufl.grad(u))
