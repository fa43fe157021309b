"""Penalty-regularized Coulomb friction against a rigid tool: return map and its tangent per particle.

The tangential part of the contact of :mod:`pfemx.tools.geometry` (seed §3 gives the normal
part, eqs. 36–41; friction follows the same penalty idea, Wriggers, *Computational Contact
Mechanics*, 2006, §5.2 and §10.5). All arrays are per boundary particle; nothing here
imports DOLFINx. Units: tractions [MPa = N/mm²], penalties [N/mm³], displacements [mm].

At a particle of position x (its closest point on the tool with gap g, outward normal n and
Hessian ∇∇g = ∂n/∂x, :class:`~pfemx.tools.Projection`), with P = 1 − n⊗n the projector onto
the current tangent plane:

* **slip increment** of the step relative to the tool, which translates by Δx_tool:

      Δg_T = P (Δu − Δx_tool),      Δx_tool = v_tool Δt;

* **history**: the tangential traction t_T,n of the last converged step, turned rigidly onto
  the current tangent plane (projected and rescaled to its length, so that a particle sliding
  over the tip cylinder keeps its traction instead of losing cos θ of it at every step):

      t̃ = ‖t_T,n‖ P t_T,n / ‖P t_T,n‖;

* **trial** (stick) traction on the particle, opposed to its slip (ε_T the tangential penalty):

      t_tr = t̃ − ε_T Δg_T;

* **return map** with the normal pressure p_N = κ⟨−g⟩ of eq. (37):

      stick  if ‖t_tr‖ ≤ μ p_N:   t_T = t_tr,
      slip   otherwise:           t_T = μ p_N t_tr/‖t_tr‖,

  and a particle out of contact (g > 0) carries no traction and no stiffness. A particle
  exactly touching (g = 0, p_N = 0) counts as in contact, as in the normal part: with no trial
  traction it sticks (t_T = 0 with the stick stiffness), so a body resting on a tool starts
  its Newton iteration from the stuck state;
* **dissipation** per unit area in the step, the work of t_T on the irreversible part of the
  slip Δg_p = (t_T − t_tr)/ε_T (zero in stick):

      d = −t_T·Δg_p = μ p_N (‖t_tr‖ − μ p_N)/ε_T ≥ 0      [N/mm = (N·mm)/mm²],

  the frictional heat of the step (its rate d/Δt is the power per area [N/(mm·s)]).

The tangent returned is the full derivative D = ∂t_T/∂x of the traction with respect to the
particle position (Δu enters with ∂Δu/∂x = 1), through Δg_T, through the rotation of the
history by P(n(x)) and through p_N(g(x)):

      stick:  D = ∂t̃/∂x − ε_T ∂Δg_T/∂x,
      slip:   D = μ t̂⊗∂p_N/∂x + μ p_N/‖t_tr‖ (1 − t̂⊗t̂) ∂t_tr/∂x,     t̂ = t_tr/‖t_tr‖,

with ∂p_N/∂x = −κ n, ∂(P a)/∂x = P − H (n·a) − n⊗(H a) for a fixed vector a (H = ∇∇g, symmetric)
and ∂(P a)/∂x = P for a = Δu − Δx_tool. The slip tangent is not symmetric.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .geometry import Projection

__all__ = ["FrictionState", "coulomb_return_map", "rotate_onto_tangent_plane"]


class FrictionState(NamedTuple):
    """Result of :func:`coulomb_return_map` for n particles.

    Attributes:
        traction: tangential traction t_T on the particle (n, 3) [MPa], t_T·n = 0, ‖t_T‖ ≤ μ p_N.
        tangent: D = ∂t_T/∂x (n, 3, 3) [N/mm³].
        stick: (n,) bool, True for particles in contact (g ≤ 0) that stick.
        slip: tangential slip increment Δg_T (n, 3) [mm].
        dissipation: frictional work of the step per unit area d ≥ 0 (n,) [N/mm].
        pressure: normal pressure p_N = κ⟨−g⟩ (n,) [MPa].
    """

    traction: np.ndarray
    tangent: np.ndarray
    stick: np.ndarray
    slip: np.ndarray
    dissipation: np.ndarray
    pressure: np.ndarray


def _outer(a, b):
    return a[:, :, None] * b[:, None, :]


def _dproject(a, normal, hessian):
    """∂(P a)/∂x for a vector a that does not depend on x: −H (n·a) − n⊗(H a), (n, 3, 3)."""
    na = np.einsum("ni,ni->n", normal, a)
    return -(hessian * na[:, None, None] + _outer(normal, np.einsum("nij,nj->ni", hessian, a)))


def rotate_onto_tangent_plane(t_old, normal, hessian=None) -> tuple[np.ndarray, np.ndarray]:
    """The history t_T,n turned onto the plane normal to n: t̃ = ‖t_T,n‖ P t_T,n/‖P t_T,n‖.

    A history that is already tangent is unchanged; a vector along n (no tangential part) or
    zero gives 0. With the Hessian H = ∂n/∂x also returns ∂t̃/∂x (n, 3, 3), else zeros.

    Returns:
        t̃ (n, 3) [MPa] and ∂t̃/∂x (n, 3, 3) [MPa/mm].
    """
    t_old, normal = np.asarray(t_old, dtype=float), np.asarray(normal, dtype=float)
    q = t_old - np.einsum("ni,ni->n", normal, t_old)[:, None] * normal
    s, r = np.linalg.norm(t_old, axis=1), np.linalg.norm(q, axis=1)
    ok = r > 1e-12 * np.maximum(s, np.finfo(float).tiny)
    scale = np.where(ok, s / np.where(ok, r, 1.0), 0.0)
    t_rot = scale[:, None] * q
    d = np.zeros((len(t_old), 3, 3))
    if hessian is not None:
        qhat = np.where(ok[:, None], q / np.where(ok, r, 1.0)[:, None], 0.0)
        dq = _dproject(t_old, normal, np.asarray(hessian, dtype=float))
        d = scale[:, None, None] * np.einsum("nij,njk->nik", np.eye(3) - _outer(qhat, qhat), dq)
    return t_rot, d


def coulomb_return_map(t_old, proj: Projection, slip_displacement, kappa, eps_t, mu) -> FrictionState:
    """Penalty-regularized Coulomb friction at n particles (module docstring for the equations).

    Args:
        t_old: tangential traction of the last converged step t_T,n (n, 3) [MPa] (any plane).
        proj: the particles' closest-point projection on the tool at the iterate (gap g,
            normal n, Hessian ∇∇g).
        slip_displacement: Δu − Δx_tool (n, 3) [mm], the particle's displacement in the step
            relative to the tool's translation.
        kappa: normal penalty κ [N/mm³] (p_N = κ⟨−g⟩), scalar or (n,).
        eps_t: tangential penalty ε_T [N/mm³], scalar or (n,).
        mu: Coulomb coefficient μ ≥ 0 [-].

    Returns:
        :class:`FrictionState`.
    """
    n, H = np.asarray(proj.normal, dtype=float), np.asarray(proj.hessian, dtype=float)
    g = np.asarray(proj.gap, dtype=float)
    a = np.asarray(slip_displacement, dtype=float)
    kappa = np.broadcast_to(np.asarray(kappa, dtype=float), g.shape)
    eps = np.broadcast_to(np.asarray(eps_t, dtype=float), g.shape)
    P = np.eye(3) - _outer(n, n)
    slip = np.einsum("nij,nj->ni", P, a)
    dslip = P + _dproject(a, n, H)
    t_rot, dt_rot = rotate_onto_tangent_plane(t_old, n, H)
    t_tr = t_rot - eps[:, None] * slip
    dt_tr = dt_rot - eps[:, None, None] * dslip
    p = kappa * np.maximum(-g, 0.0)
    # a particle touching the tool (g = 0) is in contact, as in the normal part: a body resting on
    # a tool at the start of a step sticks in the first Newton iterate (the elastic predictor of
    # the return map) instead of sliding freely — from a frictionless first iterate Newton can
    # cycle between stick and slip when a pressed face spreads by Poisson's effect
    contact = g <= 0.0
    norm = np.linalg.norm(t_tr, axis=1)
    limit = mu * p
    stick = contact & (norm <= limit)
    sliding = contact & ~stick
    that = np.where(sliding[:, None], t_tr / np.where(sliding, norm, 1.0)[:, None], 0.0)
    t = np.where(stick[:, None], t_tr, limit[:, None] * that)
    dp = -kappa[:, None] * n  # ∂p_N/∂x in contact
    D_slip = (mu * _outer(that, dp)
              + (limit / np.where(sliding, norm, 1.0))[:, None, None]
              * np.einsum("nij,njk->nik", np.eye(3) - _outer(that, that), dt_tr))
    D = np.where(stick[:, None, None], dt_tr, np.where(sliding[:, None, None], D_slip, 0.0))
    diss = np.where(sliding, limit * (norm - limit) / eps, 0.0)
    return FrictionState(t, D, stick, slip, diss, p)
