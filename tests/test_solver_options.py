"""Scene solver keys reach PETSc's SNES (pfemx.solver.snes.petsc_options)."""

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
