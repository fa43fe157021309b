"""Cook's membrane (plane strain, linear elastic): locking-free mixed forms, locking P1.

References (in :mod:`pfemx.benchmarks.cook`): tip displacement 8.0 mm for E 240.565 MPa,
ν 0.4999; 32.25 mm for E 70 MPa, ν 1/3.
"""

import numpy as np
import pytest

import pfemx
from pfemx.benchmarks import COOK_REFERENCE, cook_scene

# tier (tests/conftest.py): every test here runs a scene or assembles forms
pytestmark = pytest.mark.integration

LEVELS = (16, 32, 64)


def _tip(n, formulation, **kw):
    r = pfemx.run(cook_scene(n, formulation, **kw), progress=False)
    assert r.completed
    # equilibrium: the clamp carries the whole applied shear (100 N per unit thickness)
    assert r.history["R_clamp_y"][-1] == pytest.approx(-100.0, rel=1e-7)
    return r.history["tip_uy"][-1]


@pytest.fixture(scope="module")
def incompressible():
    return {f: [_tip(n, f) for n in LEVELS] for f in ("u", "u-p", "u-phi")}


@pytest.mark.parametrize("formulation", ["u-p", "u-phi"])
def test_mixed_forms_do_not_lock(incompressible, formulation):
    tips = np.array(incompressible[formulation])
    ref = COOK_REFERENCE["incompressible"]
    assert np.all(np.diff(tips) > 0), f"not monotone: {tips}"
    assert abs(tips[-1] - ref) / ref < 0.02, tips
    # the error falls with refinement at least like h^1 (observed ≈ h^1.4 at these levels)
    err = ref - tips
    rate = np.polyfit(np.log(1.0 / np.array(LEVELS)), np.log(err), 1)[0]
    assert rate > 1.0, rate


def test_displacement_p1_locks(incompressible):
    tips = incompressible["u"]
    assert max(tips) < 0.5 * COOK_REFERENCE["incompressible"], tips


@pytest.mark.parametrize("formulation", ["u", "u-p", "u-phi"])
def test_compressible_all_formulations(formulation):
    tip = _tip(LEVELS[-1], formulation, E=70.0, nu=1 / 3)
    ref = COOK_REFERENCE["compressible"]
    assert abs(tip - ref) / ref < 0.02, tip
