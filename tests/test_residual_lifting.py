"""The Newton residual skips the Dirichlet lifting when it adds exact zeros (pfemx.solver.snes):
bit for bit the residual of :func:`dolfinx.fem.petsc.assemble_residual`, whether the iterate
meets the conditions (lifting skipped) or not (lifting applied), serial; the cut on 2 ranks is
covered by tests/test_mpi.py."""

import numpy as np
import pytest
import ufl

from pfemx._dolfinx import MPI, fem, mesh, petsc
from pfemx.scene.schema import Solver
from pfemx.solver import StepSolver

# tier (tests/conftest.py): assembles forms with DOLFINx
pytestmark = pytest.mark.integration


def _problem():
    """A nonlinear P1 problem −Δu + u³ = 1 on a square with u = 1 + x y on the boundary."""
    m = mesh.create_unit_square(MPI.COMM_WORLD, 6, 5)
    V = fem.functionspace(m, ("Lagrange", 1))
    u, v = fem.Function(V), ufl.TestFunction(V)
    F = (ufl.inner(ufl.grad(u), ufl.grad(v)) + u**3 * v - v) * ufl.dx
    J = ufl.derivative(F, u)
    g = fem.Function(V)
    g.interpolate(lambda x: 1.0 + x[0] * x[1])
    m.topology.create_connectivity(1, 2)
    dofs = fem.locate_dofs_topological(V, 1, mesh.exterior_facet_indices(m.topology))
    return u, F, J, [fem.dirichletbc(g, dofs)], g, dofs


def _residuals(x_values):
    u, F, J, bcs, _g, _dofs = _problem()
    solver = StepSolver(F, J, u, bcs, Solver(), prefix="lifting_test_", timers={})
    x = solver.x
    x.array[:] = x_values(u.function_space, len(x.array))
    mine, ref = x.duplicate(), x.duplicate()
    solver._residual(solver.snes, x, mine)
    used = solver._lifting_vanishes(x)
    petsc.assemble_residual(solver.snes, x, ref, u, solver.F, solver.J, bcs)
    out = mine.array.copy(), ref.array.copy(), used
    solver.destroy()
    return out


def test_residual_without_lifting_when_the_iterate_meets_the_conditions():
    def meets(V, n):
        # random interior values, the boundary exactly at g
        rng = np.random.default_rng(1)
        x = rng.uniform(0.5, 1.5, n)
        g = fem.Function(V)
        g.interpolate(lambda p: 1.0 + p[0] * p[1])
        _u, _F, _J, _bcs, _g, dofs = _problem()
        x[dofs[dofs < n]] = g.x.array[dofs[dofs < n]]
        return x

    mine, ref, skipped = _residuals(meets)
    assert skipped
    assert np.abs(ref).max() > 0.1  # not a vacuous comparison
    np.testing.assert_array_equal(mine, ref)


def test_residual_with_lifting_when_the_iterate_misses_the_conditions():
    def misses(V, n):
        return np.random.default_rng(2).uniform(0.5, 1.5, n)

    mine, ref, skipped = _residuals(misses)
    assert not skipped
    np.testing.assert_array_equal(mine, ref)
