"""Arc-length control of one step (Crisfield's cylindrical arc length, bordered Newton).

With every load one pattern f scaled by the load factor λ, the step's unknowns are the increment
Δw (Δu and, for a mixed formulation, the scalar field) **and** Δλ, bound by the arc

    R(Δw, λₙ + Δλ) = 0,        ‖Δu‖² = Δs²        (Δu: the displacement part of Δw [mm])

(Crisfield 1981, "A fast incremental/iterative solution procedure that handles snap-through",
Comput. Struct. 13). R is affine in λ (the loads are linear in their values), so
r_λ = ∂R/∂λ = R(Δw, λ + 1) − R(Δw, λ) exactly, one extra residual assembly. Each Newton iteration
solves the tangent K twice with one factorization, K a = −R and K b = −r_λ, and takes
Δw ← Δw + a + δλ b with δλ the root of the quadratic ‖Δu + a_u + δλ b_u‖² = Δs² whose new
increment makes the smaller angle with the current one. The predictor is Δλ₀ = ±Δs/‖b_u‖ along
the tangent, the sign that of b_u·Δu of the previous step (positive on the first), so the path
goes on past a limit point where a load-controlled Newton finds no solution.

Prescribed increments are zero (the scene reader refuses others), so the lifted Dirichlet rows
hold x and r_λ is zero there. The residual is judged as the step solver judges it: ‖R‖ ≤ atol or
≤ rtol · max(‖R‖ of the predictor, the run's force scale).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .._dolfinx import MPI, PETSc

__all__ = ["ArcResult", "arc_length_step"]


@dataclass
class ArcResult:
    """Outcome of one arc-length step: ``dlam`` the load factor's increment, ``ds`` the arc [mm]."""

    converged: bool
    iterations: int
    residuals: np.ndarray
    dlam: float
    ds: float
    why: str = ""


def arc_length_step(solver, set_factor: Callable[[float], None], lam0: float, *, ds: float | None,
                    dlam_first: float, u_dofs: np.ndarray, previous: np.ndarray | None) -> ArcResult:
    """Solve one step on the arc ‖Δu‖ = ``ds`` from the converged state in ``solver.w`` (Δu = 0).

    Args:
        solver: the model's :class:`~pfemx.solver.StepSolver` (its residual, Jacobian, KSP, tolerances).
        set_factor: sets every load to the factor λ [-] (the effects' values at that time).
        lam0: the load factor of the converged state [-].
        ds: the arc length [mm]; None on the first step: then ``ds = dlam_first ‖b_u‖``, the arc of a
            load step ``dlam_first`` along the initial tangent.
        dlam_first: the first step's load-factor increment [-].
        u_dofs: indices of the owned displacement dofs in the local part of ``w``'s vector.
        previous: the previous step's Δu at ``u_dofs`` (the predictor's direction), or None.

    Returns:
        :class:`ArcResult`; on success ``solver.w`` holds the converged increment and the loads are
        at λ₀ + Δλ. On failure ``w`` holds the last iterate (the caller restores it).
    """
    w, A, b_vec, x = solver.w, solver.A, solver.b, solver.x
    comm = w.function_space.mesh.comm
    ksp = solver.snes.getKSP()
    ksp.setOperators(A)

    def dot(p, q):
        return comm.allreduce(float(p[u_dofs] @ q[u_dofs]), op=MPI.SUM)

    def residual(lam: float) -> np.ndarray:
        set_factor(lam)
        solver._residual(None, x, b_vec)
        return b_vec.getArray(readonly=True).copy()

    def tangent_solves(rhs: list[np.ndarray]) -> list[np.ndarray] | None:
        solver._jacobian(None, x, A, A)
        out = []
        for r in rhs:
            f, y = A.createVecRight(), A.createVecLeft()
            f.setArray(r)
            try:
                ksp.solve(f, y)
            except PETSc.Error:
                return None
            if ksp.getConvergedReason() < 0:
                return None
            out.append(y.getArray(readonly=True).copy())
            f.destroy()
            y.destroy()
        return out

    w.x.petsc_vec.copy(x)
    x0 = x.getArray(readonly=True).copy()
    history: list[float] = []

    def fail(why: str, it: int, dlam: float, arc: float) -> ArcResult:
        return ArcResult(False, it, np.array(history), dlam, arc, why)

    # predictor: along the tangent b = K⁻¹ f at the converged state
    R = residual(lam0)
    r_lam = residual(lam0 + 1.0) - R
    solved = tangent_solves([-r_lam])
    if solved is None:
        return fail("linear solve failed", 0, 0.0, ds or 0.0)
    (bt,) = solved
    norm_b = math.sqrt(dot(bt, bt))
    if not (norm_b > 0.0 and math.isfinite(norm_b)):
        return fail("the loads move nothing (zero tangent)", 0, 0.0, ds or 0.0)
    if ds is None:
        ds = abs(dlam_first) * norm_b
    sign = 1.0 if previous is None or comm.allreduce(float(bt[u_dofs] @ previous), op=MPI.SUM) >= 0.0 else -1.0
    dlam = sign * ds / norm_b
    dx = dlam * bt
    r0, it = None, 0
    while True:
        x.setArray(x0 + dx)
        R = residual(lam0 + dlam)
        rnorm = math.sqrt(comm.allreduce(float(R @ R), op=MPI.SUM))
        history.append(rnorm)
        if not math.isfinite(rnorm):
            return fail("residual not finite", it, dlam, ds)
        r0 = rnorm if r0 is None else r0
        if rnorm <= solver._atol or rnorm <= solver._rtol * max(r0 if it else 0.0, solver.force_scale):
            break
        if it >= solver._max_it:
            return fail(f"no convergence in {it} iterations", it, dlam, ds)
        r_lam = residual(lam0 + dlam + 1.0) - R
        solved = tangent_solves([-R, -r_lam])
        set_factor(lam0 + dlam)
        if solved is None:
            return fail("linear solve failed", it, dlam, ds)
        a, bt = solved
        v = dx + a
        c1, c2, c3 = dot(bt, bt), 2.0 * dot(bt, v), dot(v, v) - ds * ds
        disc = c2 * c2 - 4.0 * c1 * c3
        if not (c1 > 0.0 and disc >= 0.0):
            return fail("the arc misses the equilibrium path (complex roots)", it, dlam, ds)
        roots = ((-c2 + math.sqrt(disc)) / (2.0 * c1), (-c2 - math.sqrt(disc)) / (2.0 * c1))
        # the root whose new increment turns least from the current one
        dl = max(roots, key=lambda d: dot(v + d * bt, dx))
        dx = v + dl * bt
        dlam += dl
        it += 1
    x.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
    x.copy(w.x.petsc_vec)
    w.x.scatter_forward()
    return ArcResult(True, it, np.array(history), dlam, ds)
