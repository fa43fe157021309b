"""Surface loads effect (seed eq. 14): tractions and follower pressures on named regions.

Built only when a scene has a ``traction`` or ``pressure`` condition. Load values are
``fem.Constant`` updated each step, so the form compiles once. The equations of each load (per
current area, per reference area — a dead load —, follower pressure) are in
:mod:`pfemx.forms.loads`.

History: per loaded region the resultant of its loads at the converged iterate,
``load_<region>_x/y/z`` = ∫ q dAₙ [N] (q the force per unit mesh area the residual applies), and a
loaded region named in ``output.reactions`` gets that resultant in ``R_<region>_*`` — the force its
conditions exert on the body.
"""

from __future__ import annotations

import numpy as np
import ufl

from .._dolfinx import MPI, PETSc, fem
from ..forms import loads
from .base import Effect

__all__ = ["SurfaceLoads"]


class SurfaceLoads(Effect):
    """Residual terms −∫ q·η dAₙ of the regions that carry a load (q from :func:`loads.density`)."""

    key = "surface_loads"
    forms = ("surface_loads", "load_resultants")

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
                c = fem.Constant(m, np.zeros(mech.gdim, dtype=PETSc.ScalarType))
            else:
                c = fem.Constant(m, PETSc.ScalarType(0.0))
            self.terms.append((bc, c, k))
        self.regions = list(dict.fromkeys(bc.region for bc in items))  # loaded regions, scene order
        registry["surface_loads"] = len(self.terms)
        self._resultants = None  # compiled at the first measure (the facet tags are frozen by then)

    def _density(self, bc, c):
        """The force per unit mesh area q [MPa] of one load, at the current iterate."""
        du, _ = self.mech.split(self.mech.w)
        N = ufl.FacetNormal(self.mech.mesh)
        return loads.density(bc.type, c, du, self.mech.U, N, self.mech.kinematics, bc.area, self.mech.plane)

    def residual(self):
        """Sum of the load terms −∫ q·η dAₙ (residual sign: internal − external)."""
        v, _ = self.mech.split(ufl.TestFunction(self.mech.W))
        R = 0
        for bc, c, k in self.terms:
            ds = self.mech.boundary.measure(k, {"quadrature_degree": 2})
            R += -ufl.dot(self._density(bc, c), v) * ds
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

    # ---------------------------------------------------------------- measures
    def resultants(self) -> dict[str, np.ndarray]:
        """Applied force ∫ q dAₙ [N] per loaded region at the current iterate (sum of its loads)."""
        if self._resultants is None:
            self._resultants = {}
            for name in self.regions:
                forms = []
                for i in range(self.mech.gdim):
                    integrand = 0
                    for bc, c, k in self.terms:
                        if bc.region == name:
                            ds = self.mech.boundary.measure(k, {"quadrature_degree": 2})
                            integrand += self._density(bc, c)[i] * ds
                    forms.append(fem.form(integrand))
                self._resultants[name] = forms
        comm = self.mech.mesh.comm
        # a 2D body's resultants have z = 0 (the history keeps its x, y, z columns)
        return {name: np.array([comm.allreduce(fem.assemble_scalar(f), op=MPI.SUM) for f in forms]
                               + [0.0] * (3 - len(forms)))
                for name, forms in self._resultants.items()}

    def columns(self) -> list[str]:
        """``load_<region>_x/y/z`` [N] per loaded region."""
        return [f"load_{name}_{c}" for name in self.regions for c in "xyz"]

    def reactions(self) -> dict[str, np.ndarray]:
        """The applied resultant of each loaded region named in ``output.reactions`` [N]."""
        named = set(self.mech.scene.output.reactions)
        return {name: f for name, f in self.resultants().items() if name in named}

    def converged(self) -> dict[str, float]:
        """The applied resultants at the converged iterate (the loads of the step's end)."""
        return {f"load_{name}_{c}": float(v) for name, f in self.resultants().items()
                for c, v in zip("xyz", f, strict=True)}
