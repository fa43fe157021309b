"""Scene solver keys reach PETSc's SNES (pfemx.solver.snes.petsc_options)."""

import numpy as np
import pytest
import ufl

from pfemx._dolfinx import MPI, fem, mesh
from pfemx.scene.schema import Solver
from pfemx.solver import StepSolver

# tier (tests/conftest.py): builds a DOLFINx problem and its SNES
pytestmark = pytest.mark.integration


def _solver(options: Solver, prefix: str) -> StepSolver:
    m = mesh.create_unit_square(MPI.COMM_WORLD, 4, 4)
    V = fem.functionspace(m, ("Lagrange", 1))
    u, v = fem.Function(V), ufl.TestFunction(V)
    F = (ufl.inner(ufl.grad(u), ufl.grad(v)) + u**3 * v - v) * ufl.dx
    return StepSolver(F, ufl.derivative(F, u), u, [], options, prefix=prefix, timers={})


@pytest.mark.parametrize(("linesearch", "order", "expected"), [("bt", 1, 1), ("bt", 2, 2), ("bt", None, 3),
                                                               ("cp", 1, 1)])
def test_linesearch_order_reaches_the_snes(linesearch, order, expected):
    """``solver.linesearch_order`` sets PETSc's polynomial order of the backtracking (1: halving,
    no fit); without it PETSc's default (cubic) stays."""
    s = _solver(Solver(linesearch=linesearch, linesearch_order=order), f"ls_{linesearch}_{order}_")
    ls = s.snes.getLineSearch()
    assert (ls.getType(), ls.getOrder()) == (linesearch, expected)
    s.destroy()


def _nonlinear(options: Solver, prefix: str):
    """−div((1 + u²) ∇u) = 40 on the unit square, u = 0 on the boundary: Newton from 0 takes 6–8
    iterations and contracts fast only near the end."""
    m = mesh.create_unit_square(MPI.COMM_WORLD, 24, 24)
    V = fem.functionspace(m, ("Lagrange", 1))
    u, v = fem.Function(V), ufl.TestFunction(V)
    m.topology.create_connectivity(1, 2)
    dofs = fem.locate_dofs_topological(V, 1, mesh.exterior_facet_indices(m.topology))
    bc = fem.dirichletbc(np.float64(0.0), dofs, V)
    F = (ufl.inner((1 + u**2) * ufl.grad(u), ufl.grad(v)) - 40.0 * v) * ufl.dx
    s = StepSolver(F, ufl.derivative(F, u), u, [bc], options, prefix=prefix, timers={})
    return s, u


def test_a_kept_factorization_gives_the_newton_iterates_of_fresh_ones():
    """``solver.reuse_factorization``: where the residual contracted, the Jacobian is solved by
    GMRES on the last LU instead of a new one; the iterates are Newton's to the linear tolerance,
    so the solve takes the same iterations to the same answer with fewer factorizations."""
    plain, u0 = _nonlinear(Solver(rtol=1e-10, atol=1e-12), "lu_plain_")
    r0 = plain.solve()
    kept, u1 = _nonlinear(Solver(rtol=1e-10, atol=1e-12, reuse_factorization=0.9), "lu_kept_")
    r1 = kept.solve()
    assert r0.converged and r1.converged and r0.iterations >= 5
    assert r1.iterations == r0.iterations
    assert kept.reuses >= 2 and kept.factorizations + kept.reuses == r1.iterations and kept.refactored == 0
    assert plain.reuses == 0 and plain.factorizations == 0  # the default keeps PETSc's own path
    err = MPI.COMM_WORLD.allreduce(float(abs(u1.x.array - u0.x.array).max()), op=MPI.MAX)
    assert err < 1e-9 * MPI.COMM_WORLD.allreduce(float(abs(u0.x.array).max()), op=MPI.MAX)
    for s in (plain, kept):
        s.destroy()


def test_a_kept_factorization_that_gmres_cannot_use_is_replaced():
    """GMRES on the kept LU that misses its tolerance (here: one iteration to 1e-14) is replaced
    by a new factorization of the Jacobian: the solve is plain Newton's, iteration by iteration."""
    plain, u0 = _nonlinear(Solver(rtol=1e-10, atol=1e-12), "lu_plain2_")
    r0 = plain.solve()
    kept, u1 = _nonlinear(Solver(rtol=1e-10, atol=1e-12, reuse_factorization=0.9,
                                 petsc={"ksp_max_it": 1, "ksp_rtol": 1e-14}), "lu_refactor_")
    r1 = kept.solve()
    assert r1.converged and r1.iterations == r0.iterations
    assert kept.refactored == kept.reuses >= 2
    assert abs(r1.residuals[-1] / r0.residuals[-1] - 1) < 1e-3
    assert np.allclose(u1.x.array, u0.x.array, rtol=0, atol=1e-12)
    for s in (plain, kept):
        s.destroy()


def test_a_single_precision_lu_gives_the_newton_iterates_of_the_double_one():
    """``solver.lu_precision = "single"``: MUMPS factors in single precision and GMRES on that LU
    solves in double to 10⁻¹⁰: the same iterations and answer as the double LU. The single LU
    alone is not the solution (about 10⁻⁷ of it): GMRES takes two iterations or more per
    Newton iteration where on a double LU it takes one."""
    plain, u0 = _nonlinear(Solver(rtol=1e-10, atol=1e-12), "lu_double_")
    r0 = plain.solve()
    single, u1 = _nonlinear(Solver(rtol=1e-10, atol=1e-12, lu_precision="single"), "lu_single_")
    r1 = single.solve()
    assert r0.converged and r1.converged and r0.iterations >= 5
    assert r1.iterations == r0.iterations
    assert r1.linear_iterations >= 2 * r1.iterations
    assert single.factorizations == r1.iterations and single.in_double == 0 and single.reuses == 0
    err = MPI.COMM_WORLD.allreduce(float(abs(u1.x.array - u0.x.array).max()), op=MPI.MAX)
    assert err < 1e-9 * MPI.COMM_WORLD.allreduce(float(abs(u0.x.array).max()), op=MPI.MAX)
    for s in (plain, single):
        s.destroy()


def test_a_single_precision_lu_that_gmres_cannot_use_is_replaced_by_a_double_one():
    """GMRES on the single LU that misses its tolerance (here: one iteration to 1e-14) is replaced
    by a solve on a double factorization: plain Newton, iteration by iteration. With kept
    factorizations as well (GMRES to 10⁻⁵, two iterations: enough on a new single LU, not on a
    kept one), a kept LU that fails is replaced by a new single one, refined in double."""
    plain, u0 = _nonlinear(Solver(rtol=1e-10, atol=1e-12), "lu_double2_")
    r0 = plain.solve()
    strict = {"ksp_max_it": 1, "ksp_rtol": 1e-14}
    single, u1 = _nonlinear(Solver(rtol=1e-10, atol=1e-12, lu_precision="single", petsc=strict), "lu_single2_")
    r1 = single.solve()
    assert r1.converged and r1.iterations == r0.iterations
    assert single.in_double == single.factorizations == r1.iterations
    assert np.allclose(u1.x.array, u0.x.array, rtol=0, atol=1e-12)
    both, u2 = _nonlinear(Solver(rtol=1e-10, atol=1e-12, lu_precision="single", reuse_factorization=0.9,
                                 petsc={"ksp_max_it": 2}), "lu_single3_")
    r2 = both.solve()
    assert r2.converged and r2.iterations == r0.iterations
    assert both.reuses >= both.refactored >= 1 and both.in_double == 0
    assert both.factorizations + both.reuses == r2.iterations
    assert np.allclose(u2.x.array, u0.x.array, rtol=0, atol=1e-9)
    for s in (plain, single, both):
        s.destroy()


def test_summary_counts_the_kept_factorizations():
    """``summary.json``'s ``lu_factorizations``: every Jacobian of a run without cutbacks is either
    factored or kept (one per Newton iteration); absent without the key."""
    from pathlib import Path

    import pfemx

    cook = Path(__file__).resolve().parents[1] / "demos" / "cook_membrane" / "cook.toml"
    base = pfemx.load_scene(cook).replace(**{
        "formulation.kinematics": "finite", "material.law": "neo_hookean", "formulation.type": "u-phi",
        "geometry.divisions": [8, 8, 1]})
    kept = pfemx.run(base.replace(**{"solver.reuse_factorization": 0.9}), out=None, progress=False).summary
    plain = pfemx.run(base, out=None, progress=False).summary
    lu = kept["lu_factorizations"]
    assert kept["cutbacks"] == 0 and lu["kept"] > 0 and lu["kept_then_factored"] == 0
    assert lu["factored"] + lu["kept"] == kept["newton_iterations"] == plain["newton_iterations"]
    assert plain["lu_factorizations"] is None
    single = pfemx.run(base.replace(**{"solver.lu_precision": "single"}), out=None, progress=False).summary
    lu = single["lu_factorizations"]
    assert lu["factored"] == single["newton_iterations"] == plain["newton_iterations"]
    assert lu["kept"] == lu["in_double"] == 0


def _rootless(options: Solver, prefix: str):
    """(u² + 1) v dx = 0 from u = 0.7: no root; backtracking Newton creeps towards the minimum of
    ‖R‖ at u = 0, where the Jacobian 2u M vanishes, and ‖R‖ levels off at 0.67 of its start."""
    m = mesh.create_unit_square(MPI.COMM_WORLD, 4, 4)
    V = fem.functionspace(m, ("Lagrange", 1))
    u, v = fem.Function(V), ufl.TestFunction(V)
    u.x.array[:] = 0.7
    F = (u**2 + 1) * v * ufl.dx
    return StepSolver(F, ufl.derivative(F, u), u, [], options, prefix=prefix, timers={})


def test_a_stalled_solve_is_given_up_after_the_stall_iterations():
    """``solver.stall_iterations`` m: a solve whose ‖R‖ fell by less than ``stall_reduction`` (½)
    over the last m iterations stops there (a cutback, as it would be after ``max_it``), with a
    message that says so; without the key the same solve goes on until the line search has used
    its residual evaluations."""
    plain = _rootless(Solver(max_it=40, linesearch="bt", linesearch_order=1), "stall_off_")
    r0 = plain.solve()
    assert not r0.converged and r0.iterations > 12 and "stalled" not in r0.failure()
    stalling = _rootless(Solver(max_it=40, linesearch="bt", linesearch_order=1, stall_iterations=6), "stall_on_")
    r1 = stalling.solve()
    R = r1.residuals
    assert not r1.converged and r1.iterations == 6 and len(R) == 7
    assert R[6] > 0.5 * R[0] and r1.failure() == "stalled: |R| fell by less than 2x over the last 6 of 6 iterations"
    assert np.allclose(R, r0.residuals[:7], rtol=1e-12)  # the same iterates up to the stop
    for s in (plain, stalling):
        s.destroy()


def test_the_stall_test_leaves_a_converging_solve_alone():
    """Newton on −div((1 + u²)∇u) = 40 first raises ‖R‖ (3.2×), then converges in 6 iterations: a
    stall test over 3 iterations lets it finish, to the same iterates; over 2 it gives up at the
    second iterate (‖R₂‖ = 0.83 ‖R₀‖), which is why the test is meant for m of about 10."""
    plain, u0 = _nonlinear(Solver(rtol=1e-10, atol=1e-12), "stall_plain_")
    r0 = plain.solve()
    watched, u1 = _nonlinear(Solver(rtol=1e-10, atol=1e-12, stall_iterations=3), "stall_watched_")
    r1 = watched.solve()
    assert r0.converged and r1.converged and r1.iterations == r0.iterations >= 5
    assert np.array_equal(u1.x.array, u0.x.array)
    eager, _ = _nonlinear(Solver(rtol=1e-10, atol=1e-12, stall_iterations=2), "stall_eager_")
    r2 = eager.solve()
    assert not r2.converged and r2.iterations == 2 and r2.residuals[2] > 0.5 * r2.residuals[0]
    for s in (plain, watched, eager):
        s.destroy()


def test_a_failed_solve_names_the_largest_particle_move_and_where_it_is():
    """A failed solve's message gives the last Newton update's largest particle move [mm], the
    particle's position and how many updates ``max_step`` cut. (u + |u|²u − g)·v dx = 0 from u = 0:
    the tangent there is the mass matrix, so the first update is g itself, 1 mm along x at the one
    node where g is set; one iteration allowed, the solve fails after it."""
    m = mesh.create_unit_cube(MPI.COMM_WORLD, 2, 2, 2)
    V = fem.functionspace(m, ("Lagrange", 1, (3,)))
    u, v, g = fem.Function(V), ufl.TestFunction(V), fem.Function(V)
    X = V.tabulate_dof_coordinates()
    n_owned = V.dofmap.index_map.size_local
    target = np.array([1.0, 0.5, 0.5])
    hit = np.flatnonzero(np.linalg.norm(X - target, axis=1) < 1e-12)
    g.x.array[3 * hit] = 1.0  # owned or ghost copy of the node: the same value
    F = ufl.inner(u + ufl.inner(u, u) * u - g, v) * ufl.dx
    dofs = np.arange(3 * (n_owned + V.dofmap.index_map.num_ghosts), dtype=np.int32)
    for max_step, cut in ((None, ""), (0.25, ", cut to max_step in 1 of 1 updates")):
        s = StepSolver(F, ufl.derivative(F, u), u, [], Solver(max_it=1, max_step=max_step),
                       prefix=f"move_{max_step}_", timers={}, step_dofs=dofs, step_points=X)
        u.x.array[:] = 0.0
        r = s.solve()
        assert not r.converged and r.iterations == 1
        assert r.failure() == ("SNES DIVERGED_MAX_IT after 1 iterations; largest particle move of the last "
                               f"Newton update 1 mm at (1, 0.5, 0.5) mm{cut}")
        moved = np.linalg.norm(u.x.array.reshape(-1, 3), axis=1)
        assert moved.max() == pytest.approx(1.0 if max_step is None else 0.25, rel=1e-12)
        s.destroy()
    ok = StepSolver(F, ufl.derivative(F, u), u, [], Solver(max_it=20), prefix="move_ok_", timers={},
                    step_dofs=dofs, step_points=X)
    u.x.array[:] = 0.0
    r = ok.solve()
    assert r.converged and r.failure() is None and r.largest_move == ""
    ok.destroy()
