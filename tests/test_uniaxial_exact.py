"""Finite-strain Neo-Hookean uniaxial stretch to λ = 2 against the exact solution.

The exact state (σ₂₂ = σ₃₃ = 0) is solved independently by Brent's method in
:func:`pfemx.materials.hyperelastic.uniaxial_stress_neo_hookean`; every formulation must
reproduce it to round-off because the state is homogeneous (PPP term vanishes).
"""

import numpy as np
import pytest
from scenes import scene, uniaxial

import pfemx
from pfemx.materials.hyperelastic import uniaxial_stress_neo_hookean

# tier (tests/conftest.py): every test here runs a scene or assembles forms
pytestmark = pytest.mark.integration

E, NU = 1000.0, 0.3
MU, KAPPA = E / (2 * (1 + NU)), E / (3 * (1 - 2 * NU))


@pytest.mark.parametrize("formulation", ["u", "u-p", "u-phi"])
def test_uniaxial_stretch_to_two(formulation):
    r = pfemx.run(scene(uniaxial(formulation, 2.0)), progress=False)
    assert r.completed
    lt, sigma = uniaxial_stress_neo_hookean(2.0, MU, KAPPA)
    h = r.history
    # force on the pulled face = Cauchy stress × current area (λₜ² × 1 mm²) [N]
    assert h["R_x1_x"][-1] == pytest.approx(sigma * lt**2, rel=1e-9)
    assert h["corner_uy"][-1] == pytest.approx(lt - 1.0, rel=1e-9)
    assert h["corner_uz"][-1] == pytest.approx(lt - 1.0, rel=1e-9)
    if formulation == "u-p":  # p = U'(J) of the exact state [MPa]
        J = 2.0 * lt**2
        assert h["corner_p"][-1] == pytest.approx(KAPPA / 2 * (J - 1 / J), rel=1e-9)
    if formulation == "u-phi":
        assert h["corner_phi"][-1] == pytest.approx(2.0 * lt**2, rel=1e-9)


@pytest.mark.parametrize("formulation", ["u", "u-p", "u-phi"])
def test_newton_converges_quadratically(formulation):
    """Observed order of the last Newton iterates above round-off is ≥ 1.8 (exact tangent)."""
    r = pfemx.run(scene(uniaxial(formulation, 2.0)), progress=False)
    orders = []
    for row in r.rows:
        res = row["residual_history"]
        res = res[res > 1e-14 * res[0]]  # drop iterates at round-off (≈ 50 ε)
        if len(res) >= 3:
            e0, e1, e2 = res[-3:]
            orders.append(np.log(e2 / e1) / np.log(e1 / e0))
    assert orders, "no step had three iterates above round-off"
    assert min(orders) >= 1.8, orders
