"""Surface loads, seed eq. 14: a traction per unit current area and a follower pressure.

On the mesh of the last step, Nanson's formula gives the current oriented area
n da = det f · f⁻ᵀ N dA, so both loads are exact for any step size.
"""

import ufl

from .kinematics import step_gradient


def traction(t, v, du, ds, kinematics):
    """−∫_{Γₜ} t·η da for a traction ``t`` [MPa] per unit current area (residual sign)."""
    if kinematics == "linear":
        return -ufl.dot(t, v) * ds
    f = step_gradient(du)
    N = ufl.FacetNormal(ds.ufl_domain())
    area = ufl.sqrt(ufl.dot(ufl.det(f) * ufl.inv(f).T * N, ufl.det(f) * ufl.inv(f).T * N))
    return -ufl.dot(t, v) * area * ds


def pressure(p, v, du, ds, kinematics):
    """+∫_{Γₜ} p n·η da: a pressure ``p`` [MPa] pushing against the outward normal (residual sign)."""
    N = ufl.FacetNormal(ds.ufl_domain())
    if kinematics == "linear":
        return p * ufl.dot(N, v) * ds
    f = step_gradient(du)
    return p * ufl.dot(ufl.det(f) * ufl.inv(f).T * N, v) * ds
