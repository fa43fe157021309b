"""solver.linear = "fieldsplit" (FGMRES + Schur field split, GAMG): converges on a J2 u–p step and
gives MUMPS's displacement; refused for formulations other than u–p.

The step is that of bench/step_profile.py on a coarse block: the top face of a quarter cube pushed
down by 0.2 % (yield strain 0.15 %), so the whole block flows plastically in this one step.
"""

import numpy as np
import pytest

from pfemx._dolfinx import MPI, PETSc
from pfemx.geometry import create_body
from pfemx.scene import scene_from_dict
from pfemx.scene.schema import SceneError
from pfemx.simulation import PHASES, _Model


def block(linear: str, m: int = 7, formulation: str = "u-p") -> dict:
    a, k = 0.15 / m, [f"{c * m:.6g}" for c in (1.31, 0.87, 1.13)]

    def jit(c, p):  # interior jitter (planar boundary) as in the bench: no co-spherical lattice
        return f"{c} + {a:.6g}*sin(pi*{c})*sin({k[0]}*x + {k[1]}*y + {k[2]}*z + {p})"

    return {
        "title": f"fieldsplit_{linear}",
        "geometry": {"type": "box", "lower": [0, 0, 0], "upper": [1, 1, 1], "divisions": [m, m, m],
                     "transform": [jit("x", 0.3), jit("y", 1.7), jit("z", 2.9)]},
        "regions": {"x0": {"plane": {"axis": "x", "value": 0.0}}, "y0": {"plane": {"axis": "y", "value": 0.0}},
                    "z0": {"plane": {"axis": "z", "value": 0.0}}, "z1": {"plane": {"axis": "z", "value": 1.0}}},
        "material": {"law": "neo_hookean", "E": 2.0e5, "nu": 0.3},
        "plasticity": {"hardening": "linear", "sigma_y": 300.0, "H": 1000.0},
        "formulation": {"type": formulation},
        "bc": [{"region": r, "type": "symmetry"} for r in ("x0", "y0", "z0")]
        + [{"region": "z1", "type": "displacement", "uz": "-0.002*t"}],
        "time": {"end": 1.0, "dt": 1.0},
        "solver": {"rtol": 1e-10, "atol": 1e-10, "max_it": 25, "linear": linear},
    }


def one_step(linear: str):
    """Newton for the first step: (result, Δu, p, the last KSP reason, tets)."""
    scene = scene_from_dict(block(linear))
    timers = dict.fromkeys(PHASES + ("thermal", "remesh"), 0.0)
    model = _Model(scene, create_body(MPI.COMM_WORLD, scene.geometry, scene.base_dir), timers)
    try:
        mech = model.mech
        mech.update_bcs(1.0, 1.0)
        model.plastic.dt = 1.0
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


def test_fieldsplit_needs_the_u_p_formulation():
    with pytest.raises(SceneError, match="fieldsplit"):
        scene_from_dict(block("fieldsplit", formulation="u"))
