"""Rigid tools described mathematically (seed §3.1), not by a mesh: numpy kernels only.

A tool answers, for an array of particle positions, the closest-point projection onto its
surface — signed gap, outward normal, contact zone and the Hessian of the signed distance —
and the penalty force and consistent stiffness built from it (seed eqs. 36–41), and the
penalty-regularized Coulomb friction return map (:mod:`pfemx.tools.friction`). Nothing here
imports DOLFINx; the contact effect evaluates these kernels at the boundary particles.
"""

from .friction import FrictionState, coulomb_return_map, rotate_onto_tangent_plane
from .geometry import (
    CuttingTool,
    Projection,
    RigidPlane,
    Zone,
    contributory_area,
    default_penalty,
    penalty_force_and_stiffness,
)

__all__ = ["CuttingTool", "FrictionState", "Projection", "RigidPlane", "Zone", "contributory_area",
           "coulomb_return_map", "default_penalty", "penalty_force_and_stiffness", "rotate_onto_tangent_plane"]
