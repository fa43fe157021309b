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

__all__ = ["FIELDSPLIT", "NewtonResult", "StepSolver", "petsc_options", "reason_name"]

_MAX = MPI.MAX


def reason_name(reason: int) -> str:
    """PETSc's name of a SNES converged/diverged reason, e.g. ``DIVERGED_FNORM_NAN``."""
    for k, v in vars(PETSc.SNES.ConvergedReason).items():
        if not k.startswith("_") and v == reason and k != "ITERATING":
            return k
    return str(reason)

#: ``solver.linear = "fieldsplit"`` (mixed u–p only): FGMRES on the saddle point, preconditioned by
#: the upper factor of its Schur factorization — u block: one GAMG V-cycle with the rigid-body
#: near-null space; Schur complement S = A_pp − A_pu A_uu⁻¹ A_up: one GAMG V-cycle on the ``selfp``
#: approximation Sp = A_pp − A_pu diag(A_uu)⁻¹ A_up. ``fieldsplit_p_pc_use_amat = false`` is what
#: makes it converge: PCMG by default smooths its finest level with the operator (Amat), here the
#: matrix-free S, but GAMG hands the Chebyshev smoother the eigenvalue bounds it estimated on the
#: Pmat Sp (λmax(D⁻¹Sp) ≈ 1.9 on the J2 step of bench/step_profile.py at 10⁴ tets, while
#: λmax(D⁻¹S) ≈ 7.7): the smoother amplifies the upper spectrum of S and FGMRES stagnates
#: (DIVERGED_ITS after 500 iterations). Smoothing Sp instead is consistent and cheaper (no inner
#: u solve per smoothing step). The u/p index sets and the near-null space are set by
#: :class:`StepSolver` (``fields``); the options stay in the options database until
#: :meth:`StepSolver.destroy` (the sub-solvers read theirs at the first solve).
FIELDSPLIT = {
    "ksp_type": "fgmres", "ksp_rtol": 1e-8, "ksp_max_it": 500, "ksp_gmres_restart": 100,
    "pc_type": "fieldsplit", "pc_fieldsplit_type": "schur", "pc_fieldsplit_schur_fact_type": "upper",
    "pc_fieldsplit_schur_precondition": "selfp",
    "fieldsplit_u_ksp_type": "preonly", "fieldsplit_u_pc_type": "gamg",
    "fieldsplit_u_mg_levels_ksp_type": "chebyshev", "fieldsplit_u_mg_levels_pc_type": "jacobi",
    "fieldsplit_p_ksp_type": "preonly", "fieldsplit_p_pc_type": "gamg", "fieldsplit_p_pc_use_amat": False,
}

_LINEAR = {
    "mumps": {"ksp_type": "preonly", "pc_type": "lu", "pc_factor_mat_solver_type": "mumps"},
    "gamg": {"ksp_type": "gmres", "ksp_rtol": 1e-10, "pc_type": "gamg", "ksp_max_it": 1000},
    "fieldsplit": FIELDSPLIT,
    "custom": {},
}

#: ``solver.reuse_factorization`` > 0: GMRES right-preconditioned by the LU (one iteration when the
#: LU is that of the Jacobian; a few when it is the last one, kept), its tolerance on the true
#: linear residual; after ``ksp_max_it`` the Jacobian is factored (``StepSolver._after_linear_solve``)
_REUSED_LU = {"ksp_type": "gmres", "ksp_pc_side": "right", "ksp_norm_type": "unpreconditioned",
              "ksp_rtol": 1e-5, "ksp_atol": 0.0, "ksp_max_it": 30, "ksp_gmres_restart": 30}

#: ``solver.lu_precision = "single"``: MUMPS factors the Jacobian in single precision (PETSc's
#: ``pc_precision``: about half the time and the memory of the double factorization) and GMRES,
#: right-preconditioned by that LU, solves in double to 10⁻¹⁰ of the true linear residual (two
#: iterations on a seed3d Jacobian: the single LU alone leaves 2·10⁻⁷, the second 10⁻¹³); a solve
#: that does not get there in 30 iterations is done again on a double factorization
#: (``StepSolver._after_linear_solve``). With ``reuse_factorization`` its 10⁻⁵ applies.
_SINGLE_LU = {"pc_precision": "single", "ksp_type": "gmres", "ksp_pc_side": "right",
              "ksp_norm_type": "unpreconditioned", "ksp_rtol": 1e-10, "ksp_atol": 0.0, "ksp_max_it": 30,
              "ksp_gmres_restart": 30}


def petsc_options(s: Solver) -> dict:
    """The SNES/KSP options a :class:`~pfemx.scene.schema.Solver` section stands for."""
    opts = {"snes_type": "newtonls", "snes_linesearch_type": s.linesearch, "snes_rtol": s.rtol,
            "snes_atol": s.atol, "snes_stol": s.stol, "snes_max_it": s.max_it,
            "snes_max_funcs": 10 * s.max_it + 50}
    if s.linesearch_order is not None:
        opts["snes_linesearch_order"] = s.linesearch_order
    opts.update(_LINEAR[s.linear])
    if s.linear == "mumps" and s.lu_precision == "single":
        opts.update(_SINGLE_LU)
    if s.linear == "mumps" and s.reuse_factorization > 0:
        opts.update(_REUSED_LU)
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
    stalled: str = ""  # why the stall test (``solver.stall_iterations``) gave the solve up, else ""
    largest_move: str = ""  # the last Newton update's largest particle move and where (mechanics), else ""

    def failure(self) -> str | None:
        """Why the solve failed, in one line (None when it converged), with the last update's
        largest particle move when the solver knows the displacement dofs."""
        if self.converged:
            return None
        why = self.stalled or f"SNES {reason_name(self.reason)} after {self.iterations} iterations"
        return f"{why}; {self.largest_move}" if self.largest_move else why


#: PETSc error codes a bad option raises (petscerror.h), for a one-line message
_PETSC_ERRORS = {56: "not supported", 60: "non-conforming arguments", 62: "invalid argument",
                 63: "argument out of range", 86: "unknown type (misspelt, or its package is missing)"}


def _set_from_options(snes, options: Solver, prefix: str, keys) -> None:
    """``setFromOptions`` of SNES and KSP; a PETSc error there is the scene's ``solver.petsc``
    (or ``solver.linear``) at fault: one :class:`~pfemx.scene.SceneError` instead of PETSc's trace."""
    from ..scene import SceneError

    PETSc.Sys.pushErrorHandler("return")  # the error comes back as an exception; PETSc prints nothing
    try:
        snes.setFromOptions()
        snes.getKSP().setFromOptions()
    except PETSc.Error as err:
        opts = PETSc.Options()
        for k in keys:  # else PETSc lists them as unused when it finalizes
            opts.delValue(f"-{prefix}{k}")
        what = _PETSC_ERRORS.get(err.ierr, f"PETSc error {err.ierr}")
        given = ", ".join(f"{k} = {v!r}" for k, v in options.petsc.items()) or f"linear = {options.linear!r}"
        raise SceneError("solver.petsc" if options.petsc else "solver.linear",
                         f"PETSc refused the solver options ({what}): {given}") from None
    finally:
        PETSc.Sys.popErrorHandler()


class StepSolver:
    """SNES for ``F(w) = 0`` with Jacobian ``J``; ``admissible(w)`` vetoes a state (e.g. inverted cells).

    ``fields = (u_dofs, p_dofs, u_coords)`` (required by ``options.linear = "fieldsplit"``): the
    local indices in ``w``'s PETSc vector of the owned displacement dofs (x, y, z per node, in
    node order) and of the owned pressure dofs, and the (n, 3) coordinates of those nodes.
    """

    def __init__(self, F, J, w: fem.Function, bcs, options: Solver, *, prefix: str,
                 timers: dict[str, float], admissible: Callable[[], bool] | None = None,
                 hooks: tuple[Callable[[], None], ...] = (), step_dofs: np.ndarray | None = None,
                 step_points: np.ndarray | None = None,
                 fields: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None):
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
        _set_from_options(snes, options, prefix, self._keys)
        self._is = ()
        if options.linear == "fieldsplit":
            if fields is None:
                raise ValueError("solver.linear = 'fieldsplit' needs the u/p fields of a mixed u-p space")
            self._is = _set_fields(snes.getKSP().getPC(), w.function_space, *fields)
        # kept until destroy(): sub-solvers (field split, multigrid levels, MUMPS) read theirs at the
        # first PCSetUp. (``del opts[k]`` under prefixPush deletes nothing: delete by full name.)
        self._prefix, self._kept = prefix, list(self._keys)
        self._max_it = int(self._keys["snes_max_it"])
        self._rtol, self._atol, self._stol = options.rtol, options.atol, options.stol
        self._stall, self._stall_factor = options.stall_iterations, options.stall_reduction
        self._stalled = ""
        self.force_scale = 0.0  # largest converged force norm (reactions + loads) so far [N], set by the driver
        self._r0 = 0.0
        self._gap = None  # work array of _lifting_vanishes
        self._hooked, self._hooked_valid = None, False  # the iterate the hooks last ran at in this solve
        snes.setConvergenceTest(self._converged)
        # reuse of the last LU (``solver.reuse_factorization``): the residual norms of this solve,
        # the reuses since the last factorization; counts of factorizations, reuses, and reuses
        # that GMRES could not finish (factored after all)
        self._reuse = options.reuse_factorization if options.linear == "mumps" else 0.0
        self._norms: list[float] = []
        self._lagged, self._lagging = 0, False
        # a single-precision LU (``solver.lu_precision``): the solves done on a double one instead,
        # and that one's KSP, made when first needed
        self._single = options.linear == "mumps" and options.lu_precision == "single"
        self._double = None
        self.factorizations = self.reuses = self.refactored = self.in_double = 0
        if self._reuse > 0 or self._single:
            snes.getKSP().setPreSolve(self._before_linear_solve)
            snes.getKSP().setPostSolve(self._after_linear_solve)
        self.max_step = options.max_step
        # the largest particle move of each Newton update, where it is, and how many updates
        # max_step cut this solve: the failure message names them (a weakly held particle whose
        # move dwarfs the others' is what most failed cut solves crawl on, docs/scenes.md)
        self._move, self._cut, self._updates = None, 0, 0
        if step_dofs is not None:
            # displacement dofs (x, y, z; x, y in 2D) per owned node, as indices into the local PETSc array
            gdim = w.function_space.mesh.geometry.dim
            n_owned = w.function_space.dofmap.index_map.size_local * w.function_space.dofmap.index_map_bs
            triples = np.asarray(step_dofs).reshape(-1, gdim)
            owned = np.all(triples < n_owned, axis=1)
            self._step_dofs = triples[owned]
            self._step_points = None if step_points is None else np.asarray(step_points)[owned, :gdim]
            snes.setLineSearchPreCheck(self._limit_step)
        self.snes = snes

    def _limit_step(self, x, y):
        """Record the Newton update's largest particle move and scale the update so that no
        particle moves more than ``max_step`` [mm] (when set).

        Why the bound: with penalty contact and softening plastic zones one Newton update can throw a
        particle that is not yet in contact (no contact stiffness in the exact tangent) deep into
        a tool, and the next update throws it back: Newton cycles. A bounded update lets the
        particle reach the tool within a few iterates, where the tangent knows about it; once
        the updates are small (near convergence) the limit is inactive and Newton is quadratic.
        """
        d = y.getArray(readonly=True)[self._step_dofs]
        n = np.sqrt((d * d).sum(axis=1))
        k = int(n.argmax()) if len(n) else -1
        where = () if k < 0 or self._step_points is None else tuple(float(c) for c in self._step_points[k])
        # (move, position) of the largest move over the ranks: tuples compare by the move first
        m, where = y.getComm().tompi4py().allreduce((float(n[k]) if k >= 0 else 0.0, where), op=_MAX)
        self._move = (m, where)
        self._updates += 1
        if self.max_step is not None and m > self.max_step:
            y.scale(self.max_step / m)
            self._cut += 1

    def _largest_move(self) -> str:
        """The last Newton update's largest particle move [mm], where the particle was at the start
        of the step, and how many updates of the solve ``max_step`` cut (one line; "" if unknown)."""
        if self._move is None:
            return ""
        m, where = self._move
        at = f" at ({', '.join(f'{c:.4g}' for c in where)}) mm" if where else ""
        cut = "" if self.max_step is None else f", cut to max_step in {self._cut} of {self._updates} updates"
        return f"largest particle move of the last Newton update {m:.3g} mm{at}{cut}"

    def _converged(self, snes, it, norms):
        """‖R‖ ≤ atol, or ‖R‖ ≤ rtol · max(‖R₀‖ of this step, force scale of the run).

        Measuring the relative tolerance against the run's force scale (like Abaqus'
        time-averaged force) rather than this step's first residual keeps a good predictor
        (tiny ‖R₀‖) from demanding convergence below round-off on stiff, nearly
        incompressible systems.
        """
        xnorm, ynorm, fnorm = norms
        R = PETSc.SNES.ConvergedReason
        if it == 0:
            self._norms = []
        self._norms.append(fnorm)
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
        m = self._stall
        if m and len(self._norms) > m and fnorm > self._stall_factor * self._norms[-1 - m]:
            # the line search crawls along a kink of ‖R‖ (a particle entering or leaving a tool, a
            # point switching between elastic and plastic): the remaining iterations up to max_it
            # would be spent for a cutback all the same (PETSc's nearest reason: a local minimum)
            self._stalled = (f"stalled: |R| fell by less than {1 / self._stall_factor:.3g}x over the last {m} "
                             f"of {it} iterations")
            return R.DIVERGED_LOCAL_MIN
        if it >= self._max_it:
            return R.DIVERGED_MAX_IT
        return R.ITERATING

    def _set_iterate(self, x):
        """Copy the SNES iterate into ``w`` and run the hooks that depend on it.

        The hooks run once per distinct iterate of a solve: SNES asks for the Jacobian at the
        point whose residual the line search has just evaluated, and the hooks (return map,
        tool kernel) are functions of the iterate alone within one :meth:`solve`, so a second
        run at the same x would write the same arrays again. Collective: the hooks reduce
        over ranks, so they are skipped only when x is unchanged on every rank.
        """
        if not self.hooks:
            return
        local = x.getArray(readonly=True)
        same = self._hooked_valid and np.array_equal(local, self._hooked)
        same = bool(x.getComm().tompi4py().allreduce(same, op=MPI.LAND))
        x.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
        x.copy(self.w.x.petsc_vec)
        self.w.x.scatter_forward()
        if same:
            return
        if self._hooked is None or self._hooked.shape != local.shape:
            self._hooked = np.empty_like(local)
        self._hooked[:] = local
        self._hooked_valid = True
        t0 = time.perf_counter()
        for hook in self.hooks:
            hook()
        self.timers["constitutive"] = self.timers.get("constitutive", 0.0) + time.perf_counter() - t0

    def _lifting_vanishes(self, x) -> bool:
        """g − x is exactly 0 at every Dirichlet dof this rank holds (ghosts included).

        Then the lifting b −= −J (g − x) of :func:`dolfinx.fem.petsc.assemble_residual` adds
        exact zeros: after a predictor that meets the conditions, every Newton update has
        y = 0 there (identity rows, zero right-hand side), so this holds on almost every iterate.
        Skipping it leaves the residual bit for bit the same (it cost as much as the residual
        assembly itself). Collective: true when it holds on every rank. Call after the forward
        ghost update of ``x``.
        """
        meets = True
        with x.localForm() as xl:
            x0 = xl.array_r
            if self._gap is None or self._gap.size != x0.size:
                self._gap = np.empty_like(x0)
            for bc in self.bcs:
                dofs = bc.dof_indices()[0]
                self._gap[dofs] = 1.0  # anything non-zero: overwritten by g − x below
                bc.set(self._gap, x0, 1.0)
                if np.any(self._gap[dofs] != 0.0):
                    meets = False
                    break
        # every rank takes the same branch: the two assemble with different ghost updates
        # (collective), and ranks that disagreed would pair one's x scatter with the other's b
        return bool(x.getComm().tompi4py().allreduce(meets, op=MPI.LAND))

    def _residual(self, snes, x, b):
        self._set_iterate(x)
        t0 = time.perf_counter()
        x.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
        if self._lifting_vanishes(x):  # assemble_residual without its (zero) lifting
            petsc.assign(x, self.w)
            with b.localForm() as bl:
                bl.set(0.0)
            petsc.assemble_vector(b, self.F)
            b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
            petsc.set_bc(b, self.bcs, x0=x, alpha=-1.0)
            b.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
        else:
            petsc.assemble_residual(snes, x, b, self.w, self.F, self.J, self.bcs)
        if self.admissible is not None and not self.admissible():
            b.set(np.nan)
        self.timers["assembly"] = self.timers.get("assembly", 0.0) + time.perf_counter() - t0

    def _jacobian(self, snes, x, A, P):
        self._set_iterate(x)
        t0 = time.perf_counter()
        petsc.assemble_jacobian(snes, x, A, P, self.w, self.J, None, self.bcs)
        self.timers["assembly"] = self.timers.get("assembly", 0.0) + time.perf_counter() - t0
        if self._reuse > 0 or self._single:
            self._choose_factorization(within_snes=snes is not None)

    #: the most Jacobians solved in a row on one factorization
    REUSE_IN_A_ROW = 4

    def _choose_factorization(self, *, within_snes: bool):
        """Factor this Jacobian, or solve it by GMRES preconditioned by the last factorization.

        Why: in Newton's quadratic phase the iterate moves little, so the Jacobian is close to the
        last one and the last LU preconditions it to a few GMRES iterations (each a MUMPS
        triangular solve), where a factorization costs the time of tens of them (seed3d: MUMPS is
        more than half of the run). The test is the contraction of the residual: ‖Rₖ‖ ≤
        ``reuse_factorization`` · ‖Rₖ₋₁‖, at most ``REUSE_IN_A_ROW`` times after a factorization.
        GMRES is right-preconditioned, so its tolerance bounds the true linear residual
        (≤ 10⁻⁵ ‖Rₖ‖, ``_REUSED_LU``): the update is Newton's to that level, and the convergence
        test is on ‖R‖ itself. If GMRES does not get there in 30 iterations the Jacobian is
        factored and the update is the plain one (:meth:`_after_linear_solve`). Every rank takes
        the same branch (the norms are global).
        The choice is handed to the PC by :meth:`_before_linear_solve` (SNES resets the reuse
        flag after this callback, from its own lag). A Jacobian assembled outside SNES (the
        arc-length iterations, :mod:`pfemx.solver.arclength`) is factored: the norms are SNES's.
        """
        n = self._norms
        self._lagging = (self._reuse > 0 and within_snes and len(n) >= 2 and n[-1] <= self._reuse * n[-2]
                         and self._lagged < self.REUSE_IN_A_ROW and self.factorizations > 0)
        if self._lagging:
            self._lagged += 1
            self.reuses += 1
        else:
            self._lagged = 0
            self.factorizations += 1

    def _before_linear_solve(self, ksp, b, x):
        """Keep the factorization or not, as :meth:`_choose_factorization` decided (before KSPSetUp)."""
        ksp.getPC().setReusePreconditioner(self._lagging)

    def _after_linear_solve(self, ksp, b, x):
        """A GMRES solve that missed its tolerance: on a kept factorization, factor and solve (on a
        single LU: refined in double, :meth:`_refined`); a new single LU that GMRES could not use,
        or a refinement that does not converge: solve on a double factorization.

        On a new double factorization GMRES's first iterate is the LU solution itself (what
        ``preonly`` gives): it stands even if it misses the tolerance (a PC failure stays a failure)."""
        reason = ksp.getConvergedReason()
        if reason > 0:
            return
        converged = PETSc.KSP.ConvergedReason.CONVERGED_ITS
        kept, self._lagging = self._lagging, False
        if kept:  # the kept LU did not do: this Jacobian is factored
            self.refactored += 1
            self._lagged = 0
            ksp.getPC().setReusePreconditioner(False)
        if not self._single:
            if kept:
                ksp.getPC().setUp()
                ksp.getPC().apply(b, x)
            if kept or reason == PETSc.KSP.ConvergedReason.DIVERGED_MAX_IT:
                ksp.setConvergedReason(converged)
            return
        if kept and self._refined(ksp, b, x):
            ksp.setConvergedReason(converged)
            return
        self._solve_in_double(ksp, b, x)

    @staticmethod
    def _refined(ksp, b, x) -> bool:
        """x = M⁻¹b on a new single LU M of the PC's operator, corrected by x += M⁻¹(b − Ax) in
        double until ‖b − Ax‖ ≤ the KSP's rtol · ‖b‖ (at most its max_it corrections): whether it
        got there (a factorization that fails does not)."""
        A, pc = ksp.getOperators()[0], ksp.getPC()
        rtol, _, _, max_it = ksp.getTolerances()
        try:
            pc.setUp()
            pc.apply(b, x)
        except PETSc.Error:
            return False
        r, d = b.duplicate(), b.duplicate()
        target, ok = rtol * b.norm(), False
        for _ in range(max_it):
            A.mult(x, r)
            r.aypx(-1.0, b)
            rn = r.norm()
            if rn <= target or not np.isfinite(rn):
                ok = rn <= target
                break
            pc.apply(r, d)
            x.axpy(1.0, d)
        r.destroy()
        d.destroy()
        return ok

    def _solve_in_double(self, ksp, b, x):
        """Solve ``ksp``'s system on a double-precision MUMPS LU (``lu_precision = "single"``, when
        GMRES on the single one failed). The PC keeps its single LU, now not this Jacobian's: the
        next Jacobian is factored."""
        if self._double is None:
            self._double = PETSc.KSP().create(ksp.getComm())
            self._double.setType("preonly")
            pc = self._double.getPC()
            pc.setType("lu")
            pc.setFactorSolverType("mumps")
        self._double.setOperators(ksp.getOperators()[0])
        try:
            self._double.solve(b, x)
            reason = self._double.getConvergedReason()
        except PETSc.Error:
            reason = PETSc.KSP.ConvergedReason.DIVERGED_PC_FAILED
        ksp.setConvergedReason(PETSc.KSP.ConvergedReason.CONVERGED_ITS if reason > 0 else reason)
        self._lagged = self.REUSE_IN_A_ROW
        self.in_double += 1

    def solve(self) -> NewtonResult:
        """Newton from the current ``w``; on failure ``w`` holds the last iterate (caller restores)."""
        t0 = time.perf_counter()
        asm0 = self.timers.get("assembly", 0.0)
        con0 = self.timers.get("constitutive", 0.0)
        self.w.x.petsc_vec.copy(self.x)
        self._hooked_valid = False  # between solves the hooks' other inputs change (Δt, tool place, sets)
        self.snes.setConvergenceHistory(length=self._max_it + 1, reset=True)
        self._stalled = ""
        self._move, self._cut, self._updates = None, 0, 0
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
                            int(np.sum(lits)), "" if ok else self._stalled, "" if ok else self._largest_move())

    def destroy(self):
        """Free the PETSc objects of this mesh (matters over many remeshes) and its kept options."""
        for o in (self.snes, self.A, self.b, self.x) + self._is + ((self._double,) if self._double else ()):
            o.destroy()
        opts = PETSc.Options()
        for k in self._kept:
            opts.delValue(f"{self._prefix}{k}")
        self._kept = []


def _set_fields(pc, W, u_dofs, p_dofs, u_coords) -> tuple:
    """Name the u (block size gdim, rigid-body near-null space) and p splits of a Schur field split.

    A mixed DOLFINx space is not interleaved in a way ``pc_fieldsplit_block_size`` could describe,
    so the splits are given as index sets; PCFieldSplit attaches a near-null space composed on an
    index set to that block's matrix, where GAMG finds it: the rigid-body modes from the nodes'
    coordinates, six in 3D and three for a 2D body (``u_coords`` has gdim columns; with the
    translations only, GAMG's default for block size 3, the J2 step at 10⁴ tets takes ≈ 15 % more
    FGMRES iterations).
    """
    comm = W.mesh.comm
    imap = W.dofmap.index_map
    bs = W.dofmap.index_map_bs
    u_dofs, p_dofs = np.asarray(u_dofs, dtype=np.int64), np.asarray(p_dofs, dtype=np.int64)
    n_own = imap.size_local * bs
    u_coords = np.asarray(u_coords).reshape(len(u_coords), -1)
    gdim = u_coords.shape[1]
    if gdim not in (2, 3) or len(u_dofs) != gdim * len(u_coords) or (len(u_dofs) and u_dofs.max() >= n_own) or \
            (len(p_dofs) and p_dofs.max() >= n_own) or len(u_dofs) + len(p_dofs) != n_own:
        raise ValueError("fieldsplit: u and p must partition the owned dofs, gdim (2 or 3) u dofs per coordinate")
    start = imap.local_range[0] * bs  # owned dofs are contiguous in the global PETSc numbering
    is_u = PETSc.IS().createGeneral((start + u_dofs).astype(PETSc.IntType), comm=comm)
    is_u.setBlockSize(gdim)
    is_p = PETSc.IS().createGeneral((start + p_dofs).astype(PETSc.IntType), comm=comm)
    coords = PETSc.Vec().createWithArray(np.ascontiguousarray(u_coords, dtype=PETSc.ScalarType).ravel(),
                                         bsize=gdim, comm=comm)
    near = PETSc.NullSpace().createRigidBody(coords)
    coords.destroy()
    is_u.compose("nearnullspace", near)
    pc.setFieldSplitIS(("u", is_u), ("p", is_p))
    return (is_u, is_p, near)
