"""The constitutive object of one mesh: built before any effect and handed to the forms.

It holds the elastic law of ``material.law`` (:mod:`pfemx.forms.elastic`: one ψ with its stresses
and energies) and the two stresses the forms use (seed eqs. 30–35):

* the Kirchhoff deviator τ_dev(b̄ᵉ): the law's μ dev b̄ᵉ, or the J2 return map's deviator when the
  scene declares plasticity (:meth:`Constitutive.use_deviator`); at small strain
  (``kinematics = "linear"``) the deviator σ_dev(ε) = 2μ dev ε, or with J2 the returned
  2μ dev(ε − εᵖₙ) − 2μ Δγ n of the additive split ε = εᵉ + εᵖ (:meth:`Constitutive.use_plastic_strain`
  holds εᵖ for the output stress and the stored energy);
* the volumetric Kirchhoff stress τ_vol(J) = J U'(J), minus the thermal pressure 3ακ(θ − θ_ref) of
  the coupling energy M(θ, J) = −3ακ(θ − θ_ref) ln J (seed eq. 31) when the scene declares heat
  conduction with expansion (:meth:`Constitutive.add_pressure`).

μ and κ are ``fem.Constant`` [MPa], so a new step or mesh never recompiles a form.
"""

from __future__ import annotations

import ufl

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
        self.eps_p = None  # plastic strain εᵖₙ (DG0) of small-strain J2, else None

    def use_deviator(self, tau_dev) -> None:
        """Let ``tau_dev`` replace the elastic deviator: at finite strain a UFL map b̄ᵉ_tr → the returned
        Kirchhoff deviator, at small strain a map ε → the returned Cauchy deviator (the two coincide
        in the linear theory, τ = Jσ with J = 1)."""
        self.tau_dev, self.elastic = tau_dev, False

    def use_plastic_strain(self, eps_p) -> None:
        """Small strain: the committed plastic strain εᵖₙ (UFL, traceless) of the additive split."""
        self.eps_p = eps_p

    def elastic_strain(self, eps):
        """εᵉ = ε − εᵖₙ (ε itself without plasticity): what the output stress and the energy see."""
        return eps if self.eps_p is None else eps - self.eps_p

    def sigma_dev(self, eps):
        """Small-strain deviator of the residual: 2μ dev ε, or the returned one under J2 [MPa]."""
        return self.law.sigma_dev(eps) if self.elastic else self.tau_dev(eps)

    def sigma(self, eps):
        """Small-strain stress of the displacement form: σ_dev(ε) + κ tr ε I [MPa] (tr εᵖ = 0)."""
        if self.elastic:
            return self.law.sigma(eps)
        return self.tau_dev(eps) + self.kappa * ufl.tr(eps) * ufl.Identity(3)

    def add_pressure(self, pressure) -> None:
        """Subtract ``pressure`` (UFL, e.g. the thermal pressure 3ακ(θ − θ_ref) [MPa]) from τ_vol."""
        self.pressure = pressure

    def volume_ratio(self, p):
        """J_p: the volume ratio whose τ_vol(J)/J (with the added pressure) is ``p`` [MPa] (finite strain)."""
        return self.law.volume_ratio(p, 0.0 if self.pressure is None else self.pressure)

    def tau_vol(self, J):
        """τ_vol(J) = J U'(J) (− the added pressure) [MPa]."""
        if self.pressure is None:
            return self.law.tau_vol(J)
        return self.law.tau_vol(J) - self.pressure
