"""Polynomial pressure projection (PPP) stabilization, seed eqs. 9, 10, 17, 23.

On a P1 tetrahedron the L² projection onto constants is the element mean, and the
one-point (centroid) rule integrates Π₀p Π₀q exactly, so

    ∫ₑ (p q − Π₀p Π₀q) dV  =  ∫ₑ p q dx(degree 2) − ∫ₑ p q dx(degree 1).

The term is positive semi-definite and vanishes for any p constant per element: it leaves
homogeneous states (patch tests) untouched.
"""


def projection_term(p, q, dx1, dx2, weight=1.0):
    """weight · ∫ (p − Π₀p)(q − Π₀q) dV, the bilinear form of seed eq. 10."""
    return weight * p * q * dx2 - weight * p * q * dx1
