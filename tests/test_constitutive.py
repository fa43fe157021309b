"""The constitutive object: each elastic law's stresses are the derivatives of its one stored
energy ψ (``ufl.diff`` at random states), and the material hands the forms the deviator and the
volumetric stress that the declared effects make of it."""

import numpy as np
import pytest
import ufl

from pfemx._dolfinx import MPI, PETSc, fem, mesh
from pfemx.forms.elastic import LAWS, LinearElastic, NeoHookean

pytestmark = pytest.mark.unit

MU, KAPPA = 80.0e3, 160.0e3  # MPa


def _eval(msh, expr) -> np.ndarray:
    """Value of a constant UFL expression on the one cell of ``msh``."""
    e = fem.Expression(expr, np.zeros((1, 3)))
    return e.eval(msh, np.array([0], dtype=np.int32)).reshape(ufl.as_ufl(expr).ufl_shape)


@pytest.fixture(scope="module")
def cell():
    return mesh.create_box(MPI.COMM_SELF, [[0, 0, 0], [1, 1, 1]], [1, 1, 1], mesh.CellType.tetrahedron)


def _constants(msh):
    return fem.Constant(msh, PETSc.ScalarType(MU)), fem.Constant(msh, PETSc.ScalarType(KAPPA))


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_neo_hookean_stresses_are_the_derivatives_of_its_energy(cell, seed):
    rng = np.random.default_rng(seed)
    F = np.eye(3) + 0.3 * rng.standard_normal((3, 3))
    J = np.linalg.det(F)
    assert J > 0
    b_bar = J ** (-2 / 3) * F @ F.T  # an isochoric left Cauchy–Green tensor, det = 1
    law = NeoHookean(*_constants(cell))
    B = ufl.variable(ufl.as_matrix(b_bar.tolist()))
    Jv = ufl.variable(ufl.as_ufl(float(J)))
    dev = lambda A: A - ufl.tr(A) / 3 * ufl.Identity(3)
    # τ_dev = dev(2 b̄ ∂W/∂b̄) and τ_vol = J ∂U/∂J
    np.testing.assert_allclose(_eval(cell, law.tau_dev(B)), _eval(cell, dev(2 * B * ufl.diff(law.W(B), B))),
                               rtol=1e-12, atol=1e-9)
    assert _eval(cell, law.tau_vol(Jv)) == pytest.approx(_eval(cell, Jv * ufl.diff(law.U(Jv), Jv)), rel=1e-12)
    assert _eval(cell, law.dU(Jv)) == pytest.approx(_eval(cell, ufl.diff(law.U(Jv), Jv)), rel=1e-12)


@pytest.mark.parametrize("seed", [1, 2])
def test_hooke_stress_is_the_derivative_of_its_energy(cell, seed):
    eps = 1e-3 * np.random.default_rng(seed).standard_normal((3, 3))
    eps = 0.5 * (eps + eps.T)
    law = LinearElastic(*_constants(cell))
    E = ufl.variable(ufl.as_matrix(eps.tolist()))
    psi = law.energy_dev(E) + law.energy_vol(ufl.tr(E))
    np.testing.assert_allclose(_eval(cell, law.sigma(E)), _eval(cell, ufl.diff(psi, E)), rtol=1e-12, atol=1e-9)


def test_the_material_law_key_selects_the_law_and_its_small_strain_limit(cell):
    from types import SimpleNamespace

    from pfemx.constitutive import Constitutive

    def scene(law, kinematics):
        return SimpleNamespace(material=SimpleNamespace(law=law, mu=MU, kappa=KAPPA),
                               formulation=SimpleNamespace(kinematics=kinematics))

    assert set(LAWS) == {"neo_hookean", "linear_elastic"}
    assert isinstance(Constitutive(scene("neo_hookean", "finite"), cell).law, NeoHookean)
    assert isinstance(Constitutive(scene("neo_hookean", "linear"), cell).law, LinearElastic)
    m = Constitutive(scene("neo_hookean", "finite"), cell)
    J = ufl.as_ufl(1.1)
    assert _eval(cell, m.tau_vol(J)) == pytest.approx(KAPPA / 2 * (1.1**2 - 1))
    m.add_pressure(ufl.as_ufl(5.0))  # the thermal pressure 3ακ(θ − θ_ref) [MPa]
    assert _eval(cell, m.tau_vol(J)) == pytest.approx(KAPPA / 2 * (1.1**2 - 1) - 5.0)
    assert m.elastic
    m.use_deviator(lambda b: 2 * m.mu * b)  # a stand-in for the J2 return map's deviator
    assert not m.elastic
    np.testing.assert_allclose(_eval(cell, m.tau_dev(ufl.Identity(3))), 2 * MU * np.eye(3))


@pytest.mark.parametrize("a", [0.0, 250.0, -400.0])
def test_mixed_volume_ratio_inverts_the_volumetric_stress(cell, a):
    """J_p of a pressure p: τ_vol(J_p)/J_p = p with τ_vol = J U'(J) − a (a: the thermal pressure)."""
    from types import SimpleNamespace

    from pfemx.constitutive import Constitutive

    s = SimpleNamespace(material=SimpleNamespace(law="neo_hookean", mu=MU, kappa=KAPPA),
                        formulation=SimpleNamespace(kinematics="finite"))
    m = Constitutive(s, cell)
    if a:
        m.add_pressure(ufl.as_ufl(a))
    for p in (-3000.0, 0.0, 1e-3, 5000.0):
        Jp = float(_eval(cell, m.volume_ratio(ufl.as_ufl(p))))
        assert Jp > 0
        J = Jp * m.kappa / KAPPA  # J_p, kept a UFL expression of the mesh (J = 1 would fold to a number)
        assert float(_eval(cell, m.tau_vol(J))) / Jp == pytest.approx(p, abs=1e-9 * KAPPA)
    if not a:  # p = 0 is the undeformed volume
        assert float(_eval(cell, m.volume_ratio(ufl.as_ufl(0.0)))) == 1.0
