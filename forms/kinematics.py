"""Kinematics in UFL (seed eq. 5): the step's deformation gradient, b, the isochoric split, ε.

The elastic laws are in :mod:`pfemx.forms.elastic`.

Two-dimensional bodies (``plane`` = "strain" or "axisymmetric") keep every tensor 3×3: the
in-plane gradient of a 2-vector u = (u_x, u_y) is lifted by :func:`grad3`,

    ∇₃u = [[∂u_x/∂x, ∂u_x/∂y, 0], [∂u_y/∂x, ∂u_y/∂y, 0], [0, 0, g₃₃]],

with g₃₃ = 0 in plane strain (F₃₃ = 1) and g₃₃ = u_r/r in axisymmetry (x = r the radius [mm],
y = z the axis; F₃₃ = 1 + u_r/r = r/R the hoop stretch). So the constitutive laws, the J2
return map and the PPP forms see the same 3×3 tensors as in 3D. With ``plane = None`` (3D) every
function is exactly the three-dimensional one.
"""

import math

import ufl

__all__ = ["Weighted", "dev", "grad3", "isochoric", "left_cauchy_green", "lift", "measures", "small_strain",
           "step_gradient"]


def _radius(u):
    """r = x₀ [mm] of the mesh configuration ``u`` lives on (the axis of symmetry is x = 0)."""
    return ufl.SpatialCoordinate(ufl.domain.extract_unique_domain(u))[0]


def grad3(u, plane=None):
    """The 3×3 displacement gradient ∇₃u: ∇u in 3D, the lifted in-plane gradient in 2D (module doc)."""
    if plane is None:
        return ufl.grad(u)
    g = ufl.grad(u)
    g33 = u[0] / _radius(u) if plane == "axisymmetric" else 0
    return ufl.as_tensor([[g[0, 0], g[0, 1], 0], [g[1, 0], g[1, 1], 0], [0, 0, g33]])


def lift(v, plane=None):
    """A 2-vector as the 3-vector (v₀, v₁, 0) (in 3D: ``v`` itself)."""
    if plane is None:
        return v
    return ufl.as_vector([v[0], v[1], 0])


def measures(mesh, radius=None):
    """``dx1`` (one point: P1 gradients, DG0 history) and ``dx2`` (P1×P1 products); with a
    ``radius`` (axisymmetry) both carry 2π r̄ (:class:`Weighted`)."""
    dx1 = ufl.Measure("dx", domain=mesh, metadata={"quadrature_degree": 1})
    dx2 = ufl.Measure("dx", domain=mesh, metadata={"quadrature_degree": 2})
    if radius is not None:
        return Weighted(dx1, radius), Weighted(dx2, radius)
    return dx1, dx2


class Weighted:
    """A measure whose integrand is multiplied by 2π r: ``a * Weighted(dx, r)`` is ∫ 2π r a dx.

    With it an axisymmetric integral over the meridian section (x = r ≥ 0, y = z) is the integral
    over the body of revolution: volumes in mm³, forces (reactions, load resultants) the total
    over the full circumference [N]. It takes the place of a ``ufl.Measure`` in the forms
    (``integrand * measure`` and ``measure(subdomain, metadata=...)``).

    In the cells the weight is r̄, the radius of the cell's centroid (constant per cell; the
    mechanics keeps it as a DG0 field): then ∫ 2π r̄ dA is the exact volume of each ring (Pappus),
    the one-point rule of ``dx1`` is unchanged (it samples r at the centroid anyway), and the
    P1×P1 terms of ``dx2`` keep their degree, so the PPP projection term still vanishes on
    piecewise constants and ∫ r̄ q dx₂ = ∫ r̄ q dx₁ (a homogeneous pressure passes the patch test).
    On the boundary the weight is the exact r (a linear function along an edge).
    """

    def __init__(self, measure, r):
        self.measure, self.r = measure, r

    def __rmul__(self, integrand):
        return (2 * math.pi * self.r * integrand) * self.measure

    def __call__(self, *args, **kwargs):
        return Weighted(self.measure(*args, **kwargs), self.r)

    def ufl_domain(self):
        return self.measure.ufl_domain()


def step_gradient(du, plane=None):
    """f = I + ∇ₙΔu: deformation gradient of the step, relative to the mesh it is solved on
    (3×3 in 2D: :func:`grad3`)."""
    if plane is None:
        return ufl.Identity(len(du)) + ufl.grad(du)
    return ufl.Identity(3) + grad3(du, plane)


def left_cauchy_green(f, b_n):
    """b = f bₙ fᵀ: the left Cauchy–Green tensor at the end of the step (bₙ = Fₙ Fₙᵀ)."""
    return f * b_n * f.T


def dev(A):
    """Deviatoric part of a 3×3 tensor."""
    return A - ufl.tr(A) / 3 * ufl.Identity(3)


def isochoric(b, J):
    """b̄ = J^(-2/3) b (seed eq. 30's deviatoric split)."""
    return J ** (-2.0 / 3.0) * b


def small_strain(u, plane=None):
    """ε = sym ∇u (small-strain limit; 3×3 in 2D, ε₃₃ = 0 in plane strain, u_r/r in axisymmetry)."""
    return ufl.sym(grad3(u, plane))
