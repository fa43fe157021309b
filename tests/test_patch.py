"""Patch test: a homogeneous deformation imposed on the whole boundary is reproduced at every
interior particle to round-off, by every formulation, on a distorted mesh, over several steps.

Finite strain: u = t (F − I) X with a general (non-symmetric) F; the stored energy, p = U'(J)
(u–p) and φ = J (u–φ) must equal their exact homogeneous values. Small strain: u = t G X.
"""

import copy

import numpy as np
import pytest
from scenes import BLOCK, scene

import pfemx

# tier (tests/conftest.py): every test here runs a scene or assembles forms
pytestmark = pytest.mark.integration

F = np.array([[1.2, 0.1, 0.05], [0.02, 0.9, 0.1], [0.03, -0.05, 1.1]])
G = 1e-3 * np.array([[1.0, 2.0, -0.5], [0.3, -1.5, 0.7], [0.2, 0.1, 0.8]])
E, NU = 1000.0, 0.3
MU, KAPPA = E / (2 * (1 + NU)), E / (3 * (1 - 2 * NU))
CORNERS = [[0, 0, 0], [1.1, 0.1, 0], [0.05, 0.9, 0.1], [1.2, 1.1, 0.05],
           [0.1, 0, 1], [1, 0.1, 1.2], [0, 1.05, 0.95], [1.15, 1.2, 1.1]]
INTERIOR = np.array([[1, 1, 1], [2, 1, 2], [1, 2, 1], [2, 2, 2]]) / 3.0


def _trilinear(xi):
    s, t, u = xi
    w = [(1 - s) * (1 - t) * (1 - u), s * (1 - t) * (1 - u), (1 - s) * t * (1 - u), s * t * (1 - u),
         (1 - s) * (1 - t) * u, s * (1 - t) * u, (1 - s) * t * u, s * t * u]
    return sum(wi * np.array(c, float) for wi, c in zip(w, CORNERS, strict=True))


def _patch_scene(formulation, kinematics, H):
    d = copy.deepcopy(BLOCK)
    d["geometry"] = {"type": "mapped_box", "corners": CORNERS, "divisions": [3, 3, 3]}
    d["regions"] = {"surface": {"all": True}}
    d["material"]["law"] = "neo_hookean" if kinematics == "finite" else "linear_elastic"
    d["formulation"] = {"type": formulation, "kinematics": kinematics}
    comp = {}
    for i, c in enumerate("xyz"):
        comp[f"u{c}"] = f"t*({float(H[i, 0])!r}*x + {float(H[i, 1])!r}*y + {float(H[i, 2])!r}*z)"
    d["bc"] = [{"region": "surface", "type": "displacement", **comp}]
    d["time"] = {"end": 1.0, "dt": 1 / 3}
    d["solver"] = {"rtol": 1e-14, "atol": 1e-11}  # converge to round-off: the test is about exactness
    points = [_trilinear(p) for p in INTERIOR]
    d["output"]["probes"] = {f"p{k}": list(map(float, p)) for k, p in enumerate(points)}
    return scene(d), points


@pytest.mark.parametrize("formulation", ["u", "u-p", "u-phi"])
def test_patch_finite_strain(formulation):
    s, points = _patch_scene(formulation, "finite", F - np.eye(3))
    r = pfemx.run(s, progress=False)
    assert r.completed and r.summary["steps"] == 3
    h = r.history
    for k, X in enumerate(points):
        u = np.array([h[f"p{k}_u{c}"][-1] for c in "xyz"])
        np.testing.assert_allclose(u, (F - np.eye(3)) @ X, atol=1e-11)
    J = np.linalg.det(F)
    b_bar = J ** (-2 / 3) * F @ F.T
    psi = MU / 2 * (np.trace(b_bar) - 3) + KAPPA / 2 * ((J**2 - 1) / 2 - np.log(J))
    V0 = r.summary["initial_volume"]
    assert h["volume"][-1] == pytest.approx(J * V0, rel=1e-12)
    assert h["strain_energy"][-1] == pytest.approx(psi * V0, rel=1e-10)
    if formulation == "u-p":
        assert h["p0_p"][-1] == pytest.approx(KAPPA / 2 * (J - 1 / J), rel=1e-10)
    if formulation == "u-phi":
        assert h["p0_phi"][-1] == pytest.approx(J, rel=1e-12)


@pytest.mark.parametrize("formulation", ["u", "u-p", "u-phi"])
def test_patch_small_strain(formulation):
    s, points = _patch_scene(formulation, "linear", G)
    r = pfemx.run(s, progress=False)
    assert r.completed
    h = r.history
    for k, X in enumerate(points):
        u = np.array([h[f"p{k}_u{c}"][-1] for c in "xyz"])
        np.testing.assert_allclose(u, G @ X, atol=1e-14)
    tr = np.trace(G)
    if formulation == "u-p":
        assert h["p0_p"][-1] == pytest.approx(KAPPA * tr, rel=1e-9)
    if formulation == "u-phi":
        assert h["p0_phi"][-1] == pytest.approx(tr, rel=1e-9)
