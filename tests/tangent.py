"""The tangent check shared by the J2 tests: the assembled Jacobian of the mechanical residual
against central differences of it, at a plastic state."""

from types import SimpleNamespace

import numpy as np
import ufl

from pfemx._dolfinx import MPI, fem, petsc
from pfemx.effects import Mechanics
from pfemx.geometry import create_body


def plastic_state(scene, effect, rng, dt: float = 1e-3):
    """(mechanics, plasticity effect ``effect``) of ``scene`` on one process, built alone (no model),
    with a pre-strained history ēᵖ ~ U(0.05, 0.3) drawn from ``rng``."""
    registry = {}
    mech = Mechanics(scene, create_body(MPI.COMM_SELF, scene.geometry), registry)
    plast = effect(mech, SimpleNamespace(registry=registry))
    plast.dt = dt
    plast.f["ep_n"].x.array[:] = rng.uniform(0.05, 0.3, plast.f["ep_n"].x.array.size)
    return mech, plast


def assert_tangent_matches_fd(mech, plast, w0: np.ndarray, scale: np.ndarray, rng, *, h: float = 1e-6,
                              rtol: float = 1e-6, min_plastic: int = 10) -> None:
    """J·δw equals (R(w₀ + h δw) − R(w₀ − h δw))/2h to ``rtol`` for a random δw scaled by ``scale``,
    with the return map (``plast.update``) refreshed at every evaluation; at least ``min_plastic``
    cells yield at w₀."""
    F = mech.residual()
    Ff, Jf = fem.form(F), fem.form(ufl.derivative(F, mech.w))

    def residual(w):
        mech.w.x.array[:] = w
        plast.update()
        return petsc.assemble_vector(Ff).getArray().copy()

    residual(w0)
    assert plast.f["plastic"].x.array.sum() >= min_plastic  # most cells yield
    A = petsc.assemble_matrix(Jf)
    A.assemble()
    dw = scale * rng.standard_normal(w0.size)
    x, y = A.createVecs()
    x.setArray(dw)
    A.mult(x, y)
    fd = (residual(w0 + h * dw) - residual(w0 - h * dw)) / (2 * h)
    assert np.linalg.norm(fd - y.getArray()) <= rtol * np.linalg.norm(fd)


def tool_operators(mech, tools):
    """The residual and tangent of the tool terms alone (``tools``: the model's Tools effect), as
    ``(set_iterate, R, J)``: ``set_iterate(du)`` puts the iterate Δu = du (at the Vu dofs) and
    refreshes the tool kernel there; ``R(du)`` the assembled residual at it; ``J(delta)`` the
    assembled tangent at the current iterate times ``delta`` (a W-sized array; the owned rows)."""
    from pfemx._dolfinx import PETSc

    residual = fem.form(tools.residual())
    jacobian = fem.form(ufl.derivative(tools.residual(), mech.w))

    def set_iterate(du):
        mech.w.x.array[mech.u_map] = du
        mech.w.x.scatter_forward()
        tools.refresh()

    def R(du):
        set_iterate(du)
        b = petsc.assemble_vector(residual)
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        out = b.getArray().copy()
        b.destroy()
        return out

    def J(delta):
        A = petsc.assemble_matrix(jacobian)
        A.assemble()
        x, y = A.createVecRight(), A.createVecLeft()
        x.array[:] = delta[: x.getLocalSize()]
        A.mult(x, y)
        out = y.getArray().copy()
        for o in (A, x, y):
            o.destroy()
        return out

    return set_iterate, R, J
