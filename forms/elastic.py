"""Elastic laws in UFL: each is one stored energy ψ with the stresses that come from it.

Finite strain (seed eq. 30), uncoupled Neo-Hookean per reference volume,

    ψ(b̄, J) = W(b̄) + U(J),   W = μ/2 (tr b̄ − 3),   U = κ/2 (½(J² − 1) − ln J),
    τ_dev = dev(2 b̄ ∂W/∂b̄) = μ dev b̄,   τ_vol = J U'(J) = κ/2 (J² − 1),

and its small-strain limit, ψ(ε) = μ dev ε : dev ε + κ/2 (tr ε)², σ = 2μ dev ε + κ tr ε I.
tests/test_constitutive.py checks each stress against ``ufl.diff`` of its energy. Units: μ, κ and
every stress and energy density in MPa (= N·mm/mm³).
"""

import ufl

from .kinematics import dev


class NeoHookean:
    """The uncoupled Neo-Hookean law (``material.law = "neo_hookean"``)."""

    def __init__(self, mu, kappa):
        self.mu, self.kappa = mu, kappa

    def W(self, b_bar):
        """Isochoric energy, W of b̄ [MPa]."""
        return self.mu / 2 * (ufl.tr(b_bar) - 3)

    def U(self, J):
        """Volumetric energy, U of J [MPa]."""
        return self.kappa / 2 * ((J**2 - 1) / 2 - ufl.ln(J))

    def dU(self, J):
        """U'(J) [MPa]."""
        return self.kappa / 2 * (J - 1 / J)

    def tau_dev(self, b_bar):
        """Kirchhoff deviator μ dev b̄ [MPa]."""
        return self.mu * dev(b_bar)

    def tau_vol(self, J):
        """Volumetric Kirchhoff stress J U'(J) [MPa]."""
        return J * self.dU(J)

    def volume_ratio(self, p, pressure=0.0):
        """The J whose constitutive pressure is ``p`` [MPa] (the u–p pressure equation's pairing).

        The pressure row of :mod:`pfemx.forms.mixed_up` asks τ_vol(J)/J = p, with
        τ_vol = J U'(J) − a (a the added thermal pressure [MPa], else 0):
        κ/2 (J − 1/J) − a/J = p, i.e. κ/2 J² − p J − (κ/2 + a) = 0, whose positive root is

            J_p = (p + √(p² + κ² + 2κa)) / κ    (a = 0: J_p = r + √(r² + 1), r = p/κ).
        """
        k = self.kappa
        return (p + ufl.sqrt(p**2 + k**2 + 2 * k * pressure)) / k

    def small_strain(self):
        """The law's small-strain limit (``kinematics = "linear"``)."""
        return LinearElastic(self.mu, self.kappa)


class LinearElastic:
    """Hooke's law (``material.law = "linear_elastic"``, small strain only)."""

    def __init__(self, mu, kappa):
        self.mu, self.kappa = mu, kappa

    def energy_dev(self, eps):
        """μ dev ε : dev ε [MPa]."""
        return self.mu * ufl.inner(dev(eps), dev(eps))

    def energy_vol(self, tr_eps):
        """κ/2 (tr ε)² [MPa]."""
        return 0.5 * self.kappa * tr_eps**2

    def sigma_dev(self, eps):
        """2μ dev ε [MPa]."""
        return 2 * self.mu * dev(eps)

    def sigma(self, eps):
        """σ = 2μ dev ε + κ tr ε I [MPa]."""
        return self.sigma_dev(eps) + self.kappa * ufl.tr(eps) * ufl.Identity(3)

    def small_strain(self):
        return self


#: ``material.law`` → its law
LAWS = {"neo_hookean": NeoHookean, "linear_elastic": LinearElastic}
