"""J2 plasticity through the finite-element solver: homogeneous tension follows the law,
the assembled tangent is the derivative of the assembled residual, Newton is quadratic."""


import numpy as np
import pytest
from scenes import scene, uniaxial
from tangent import assert_tangent_matches_fd, plastic_state

import pfemx
from pfemx.effects.plasticity import J2Plasticity
from pfemx.materials.hardening import hardening_law

# tier (tests/conftest.py): every test here runs a scene or assembles forms
pytestmark = pytest.mark.integration

STEEL = {"law": "neo_hookean", "E": 206.9e3, "nu": 0.29}
LAWS = {
    "linear": {"hardening": "linear", "sigma_y": 450.0, "H": 1290.0},
    "voce": {"hardening": "voce", "sigma_y": 450.0, "K_inf": 715.0, "delta": 16.93, "H": 129.24},
    "johnson_cook": {"hardening": "johnson_cook", "A": 782.7, "B": 498.4, "n": 0.28, "C": 0.028,
                     "eps_dot_0": 1e-4, "theta_melt": 1873.15},
}


def _plastic_bar(formulation, law, stretch=1.3, dt=0.05):
    d = uniaxial(formulation, stretch, dt=dt)
    d["material"] = dict(STEEL)
    d["plasticity"] = dict(LAWS[law])
    return d


@pytest.mark.parametrize("law", list(LAWS))
@pytest.mark.parametrize("formulation", ["u", "u-p", "u-phi"])
def test_homogeneous_tension_follows_the_law(formulation, law):
    d = _plastic_bar(formulation, law)
    d["solver"] = {"rtol": 1e-12}
    r = pfemx.run(scene(d), progress=False)
    assert r.completed
    h = r.history
    area = (1 + h["corner_uy"]) * (1 + h["corner_uz"])  # current section of the unit cube [mm²]
    J = h["volume"] / r.summary["initial_volume"]
    tau = J * h["R_x1_x"] / area  # Kirchhoff axial stress [MPa]
    p = dict(LAWS[law])
    sy_law = hardening_law(p.pop("hardening"), **p)
    ep = h["ep_max"]
    plastic = ep > 0
    assert plastic.sum() >= 5 and ep[-1] > 0.2
    dep = np.diff(np.concatenate([[0.0], ep]))
    sy, _ = sy_law(ep - dep, dep, h["dt"], 293.15)
    np.testing.assert_allclose(tau[plastic], sy[plastic], rtol=1e-8)


@pytest.mark.parametrize("formulation", ["u", "u-p", "u-phi"])
def test_newton_is_quadratic_in_plastic_steps(formulation):
    r = pfemx.run(scene(_plastic_bar(formulation, "voce", dt=0.1)), progress=False)
    orders = []
    for row in r.rows[1:]:
        res = row["residual_history"]
        res = res[res > 1e-14 * res[0]]
        if len(res) >= 3:
            e0, e1, e2 = res[-3:]
            orders.append(np.log(e2 / e1) / np.log(e1 / e0))
    assert orders and min(orders) >= 1.8, orders


@pytest.mark.parametrize("formulation", ["u", "u-p", "u-phi"])
def test_assembled_tangent_equals_finite_differences(formulation):
    """On a random plastic state the Jacobian matches central differences of the residual to 1e-6."""
    d = _plastic_bar(formulation, "johnson_cook")
    d["geometry"]["divisions"] = [2, 2, 2]
    rng = np.random.default_rng(3)
    mech, plast = plastic_state(scene(d), J2Plasticity, rng)
    # plastic_state: a pre-strained history ēᵖ > 0 (and an elastic b with some shear)
    scale = np.full(mech.w.x.array.size, 0.02)  # displacements [mm]; p [MPa] much larger
    if mech.scalar_name == "p":
        scale[mech.s_map] = 200.0
    w0 = scale * rng.standard_normal(scale.size)
    if mech.scalar_name == "phi":
        w0[mech.s_map] += 1.0
    assert_tangent_matches_fd(mech, plast, w0, scale, rng)


def test_elastic_unloading_keeps_plastic_strain():
    d = _plastic_bar("u-p", "voce", stretch=1.05, dt=0.1)
    d["bc"][-1]["ux"] = {"t": [0.0, 1.0, 2.0], "value": [0.0, 0.05, 0.049]}
    d["time"] = {"end": 2.0, "dt": 0.1}
    r = pfemx.run(scene(d), progress=False)
    h = r.history
    k = np.searchsorted(h["time"], 1.0)
    assert h["ep_max"][-1] == pytest.approx(h["ep_max"][k], rel=1e-12)  # unloading is elastic
    assert h["R_x1_x"][-1] < h["R_x1_x"][k]
