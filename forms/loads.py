"""Surface loads, seed eq. 14: a traction per unit current or reference area, and a follower pressure.

The mesh holds the configuration n of the last converged step; its facet normal N and area dAₙ
are what a boundary integral ``ds`` sees. Every load is written as a force density q per unit
mesh area, so the force on a facet element is q dAₙ [N], the residual term is −∫ q·η dAₙ and the
applied resultant is ∫ q dAₙ — the same integrand, so the history reports the force actually
applied.

* Traction per unit **current** area t [MPa]: on the configuration n+1 reached by the step,
  Nanson's formula with the step's f = I + ∇Δu gives the oriented area n da = det f · f⁻ᵀ N dAₙ,
  so q = t |det f · f⁻ᵀ N| (exact for any step size; the force grows as the surface stretches).
* Traction per unit **reference** area t₀ [MPa] (a dead load, total force t₀ A₀ fixed): the
  particles' reference positions are X = x − U, with U the total displacement, P1 like the
  mesh, so per cell G = ∂X/∂xₙ = I − ∇ₙU = Fₙ⁻¹ exactly. Nanson's formula read backwards,
  N₀ dA₀ = det G · G⁻ᵀ N dAₙ, gives the reference area of a facet element,
  q = t₀ dA₀/dAₙ = t₀ det G |G⁻ᵀ N|. For an affine cell map this is the ratio of the areas of
  the facet's triangle at t = 0 and at n, so ∫ q dAₙ = t₀ A₀ to round-off however large the
  stretch. q does not depend on Δu: the load is dead (no load stiffness).
* Follower pressure p [MPa]: normal to the current surface, q = −p det f · f⁻ᵀ N (positive p
  pushes against the outward normal).

With ``kinematics = "linear"`` the mesh never moves and every load acts on the undeformed
surface (q = t, t₀ or −p N).

In 2D (``plane``, :mod:`pfemx.forms.kinematics`) a facet is an edge: N and the gradients are lifted
to 3D (N₃ = 0, f₃₃ = 1 or the hoop stretch r/R), so Nanson's formula gives the area ratio of the
edge's strip of unit thickness (plane strain) or of its ring (axisymmetry, where the measure carries
the 2π r), and q keeps its two in-plane components.
"""

import ufl

from .kinematics import grad3, lift, step_gradient


def _current_area(du, N, plane=None):
    """n da / dAₙ = det f · f⁻ᵀ N: the oriented current area per unit mesh area [-] (Nanson)."""
    f = step_gradient(du, plane)
    return ufl.det(f) * ufl.inv(f).T * lift(N, plane)


def reference_area_ratio(U, N, plane=None):
    """dA₀/dAₙ = det G · |G⁻ᵀ N|, G = I − ∇ₙU: the reference area per unit mesh area [-].

    ``U``: the total displacement [mm] on the mesh of configuration n; ``N``: its facet normal.
    """
    G = ufl.Identity(3) - grad3(U, plane)
    m = ufl.inv(G).T * lift(N, plane)
    return ufl.det(G) * ufl.sqrt(ufl.dot(m, m))


def _in_plane(q, plane):
    """The in-plane components of a lifted 3-vector (2D), or ``q`` itself (3D)."""
    return q if plane is None else ufl.as_vector([q[0], q[1]])


def density(kind, value, du, U, N, kinematics, area="current", plane=None):
    """Force per unit mesh area q [MPa] of a load: ``kind`` "traction" (``value`` a vector [MPa],
    per ``area`` "current" or "reference") or "pressure" (``value`` a scalar [MPa]); ``plane``:
    the 2D hypothesis, None in 3D."""
    if kind == "pressure":
        return -value * (N if kinematics == "linear" else _in_plane(_current_area(du, N, plane), plane))
    if kinematics == "linear":
        return value
    if area == "reference":
        return value * reference_area_ratio(U, N, plane)
    n_da = _current_area(du, N, plane)
    return value * ufl.sqrt(ufl.dot(n_da, n_da))


def traction(t, v, du, ds, kinematics):
    """−∫_{Γₜ} t·η da for a traction ``t`` [MPa] per unit current area (residual sign)."""
    N = ufl.FacetNormal(ds.ufl_domain())
    return -ufl.dot(density("traction", t, du, None, N, kinematics), v) * ds


def dead_traction(t0, v, U, ds, kinematics):
    """−∫_{Γₜ} t₀·η dA₀ for a traction ``t0`` [MPa] per unit reference area (residual sign);
    ``U`` is the total displacement [mm] of the configuration the mesh holds."""
    N = ufl.FacetNormal(ds.ufl_domain())
    return -ufl.dot(density("traction", t0, None, U, N, kinematics, "reference"), v) * ds


def pressure(p, v, du, ds, kinematics):
    """+∫_{Γₜ} p n·η da: a pressure ``p`` [MPa] pushing against the outward normal (residual sign)."""
    N = ufl.FacetNormal(ds.ufl_domain())
    return -ufl.dot(density("pressure", p, du, None, N, kinematics), v) * ds
