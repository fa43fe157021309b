"""Isotropic hardening laws σ_y(ēᵖ, ε̇ᵖ, θ) [MPa] on numpy arrays (seed eqs. 33–35).

Each law is evaluated at the end of a step, ēᵖ = ēᵖₙ + Δē, ε̇ᵖ = Δē/Δt, and returns
``(sigma_y, dsigma_y_dDe)``: the flow stress and its total derivative with respect to the
plastic-strain increment Δē (strain hardening plus, for rate-dependent laws, 1/Δt times the
rate sensitivity). The return map needs nothing else.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["JohnsonCook", "LinearHardening", "Voce", "hardening_law"]


@dataclass(frozen=True)
class LinearHardening:
    """σ_y = σ_y0 (1 − w0 (θ − θ_ref)) + H ēᵖ   [MPa]; ``w0`` [1/K] softens the initial yield."""

    sigma_y: float
    H: float = 0.0
    w0: float = 0.0
    theta_ref: float = 293.15

    def __call__(self, ep_n, dep, dt, theta):
        soft = 1.0 - self.w0 * (theta - self.theta_ref)
        ep = ep_n + dep
        return self.sigma_y * soft + self.H * ep, np.full_like(np.asarray(ep, float), self.H)


@dataclass(frozen=True)
class Voce:
    """Voce saturation plus linear hardening with thermal softening (seed eq. 35; Simo & Miehe 1992).

        σ_y = σ_y0 (1 − w0 Δθ) + [(K∞ − σ_y0)(1 − e^(−δ ēᵖ)) + H ēᵖ] (1 − wh Δθ),  Δθ = θ − θ_ref

    With ``wh = w0`` this is the seed's eq. 35, (K∞ − (K∞ − σ₀) e^(−δē) + H ē)(1 − w0 Δθ);
    Simo & Miehe soften the hardening part with their own ``wh``. Stresses in MPa, w in 1/K.
    """

    sigma_y: float
    K_inf: float
    delta: float
    H: float = 0.0
    w0: float = 0.0
    wh: float = 0.0
    theta_ref: float = 293.15

    def __call__(self, ep_n, dep, dt, theta):
        d_theta = theta - self.theta_ref
        ep = ep_n + dep
        e = np.exp(-self.delta * ep)
        soft_h = 1.0 - self.wh * d_theta
        sy = self.sigma_y * (1.0 - self.w0 * d_theta) + ((self.K_inf - self.sigma_y) * (1.0 - e) + self.H * ep) * soft_h
        dsy = ((self.K_inf - self.sigma_y) * self.delta * e + self.H) * soft_h
        return sy, dsy


@dataclass(frozen=True)
class JohnsonCook:
    """Johnson–Cook flow stress (seed eq. 34) [MPa].

        σ_y = (A + B ēⁿ)(1 + C ln ε̇*)(1 − θ*ᵐ),  ε̇* = max(ε̇/ε̇₀, 1),  θ* = clip((θ − θ_ref)/(θ_melt − θ_ref), 0, 1)

    ε̇* is clipped at 1 so the rate term never softens below the reference rate. The strain
    term's slope n ēⁿ⁻¹ is infinite at ē = 0 for n < 1: it is evaluated at max(ē, ē_floor)
    with ē_floor = 1e-8, a regularization far below any strain the model resolves.
    """

    A: float
    B: float
    n: float
    C: float = 0.0
    m: float = 1.0
    eps_dot_0: float = 1.0
    theta_melt: float = 1e30
    theta_ref: float = 293.15
    ep_floor: float = 1e-8

    def __call__(self, ep_n, dep, dt, theta):
        ep = np.maximum(ep_n + dep, self.ep_floor)
        strain = self.A + self.B * ep**self.n
        dstrain = self.B * self.n * ep ** (self.n - 1.0)
        rate_star = np.asarray(dep, float) / (dt * self.eps_dot_0)
        fast = rate_star > 1.0
        log_rate = np.where(fast, np.log(np.where(fast, rate_star, 1.0)), 0.0)
        rate = 1.0 + self.C * log_rate
        drate = np.where(fast, self.C / np.maximum(np.asarray(dep, float), 1e-300), 0.0)
        t_star = np.clip((theta - self.theta_ref) / (self.theta_melt - self.theta_ref), 0.0, 1.0)
        therm = 1.0 - t_star**self.m
        return strain * rate * therm, (dstrain * rate + strain * drate) * therm


_LAWS = {"linear": LinearHardening, "voce": Voce, "johnson_cook": JohnsonCook}


def hardening_law(name: str, **params):
    """Build a law by its scene name (``linear``, ``voce``, ``johnson_cook``)."""
    return _LAWS[name](**params)
