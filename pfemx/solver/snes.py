"""PETSc SNES (Newton with line search) on one DOLFINx form pair, with timed callbacks.

The residual and Jacobian callbacks are DOLFINx's own (``dolfinx.fem.petsc``); wrapping
them splits a step's wall time into assembly and linear solve for ``history.csv``.
A residual evaluated on an inverted element (det f ≤ 0) or holding NaN is set to NaN so
SNES reports divergence and the step is cut back rather than accepted.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .._dolfinx import MPI, PETSc, fem, petsc
from ..scene.schema import Solver

__all__ = ["NewtonResult", "StepSolver", "petsc_options", "reason_name"]

_MAX = MPI.MAX


def reason_name(reason: int) -> str:
    """PETSc's name of a SNES converged/diverged reason, e.g. ``DIVERGED_FNORM_NAN``."""
    for k, v in vars(PETSc.SNES.ConvergedReason).items():
        if not k.startswith("_") and v == reason and k != "ITERATING":
            return k
    return str(reason)

_LINEAR = {
    "mumps": {"ksp_type": "preonly", "pc_type": "lu", "pc_factor_mat_solver_type": "mumps"},
    "gamg": {"ksp_type": "gmres", "ksp_rtol": 1e-10, "pc_type": "gamg", "ksp_max_it": 1000},
    "custom": {},
}


def petsc_options(s: Solver) -> dict:
    """The SNES/KSP options a :class:`~pfemx.scene.schema.Solver` section stands for."""
    opts = {"snes_type": "newtonls", "snes_linesearch_type": s.linesearch, "snes_rtol": s.rtol,
            "snes_atol": s.atol, "snes_stol": s.stol, "snes_max_it": s.max_it,
            "snes_max_funcs": 10 * s.max_it + 50}
    opts.update(_LINEAR[s.linear])
    opts.update(s.petsc)
    return opts


@dataclass
class NewtonResult:
    """Outcome of one SNES solve: ``residuals`` holds ‖R‖ per Newton iterate (0 first)."""

    converged: bool
    reason: int
    iterations: int
    residuals: np.ndarray
    linear_iterations: int


class StepSolver:
    """SNES for ``F(w) = 0`` with Jacobian ``J``; ``admissible(w)`` vetoes a state (e.g. inverted cells)."""

    def __init__(self, F, J, w: fem.Function, bcs, options: Solver, *, prefix: str,
                 timers: dict[str, float], admissible: Callable[[], bool] | None = None,
                 hooks: tuple[Callable[[], None], ...] = (), step_dofs: np.ndarray | None = None):
        self.w, self.bcs, self.timers, self.admissible = w, bcs, timers, admissible
        self.hooks = hooks  # run on the new iterate before any assembly (e.g. the return map)
        self.F, self.J = fem.form(F), fem.form(J)
        self.A = petsc.create_matrix(self.J)
        self.b = petsc.create_vector(w.function_space)
        self.x = petsc.create_vector(w.function_space)
        snes = PETSc.SNES().create(w.function_space.mesh.comm)
        snes.setFunction(self._residual, self.b)
        snes.setJacobian(self._jacobian, self.A)
        snes.setOptionsPrefix(prefix)
        opts = PETSc.Options()
        opts.prefixPush(prefix)
        self._keys = petsc_options(options)
        for k, v in self._keys.items():
            opts[k] = v
        opts.prefixPop()
        snes.setFromOptions()
        snes.getKSP().setFromOptions()
        opts.prefixPush(prefix)
        for k in self._keys:
            del opts[k]
        opts.prefixPop()
        self._max_it = int(self._keys["snes_max_it"])
        self._rtol, self._atol, self._stol = options.rtol, options.atol, options.stol
        self.force_scale = 0.0  # largest converged force norm (reactions + loads) so far [N], set by the driver
        self._r0 = 0.0
        snes.setConvergenceTest(self._converged)
        self.max_step = options.max_step
        if self.max_step is not None and step_dofs is not None:
            # displacement dofs (x, y, z) per owned node, as indices into the local PETSc array
            n_owned = w.function_space.dofmap.index_map.size_local * w.function_space.dofmap.index_map_bs
            triples = np.asarray(step_dofs).reshape(-1, 3)
            self._step_dofs = triples[np.all(triples < n_owned, axis=1)]
            snes.setLineSearchPreCheck(self._limit_step)
        self.snes = snes

    def _limit_step(self, x, y):
        """Scale the Newton update so that no particle moves more than ``max_step`` [mm].

        Why: with penalty contact and softening plastic zones one Newton update can throw a
        particle that is not yet in contact (no contact stiffness in the exact tangent) deep into
        a tool, and the next update throws it back: Newton cycles. A bounded update lets the
        particle reach the tool within a few iterates, where the tangent knows about it; once
        the updates are small (near convergence) the limit is inactive and Newton is quadratic.
        """
        d = y.getArray(readonly=True)[self._step_dofs]
        local = float(np.sqrt((d * d).sum(axis=1)).max()) if len(d) else 0.0
        m = y.getComm().tompi4py().allreduce(local, op=_MAX)
        if m > self.max_step:
            y.scale(self.max_step / m)

    def _converged(self, snes, it, norms):
        """‖R‖ ≤ atol, or ‖R‖ ≤ rtol · max(‖R₀‖ of this step, force scale of the run).

        Measuring the relative tolerance against the run's force scale (like Abaqus'
        time-averaged force) rather than this step's first residual keeps a good predictor
        (tiny ‖R₀‖) from demanding convergence below round-off on stiff, nearly
        incompressible systems.
        """
        xnorm, ynorm, fnorm = norms
        R = PETSc.SNES.ConvergedReason
        if not np.isfinite(fnorm):
            return R.DIVERGED_FNORM_NAN
        if it == 0:
            self._r0 = fnorm
            scale = self.force_scale  # earlier steps only: a step may start converged
        else:
            scale = max(self._r0, self.force_scale)
        if fnorm <= self._atol:
            return R.CONVERGED_FNORM_ABS
        if scale > 0 and fnorm <= self._rtol * scale:
            return R.CONVERGED_FNORM_RELATIVE
        if it > 0 and self._stol > 0 and ynorm <= self._stol * xnorm:
            return R.CONVERGED_SNORM_RELATIVE
        if it >= self._max_it:
            return R.DIVERGED_MAX_IT
        return R.ITERATING

    def _set_iterate(self, x):
        """Copy the SNES iterate into ``w`` and run the hooks that depend on it."""
        if not self.hooks:
            return
        x.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
        x.copy(self.w.x.petsc_vec)
        self.w.x.scatter_forward()
        t0 = time.perf_counter()
        for hook in self.hooks:
            hook()
        self.timers["constitutive"] = self.timers.get("constitutive", 0.0) + time.perf_counter() - t0

    def _residual(self, snes, x, b):
        self._set_iterate(x)
        t0 = time.perf_counter()
        petsc.assemble_residual(snes, x, b, self.w, self.F, self.J, self.bcs)
        if self.admissible is not None and not self.admissible():
            b.set(np.nan)
        self.timers["assembly"] = self.timers.get("assembly", 0.0) + time.perf_counter() - t0

    def _jacobian(self, snes, x, A, P):
        self._set_iterate(x)
        t0 = time.perf_counter()
        petsc.assemble_jacobian(snes, x, A, P, self.w, self.J, None, self.bcs)
        self.timers["assembly"] = self.timers.get("assembly", 0.0) + time.perf_counter() - t0

    def solve(self) -> NewtonResult:
        """Newton from the current ``w``; on failure ``w`` holds the last iterate (caller restores)."""
        t0 = time.perf_counter()
        asm0 = self.timers.get("assembly", 0.0)
        con0 = self.timers.get("constitutive", 0.0)
        self.w.x.petsc_vec.copy(self.x)
        self.snes.setConvergenceHistory(length=self._max_it + 1, reset=True)
        try:
            self.snes.solve(None, self.x)
        except PETSc.Error:
            pass  # a KSP or factorization error is a failed step; the reason below says so
        self.x.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
        self.x.copy(self.w.x.petsc_vec)
        self.w.x.scatter_forward()
        reason = self.snes.getConvergedReason()
        rnorm, lits = self.snes.getConvergenceHistory()
        wall = time.perf_counter() - t0
        inner = (self.timers.get("assembly", 0.0) - asm0) + (self.timers.get("constitutive", 0.0) - con0)
        self.timers["solve"] = self.timers.get("solve", 0.0) + wall - inner
        ok = reason > 0 and np.all(np.isfinite(self.w.x.array))
        return NewtonResult(bool(ok), int(reason), int(self.snes.getIterationNumber()), np.array(rnorm),
                            int(np.sum(lits)))

    def destroy(self):
        """Free the PETSc objects of this mesh (matters over many remeshes)."""
        for o in (self.snes, self.A, self.b, self.x):
            o.destroy()
