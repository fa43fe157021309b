"""The constitutive object of one mesh: built before any effect and handed to the forms.

It holds the elastic law of ``material.law`` (:mod:`pfemx.forms.elastic`: one ψ with its stresses
and energies) and the two stresses the forms use (seed eqs. 30–35):

* the Kirchhoff deviator τ_dev(b̄ᵉ): the law's μ dev b̄ᵉ, or the J2 return map's deviator when the
  scene declares plasticity (:meth:`Constitutive.use_deviator`);
* the volumetric Kirchhoff stress τ_vol(J) = J U'(J), minus the thermal pressure 3ακ(θ − θ_ref) of
  the coupling energy M(θ, J) = −3ακ(θ − θ_ref) ln J (seed eq. 31) when the scene declares heat
  conduction with expansion (:meth:`Constitutive.add_pressure`).

μ and κ are ``fem.Constant`` [MPa], so a new step or mesh never recompiles a form.
"""

from __future__ import annotations

from ._dolfinx import PETSc, fem
from .forms.elastic import LAWS

__all__ = ["Constitutive"]


class Constitutive:
    """The material law on ``mesh`` for ``scene`` (its ``material`` and ``formulation.kinematics``)."""

    def __init__(self, scene, mesh):
        mat = scene.material
        self.mu = fem.Constant(mesh, PETSc.ScalarType(mat.mu))
        self.kappa = fem.Constant(mesh, PETSc.ScalarType(mat.kappa))
        law = LAWS[mat.law](self.mu, self.kappa)
        self.law = law.small_strain() if scene.formulation.kinematics == "linear" else law
        self.tau_dev = getattr(self.law, "tau_dev", None)
        self.elastic = True  # False once J2 plasticity supplies the deviator
        self.pressure = None

    def use_deviator(self, tau_dev) -> None:
        """Let ``tau_dev`` (a UFL map b̄ᵉ_tr → the returned Kirchhoff deviator) replace the elastic one."""
        self.tau_dev, self.elastic = tau_dev, False

    def add_pressure(self, pressure) -> None:
        """Subtract ``pressure`` (UFL, e.g. the thermal pressure 3ακ(θ − θ_ref) [MPa]) from τ_vol."""
        self.pressure = pressure

    def tau_vol(self, J):
        """τ_vol(J) = J U'(J) (− the added pressure) [MPa]."""
        if self.pressure is None:
            return self.law.tau_vol(J)
        return self.law.tau_vol(J) - self.pressure
