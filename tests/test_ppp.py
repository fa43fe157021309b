"""The PPP term (seed eq. 10/17) as assembled equals Σₑ ∫ₑ (p − p̄ₑ)² computed by hand.

For a linear p on a tetrahedron, ∫ₑ p² = |e|/20 (Σᵢ pᵢ² + (Σᵢ pᵢ)²) and p̄ₑ is the mean of the
vertex values, so the exact projection error needs no quadrature at all.
"""

import numpy as np
import pytest
import ufl

from pfemx._dolfinx import MPI, fem, mesh
from pfemx.forms.ppp import projection_term

# tier (tests/conftest.py): every test here runs a scene or assembles forms
pytestmark = pytest.mark.integration


def test_projection_term_matches_closed_form():
    m = mesh.create_box(MPI.COMM_SELF, [[0, 0, 0], [1, 2, 1]], [3, 2, 2], mesh.CellType.tetrahedron)
    m.geometry.x[:, 0] += 0.1 * np.sin(3 * m.geometry.x[:, 1])  # distort: not a structured grid
    V = fem.functionspace(m, ("Lagrange", 1))
    p = fem.Function(V)
    p.interpolate(lambda x: x[0] ** 2 + 3 * x[1] * x[2] - x[2])
    dx1 = ufl.Measure("dx", domain=m, metadata={"quadrature_degree": 1})
    dx2 = ufl.Measure("dx", domain=m, metadata={"quadrature_degree": 2})
    value = fem.assemble_scalar(fem.form(projection_term(p, p, dx1, dx2)))

    x = m.geometry.x[m.geometry.dofmaps[0]]  # (cells, 4, 3)
    vol = np.abs(np.linalg.det(x[:, 1:] - x[:, :1])) / 6
    # vertex values of p in the geometry ordering
    g2v = np.empty(len(m.geometry.x), dtype=np.int32)
    g2v[m.geometry.dofmaps[0].ravel()] = V.dofmap.list.ravel()
    pv = p.x.array[g2v][m.geometry.dofmaps[0]]
    exact = np.sum(vol / 20 * (np.sum(pv**2, 1) + np.sum(pv, 1) ** 2) - vol * np.mean(pv, 1) ** 2)
    assert value == pytest.approx(exact, rel=1e-12)
    assert value > 0


def test_projection_term_vanishes_on_constants():
    m = mesh.create_box(MPI.COMM_SELF, [[0, 0, 0], [1, 1, 1]], [2, 2, 2], mesh.CellType.tetrahedron)
    c = fem.Constant(m, 3.7)
    dx1 = ufl.Measure("dx", domain=m, metadata={"quadrature_degree": 1})
    dx2 = ufl.Measure("dx", domain=m, metadata={"quadrature_degree": 2})
    assert abs(fem.assemble_scalar(fem.form(projection_term(c, c, dx1, dx2)))) < 1e-12
