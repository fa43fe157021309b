"""Uncoupled Neo-Hookean law on numpy arrays (seed eq. 30), for kernels and exact solutions.

U(J) = κ/2 (½(J² − 1) − ln J),  W(b̄) = μ/2 (tr b̄ − 3),  τ = J U'(J) I + μ dev b̄.
Stresses in MPa; arrays shaped ``(..., 3, 3)``.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import brentq

__all__ = ["kirchhoff_neo_hookean", "uniaxial_stress_neo_hookean"]


def kirchhoff_neo_hookean(b: np.ndarray, J: np.ndarray, mu: float, kappa: float) -> np.ndarray:
    """τ(b, J) [MPa]; ``J`` is passed separately so its sign survives (det b = J²)."""
    J = np.asarray(J)[..., None, None]
    b_bar = J ** (-2.0 / 3.0) * b
    tr = np.trace(b_bar, axis1=-2, axis2=-1)[..., None, None]
    eye = np.eye(3)
    return kappa / 2 * (J**2 - 1) * eye + mu * (b_bar - tr / 3 * eye)


def uniaxial_stress_neo_hookean(stretch: float, mu: float, kappa: float) -> tuple[float, float]:
    """Homogeneous uniaxial stress: returns (lateral stretch, Cauchy σ₁₁ [MPa]).

    F = diag(λ, λₜ, λₜ) with σ₂₂ = σ₃₃ = 0 solved for λₜ by Brent's method (exact to round-off).
    """
    def tau(lt):
        b = np.diag([stretch**2, lt**2, lt**2])
        return kirchhoff_neo_hookean(b, stretch * lt**2, mu, kappa)

    lt = brentq(lambda s: tau(s)[1, 1], 1e-3, 1e3, xtol=1e-15, rtol=4 * np.finfo(float).eps)
    return lt, float(tau(lt)[0, 0] / (stretch * lt**2))
