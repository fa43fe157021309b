"""The round necking bar (demos/necking/necking_axi.toml and its 3D counterpart
necking_round.toml) at h = 1.6 mm: the peak force of the axisymmetric triangles equals that of
the 3D eighth bar, both lie below the Considère point of the Voce law (thermal softening lowers
it), and the neck forms at the imperfection and heats."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

# tier (tests/conftest.py): every test here runs a scene
pytestmark = pytest.mark.integration

DEMO = Path(__file__).resolve().parents[1] / "demos" / "necking" / "run_round.py"


def _demo():
    spec = importlib.util.spec_from_file_location("run_round", DEMO)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def runs():
    demo = _demo()
    return demo, {kind: demo.run_case(kind, 1.6) for kind in ("axisymmetric", "3d")}


def test_considere_point_of_the_voce_law():
    # by hand from Table 1 (σ_y 450, K∞ 715, δ 16.93, H 129.24 MPa): dσ/dε = σ at ε_c ≈ 0.122,
    # σ ≈ 697 MPa, nominal σ e^{−ε} ≈ 617 MPa
    F, e_c, s_c = _demo().considere_force()
    assert abs(e_c - 0.122) < 1e-3 and abs(s_c - 697.0) < 1.0
    assert F / (np.pi * 6.413**2) == pytest.approx(617.0, abs=1.0)


def test_both_models_run_without_cutback_and_soften(runs):
    _, r = runs
    for run in r.values():
        F = run["force"]
        k = int(np.argmax(F))
        assert run["status"] == "completed" and run["cutbacks"] == 0
        assert run["max_newton"] <= 8
        assert 0.2 * len(F) < k < 0.5 * len(F)
        assert F[-1] < 0.8 * F[k]


def test_axisymmetric_peak_force_equals_3d_and_lies_below_considere(runs):
    demo, r = runs
    F_c = demo.considere_force()[0]
    peaks = {kind: run["force"].max() for kind, run in r.items()}
    # measured: 75.21 kN (axisymmetric), 74.75 kN (3D), 79.73 kN (Considère, isothermal)
    assert peaks["axisymmetric"] == pytest.approx(peaks["3d"], rel=0.015)
    for peak in peaks.values():
        assert 0.92 * F_c < peak < F_c
    # the elongation at the peak: the same in both models (±1 step of 0.1 mm of elongation)
    at = {kind: run["elongation"][np.argmax(run["force"])] for kind, run in r.items()}
    assert abs(at["axisymmetric"] - at["3d"]) <= 0.1 + 1e-9


def test_the_neck_forms_at_the_imperfection_and_heats(runs):
    demo, r = runs
    for run in r.values():
        neck = 1 - run["neck_ratio"][-1]                     # radial contraction at z = 0
        quarter = -run["quarter_ux"][-1] / (demo.RADIUS * 0.9925)  # ... at z = L/4
        assert neck > 0.35 and neck > 5 * quarter > 0
        # the neck flows far beyond the homogeneous strain (ln 1.26 ≈ 0.23) and heats
        assert run["ep"][-1] > 0.5 and run["dT"][-1] > 80.0
        assert np.all(np.diff(run["dT"][run["ep"] > 0.02]) > -1e-9)
