"""PFEM regeneration of a 2D body on DOLFINx (plane strain, P1 triangles): the cloud of a DOLFINx
triangle mesh (whose triangles are not all counter-clockwise) regenerates through the constrained
path, the new mesh carries a homogeneous elasto-plastic state exactly and keeps solving."""

import copy

import numpy as np
import pytest
from scenes import scene
from test_plane import SQUARE, VOCE
from test_regenerate import _step

from pfemx._dolfinx import MPI
from pfemx.geometry import create_body
from pfemx.remesh import RemeshCriteria
from pfemx.simulation import PHASES, _Model, regenerate

pytestmark = pytest.mark.integration


def _tension():
    """The unit square in plane-strain J2 tension (x = 0, y = 0 symmetric, x = 1 pulled), its
    interior warped so that the mesh is irregular."""
    d = copy.deepcopy(SQUARE)
    d["geometry"]["transform"] = [f"{c} + 0.04*sin(pi*{c})*sin({a}*x + {b}*y)"
                                  for c, a, b in (("x", 12.99, 78.23), ("y", 39.35, 11.14))]
    d["material"] = {"law": "neo_hookean", "E": 206.9e3, "nu": 0.29, "density": 7.8e-9}
    d["plasticity"] = dict(VOCE)
    d["bc"] = [{"region": "x0", "type": "symmetry"}, {"region": "y0", "type": "symmetry"},
               {"region": "x1", "type": "displacement", "ux": "0.3*t"}]
    d["time"] = {"end": 1.0, "dt": 0.05}
    d["solver"] = {"rtol": 1e-12}
    d["output"] = {"fields": False}
    return scene(d)


@pytest.mark.parametrize("criteria", [RemeshCriteria(h_max=0.15), RemeshCriteria(h_max=0.15, refine_boundary=True)],
                         ids=["h_max", "refine_boundary"])
def test_regeneration_of_a_plane_strain_body_carries_its_homogeneous_state(criteria):
    s = _tension()
    timers = dict.fromkeys(PHASES + ("thermal", "remesh"), 0.0)
    model = _Model(s, create_body(MPI.COMM_WORLD, s.geometry), timers)
    dt = 0.05
    for k in range(4):
        _step(model, (k + 1) * dt, dt, dt if k else None)
    ep = model.find("plasticity").ep_cells()
    assert ep.min() > 0 and np.ptp(ep) < 1e-9 * ep.max()  # homogeneous and plastic
    area, cells = model.integral(model.volume_form), model.n_cells
    new, report = regenerate(model, criteria)
    assert report.fallback is None and report.inserted > 0 and new.n_cells > cells
    assert report.volume_before == pytest.approx(area, rel=1e-12)
    assert new.integral(new.volume_form) == pytest.approx(area, rel=1e-12)
    np.testing.assert_allclose(new.find("plasticity").ep_cells(), ep[0], rtol=1e-10)
    _step(new, 5 * dt, dt, dt)  # the regenerated model solves on
    new.destroy()
