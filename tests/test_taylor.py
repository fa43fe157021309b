"""Coarse Taylor impact over the first 20 µs (seed §4.2 scene, h = 1.2 mm): energy balance,
positive elements, no wall penetration, monotone mushrooming, and u–p ≈ u–φ."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

# tier (tests/conftest.py): every test here runs a scene or assembles forms
pytestmark = pytest.mark.integration

DEMO = Path(__file__).resolve().parents[1] / "demos" / "taylor" / "run_taylor.py"


def _demo():
    spec = importlib.util.spec_from_file_location("run_taylor", DEMO)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


_RUNS: dict = {}


def _early(formulation):
    if formulation not in _RUNS:
        _RUNS[formulation] = _demo().run_case(formulation, size=1.2, end=2e-5)
    return _RUNS[formulation]


@pytest.fixture(scope="module", params=["u-p", "u-phi"])
def early(request):
    return _early(request.param)


def test_energy_balance(early):
    # kinetic + stored + plastic work against the kinetic energy of the discrete initial state
    # (the impact face starts at rest on the wall); the analytic 239.6 J includes that face layer
    assert early["status"] == "completed"
    bal = early["energy"] / early["initial_kinetic_model"]
    assert np.all(np.abs(bal - 1) < 0.02), bal.min()
    KE0 = _demo().KE0
    assert abs(early["initial_kinetic_model"] / KE0 - 1) < 0.05  # face layer of a 1.2 mm mesh


def test_elements_stay_positive_and_nothing_passes_the_wall(early):
    h = early["history"]
    assert h["J_min"].min() > 0
    assert early["penetration"].max() < 0.01 * early["h_min"]  # < 1 % of the smallest edge


def test_base_mushrooms_and_bar_shortens(early):
    assert np.all(np.diff(early["radius"]) > -1e-9) and early["radius"][-1] > 5.0
    assert np.all(np.diff(early["length"]) < 1e-9) and early["length"][-1] < 29.0
    assert early["particles"] > 0 and early["ep_max"][-1] > 1.0


@pytest.fixture(scope="module")
def remeshed():
    """The same 20 µs with the PFEM regeneration every 5 steps of 0.1 µs (u–p), the
    energy-conserving Newmark (γ = ½) and the default volume-weighted ("sampled") history
    transfer. With the closest-element transfer the balance drifted upward here (0.998 …
    1.020, measured): the regenerations injected energy."""
    return _demo().run_case("u-p", size=1.2, end=2e-5, remesh_every=5, dt=1e-7, gamma=0.5)


def test_remeshed_energy_balance_and_positive_elements(remeshed):
    assert remeshed["status"] == "completed" and remeshed["transfer"] == "sampled"
    bal = remeshed["energy"] / remeshed["initial_kinetic_model"]
    # measured 0.9977 … 1.0002 (the sampled transfer neither injects energy nor, at γ = ½,
    # damps it); 0.5 % leaves room for platform noise, the closest rule's +2 % fails it
    assert np.all(np.abs(bal - 1) < 0.005), (bal.min(), bal.max())
    print(f"remeshed energy balance over 20 µs: {bal.min():.4f} … {bal.max():.4f}")
    h = remeshed["history"]
    assert h["J_min"].min() > 0
    assert remeshed["penetration"].max() < 0.01 * remeshed["h_min"]


def test_remeshed_particle_bookkeeping(remeshed):
    h = remeshed["history"]
    # every row: particles after this step's regeneration = before + inserted − removed
    before = np.concatenate([[remeshed["initial_particles"]], h["particles"][:-1]])
    np.testing.assert_array_equal(h["particles"], before + h["inserted"] - h["removed"])
    assert h["inserted"].sum() > 0 and h["removed"].sum() > 0  # the regeneration did both
    assert remeshed["final_particles"] == h["particles"][-1]
    assert remeshed["history"]["cells"][-1] == remeshed["final_cells"]


def test_remeshed_mushrooms_like_the_fixed_mesh(remeshed):
    # regeneration changes the discretization, not the physics: radius and length at 20 µs
    # agree with the run on the initial mesh to a few per cent
    early = _early("u-p")
    assert remeshed["radius"][-1] == pytest.approx(early["radius"][-1], rel=0.05)
    assert remeshed["length"][-1] == pytest.approx(early["length"][-1], rel=0.01)
