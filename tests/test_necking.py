"""Coarse necking regression (seed §4.1 model on a 5 × 2 × 13 mesh): the force peaks and
softens, the neck forms at the imperfection, ΔT_max is positive and grows, no step fails,
Newton needs at most 8 iterations per step and converges quadratically."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

# tier (tests/conftest.py): every test here runs a scene or assembles forms
pytestmark = pytest.mark.integration

DEMO = Path(__file__).resolve().parents[1] / "demos" / "necking" / "run_necking.py"


def _demo():
    spec = importlib.util.spec_from_file_location("run_necking", DEMO)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module", params=["u-p", "u-phi"])
def coarse(request):
    return _demo().run_case(request.param, divisions=(5, 2, 13))


def test_force_peaks_then_softens(coarse):
    F = coarse["force"]
    k = int(np.argmax(F))
    assert coarse["status"] == "completed" and coarse["cutbacks"] == 0
    assert 0.2 * len(F) < k < 0.8 * len(F)
    assert F[-1] < 0.8 * F[k]
    # peak nominal force of the full 16 × 4 section: ≈ 39.5 kN from the Considère point before
    # thermal softening (617 MPa × 64 mm², derived from Table 1); softening lowers it
    assert 33e3 < F[k] < 39.5e3


def test_neck_forms_at_the_imperfection(coarse):
    h = coarse["history"]
    mid = -h["neck_ux"][-1] / 7.88        # lateral contraction at mid-length
    quarter = -h["quarter_ux"][-1] / 7.94  # ... at a quarter of the length
    assert mid > 2.0 * quarter > 0


def test_temperature_rises(coarse):
    dT = coarse["dT"]
    assert dT[-1] > 30.0
    plastic = coarse["ep"] > 0.02
    assert np.all(np.diff(dT[plastic]) > -1e-9)  # grows once plastic flow dominates
    # thermoelastic cooling in the elastic first step (≈ −αθ₀σ/ρc ≈ −0.3 K; the ends stay at θ₀)
    assert -0.5 < coarse["history"]["theta_min"][0] - 293.15 < -0.1


def test_newton_iteration_count(coarse):
    assert coarse["max_newton"] <= 8


def test_newton_terminal_rate_is_quadratic():
    """Without the predictor each step takes enough iterations to see the terminal rate."""
    import pfemx

    s = pfemx.load_scene(DEMO.parent / "necking.toml").replace(**{
        "geometry.divisions": [5, 2, 13], "output.fields": False, "solver.predictor": "zero",
        "solver.rtol": 1e-10, "time.end": 3.0})  # past the force peak (t ≈ 2.5 s)
    r = pfemx.run(s, progress=False)
    assert r.completed
    floor = 1e-13 * np.abs(r.history["R_end_z"]).max()  # round-off of the internal forces [N]
    orders = []
    for row in r.rows:
        # from the first update on: ‖R₀‖ also holds the prescribed increments (lifted rows x − g)
        res = row["residual_history"][1:]
        res = res[res > floor]
        if len(res) >= 3:
            e0, e1, e2 = res[-3:]
            orders.append(np.log(e2 / e1) / np.log(e1 / e0))
    assert len(orders) >= 10 and np.median(orders) >= 1.8 and np.mean(np.array(orders) > 1.5) > 0.9, orders
