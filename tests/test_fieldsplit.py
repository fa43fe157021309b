"""solver.linear = "fieldsplit" (FGMRES + Schur field split, GAMG): converges on a J2 u–p step and
gives MUMPS's displacement; refused for formulations other than u–p.

The step is that of bench/step_profile.py on a coarse block: the top face of a quarter cube pushed
down by 0.2 % (yield strain 0.15 %), so the whole block flows plastically in this one step.
"""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from pfemx._dolfinx import MPI, PETSc
from pfemx.geometry import create_body
from pfemx.scene import scene_from_dict
from pfemx.scene.schema import SceneError
from pfemx.simulation import PHASES, _Model

# the scene is the bench's, so the test and the benchmark measure the same step
_spec = importlib.util.spec_from_file_location(
    "step_profile", Path(__file__).resolve().parents[1] / "bench" / "step_profile.py")
_bench = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_bench)
scene_dict = _bench.scene_dict


def block(linear: str, m: int = 7, formulation: str = "u-p") -> dict:
    """bench/step_profile.py's jittered J2 block (one step of 0.2 %), without regeneration or output."""
    d = scene_dict(m, steps=1, strain=0.002, linear=linear, jitter=0.15)
    del d["remesh"], d["output"]
    d["title"] = f"fieldsplit_{linear}"
    d["formulation"] = {"type": formulation}
    d["time"] = {"end": 1.0, "dt": 1.0}
    d["solver"] = {"rtol": 1e-10, "atol": 1e-10, "max_it": 25, "linear": linear}
    return d


def one_step(linear: str):
    """Newton for the first step: (result, Δu, p, the last KSP reason, tets)."""
    scene = scene_from_dict(block(linear))
    timers = dict.fromkeys(PHASES + ("thermal", "remesh"), 0.0)
    model = _Model(scene, create_body(MPI.COMM_WORLD, scene.geometry, scene.base_dir), timers)
    try:
        mech = model.mech
        model.begin_step(1.0, 1.0)
        res = model.solver.solve()
        ksp = model.solver.snes.getKSP()
        w = mech.w.x.array
        return res, w[mech.u_map].copy(), w[mech.s_map].copy(), ksp.getConvergedReason(), model.n_cells
    finally:
        model.destroy()


def test_fieldsplit_converges_and_matches_mumps():
    direct, u_ref, p_ref, _, cells = one_step("mumps")
    it, u, p, reason, _ = one_step("fieldsplit")
    assert cells > 1000
    assert direct.converged and direct.iterations >= 2  # a real nonlinear (plastic) step
    assert it.converged, f"fieldsplit Newton failed: SNES reason {it.reason}, KSP reason {reason}"
    assert reason > 0 and it.linear_iterations > 0
    assert it.linear_iterations <= 150 * it.iterations  # 10³ tets: ≈ 40 a Newton iteration
    assert abs(it.iterations - direct.iterations) <= 1
    assert np.linalg.norm(u - u_ref) <= 1e-6 * np.linalg.norm(u_ref)
    assert np.linalg.norm(p - p_ref) <= 1e-6 * np.linalg.norm(p_ref)


def test_solver_options_are_removed_with_the_solver():
    before = set(PETSc.Options().getAll())
    one_step("fieldsplit")
    left = set(PETSc.Options().getAll()) - before
    assert not left, sorted(left)


@pytest.mark.unit
def test_fieldsplit_needs_the_u_p_formulation():
    with pytest.raises(SceneError, match="fieldsplit"):
        scene_from_dict(block("fieldsplit", formulation="u"))
