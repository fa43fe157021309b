"""Surface loads effect (seed eq. 14): tractions and follower pressures on named regions.

Built only when a scene has a ``traction`` or ``pressure`` condition. Load values are
``fem.Constant`` updated each step, so the form compiles once.
"""

from __future__ import annotations

import numpy as np
import ufl

from .._dolfinx import PETSc, fem
from ..forms import loads
from .base import Effect

__all__ = ["SurfaceLoads"]


class SurfaceLoads(Effect):
    """Residual terms −∫ t·η da and ∫ p n·η da on the regions that carry them."""

    key = "surface_loads"
    forms = ("surface_loads",)

    def __init__(self, mech, model):
        super().__init__(mech, model)
        registry = model.registry
        m = mech.mesh
        s = mech.scene
        items = [bc for bc in s.bcs if bc.type in ("traction", "pressure")]
        self.terms = []
        for bc in items:
            k = mech.boundary.request(mech.facets[bc.region])
            if bc.type == "traction":
                c = fem.Constant(m, np.zeros(3, dtype=PETSc.ScalarType))
            else:
                c = fem.Constant(m, PETSc.ScalarType(0.0))
            self.terms.append((bc, c, k))
        registry["surface_loads"] = len(self.terms)

    def residual(self):
        """Sum of the load terms (residual sign: internal − external)."""
        du, _ = self.mech.split(self.mech.w)
        v, _ = self.mech.split(ufl.TestFunction(self.mech.W))
        kin = self.mech.kinematics
        R = 0
        for bc, c, k in self.terms:
            ds = self.mech.boundary.measure(k, {"quadrature_degree": 2})
            if bc.type == "traction":
                R += loads.traction(c, v, du, ds, kin)
            else:
                R += loads.pressure(c, v, du, ds, kin)
        return R

    @staticmethod
    def declared(scene) -> bool:
        return any(bc.type in ("traction", "pressure") for bc in scene.bcs)

    def begin_step(self, t_new: float, dt: float) -> None:
        self.update(t_new)

    def update(self, t_new: float):
        """Load values at the end of the step (t_new [s])."""
        for bc, c, _k in self.terms:
            if bc.type == "traction":
                c.value[:] = [fn(t_new) for fn in bc.vector]
            else:
                c.value = bc.scalar(t_new)
