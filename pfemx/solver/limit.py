"""Limit-load detection from the load path of the converged steps (pure numpy).

A load-controlled run cannot pass a limit load: beyond it no equilibrium exists at a larger load,
so every step fails and the step control cuts it back to ``time.dt_min``. Whether a run that
stopped so has met a limit of the structure, rather than a numerical failure, is read from the
**current stiffness parameter** (Bergan, Horrigmoe, Krakeland & Søreide 1978, "Solution techniques
for non-linear finite element problems", IJNME 12) of its last converged step. With P the vector
of the prescribed load values [MPa] and δ the displacements work-conjugate to them (δᵢ = ∫ ∂q/∂Pᵢ · u dA
[mm³], so that ΔW = P·Δδ [N·mm]), one step's incremental stiffness along the load path is

    k = ΔP·Δδ / Δδ·Δδ                        [MPa/mm³]

and the parameter S = k / max(k of the steps so far) is 1 while the response is as stiff as it
has been (a linear run: 1 to round-off) and falls to 0 as the load–displacement curve flattens at
a limit (negative past it). The decision S < ``time.limit_stiffness`` compares a continuous
measure with a threshold: at a limit S is orders of magnitude below the default 0.01, so the
last bits of the arithmetic do not flip it.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["stiffness_parameter"]


def stiffness_parameter(dP, dd, k_max: float) -> tuple[float, float]:
    """The current stiffness parameter of one step and the updated largest stiffness.

    Args:
        dP: increments of the prescribed load values over the step, shape ``(n,)`` [MPa].
        dd: increments of their work-conjugate displacements, shape ``(n,)`` [mm³].
        k_max: the largest incremental stiffness k = ΔP·Δδ / Δδ·Δδ of the earlier steps
            [MPa/mm³] (0 before the first step).

    Returns:
        ``(S, k_max)``: S = k / max(k_max, k) [-], NaN when the step tells nothing about the
        stiffness along the load path (no load change, no motion, or no stiffer step yet), and the
        largest k including this step's.
    """
    dP, dd = np.asarray(dP, dtype=float), np.asarray(dd, dtype=float)
    dd2, dP2 = float(dd @ dd), float(dP @ dP)
    if not (dd2 > 0.0 and dP2 > 0.0 and math.isfinite(dd2) and math.isfinite(dP2)):
        return math.nan, k_max
    k = float(dP @ dd) / dd2
    k_max = max(k_max, k)
    return (k / k_max if k_max > 0.0 else math.nan), k_max
