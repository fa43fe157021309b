"""The model of one mesh: the effects a scene declares, their residual, the step solver, the measures.

A PFEM regeneration (or a restart) builds a new :class:`Model` from the particle cloud; its forms
and expressions are the run's compiled kernels bound to the new mesh (:class:`pfemx.jit.Kernels`),
so a rebuild compiles nothing and looks nothing up. The model iterates over its effects
(:mod:`pfemx.effects.base`) and never names one.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import ufl

from ._dolfinx import MPI, PETSc, fem, petsc
from .constitutive import Constitutive
from .effects import Effect, Mechanics, declared
from .effects.contact import _min_edge
from .io import FieldSeries
from .jit import Kernels
from .scene import Scene
from .solver import StepSolver

__all__ = ["PHASES", "Model", "von_mises"]

#: wall-time phases every run books (effects add their own, e.g. "thermal")
PHASES = ("assembly", "solve", "constitutive", "output")

MAX_AUGMENTATIONS = 10  # Uzawa updates of the contact multipliers within one step


def von_mises(S: np.ndarray) -> np.ndarray:
    """σ_vM = √(3/2 s:s) per cell of a (cells, 3, 3) stress [MPa]."""
    dev = S - np.trace(S, axis1=1, axis2=2)[:, None, None] / 3 * np.eye(3)
    return np.sqrt(1.5 * np.einsum("cij,cij->c", dev, dev))


def _overrides(e: Effect, hook: str) -> bool:
    """True when effect ``e`` implements ``hook`` itself (the driver skips the no-op defaults)."""
    return getattr(type(e), hook) is not getattr(Effect, hook)


class Model:
    """Everything a scene builds on one mesh.

    Args:
        scene: the validated scene.
        body: the mesh with its particle ids and region flags (:class:`pfemx.geometry.Body`).
        timers: wall-time accumulators by phase [s], shared across the models of a run.
        state: a distributed cloud whose ``nodal``/``cell_data`` hold every effect's arrays
            (after a regeneration or from a checkpoint).
        h_min: the contact length of the first mesh [mm] (a contact penalty must not jump when the
            mesh changes); measured on this mesh when None.
        kernels: the compiled forms and expressions of the run (:class:`pfemx.jit.Kernels`), shared
            by every model of the run so that a regeneration compiles nothing; a new set when None.
    """

    def __init__(self, scene: Scene, body, timers: dict, *, state=None, h_min: float | None = None,
                 kernels: Kernels | None = None):
        comm = body.mesh.comm
        self.scene, self.comm, self.timers = scene, comm, timers
        self.kernels = kernels = kernels if kernels is not None else Kernels()
        self.registry: dict = {}
        self._h_min = h_min
        # the material law first, handed to the mechanics' forms; effects refine it in couple()
        self.material = Constitutive(scene, body.mesh)
        mech = self.mech = Mechanics(scene, body, self.registry, self, self.material)
        self.effects: list[Effect] = [mech]
        for cls in declared(scene):
            if cls is not Mechanics:
                self.effects.append(cls(mech, self))
        for e in self.effects:
            e.couple()
        if state is not None:
            self.load(state.nodal, state.cell_data)
        F = mech.residual()
        for e in self.effects[1:]:
            term = e.residual()
            if term is not None:
                F = F + term
        J = ufl.derivative(F, mech.w)
        self.forms_built = ["residual", "jacobian"] + [f for e in self.effects for f in e.forms]
        points = mech.Vu.tabulate_dof_coordinates()  # the particles at the start of the step [mm]
        self.solver = StepSolver(kernels.form("model.residual", F), kernels.form("model.jacobian", J), mech.w,
                                 mech.bcs, scene.solver, prefix=f"pfemx_{id(mech)}_",
                                 timers=timers, admissible=self._admissibility(),
                                 hooks=tuple(e.iterate for e in self.effects if _overrides(e, "iterate")),
                                 step_dofs=mech.u_map, step_points=points, fields=self._fieldsplit(points))
        self.reaction_dofs = {name: mech.region_dofs(name) for name in scene.output.reactions}
        self.energy_form = kernels.form("model.strain_energy", mech.strain_energy())
        self.volume_form = kernels.form("model.volume", fem.Constant(mech.mesh, PETSc.ScalarType(1.0)) * mech.dx1)
        self.ncell = mech.mesh.topology.index_map(mech.tdim).size_local
        self.cells_local = np.arange(self.ncell, dtype=np.int32)
        Qs = mech.space("DG", 0, (3, 3))
        self.stress_expr = kernels.expression("model.cauchy_stress", mech.cauchy_now(), Qs.element.interpolation_points)
        self.forms_built += ["strain_energy", "volume", "cauchy_stress"]
        self.phases = PHASES + tuple(e.phase for e in self.effects if e.phase)

    def _admissibility(self):
        """A check that every element keeps det f > 0 over the step (finite kinematics), or None."""
        mech, comm = self.mech, self.comm
        if mech.kinematics != "finite":
            return None
        Q0 = mech.space("DG", 0)
        det_expr = self.kernels.expression("model.step_det", mech.step_jacobian_det(), Q0.element.interpolation_points)
        cells = np.arange(mech.mesh.topology.index_map(mech.tdim).size_local, dtype=np.int32)

        def admissible():
            local = det_expr.eval(mech.mesh, cells)
            ok = bool(local.size == 0 or (np.all(np.isfinite(local)) and local.min() > 0.0))
            return bool(comm.allreduce(ok, op=MPI.LAND))

        return admissible

    def _fieldsplit(self, points):
        """Owned u dofs (Vu node order), p dofs of W and u coordinates (gdim columns: 3 in 3D, 2 for
        a 2D body; ``points`` the Vu dof coordinates), for ``solver.linear = "fieldsplit"``."""
        mech = self.mech
        if self.scene.solver.linear != "fieldsplit":
            return None
        n_u = mech.Vu.dofmap.index_map.size_local
        gdim = mech.mesh.geometry.dim
        return (mech.u_map[:gdim * n_u], mech.s_map[:mech.Vs.dofmap.index_map.size_local],
                points[:n_u, :gdim])

    # ---------------------------------------------------------------- effects
    def find(self, key: str) -> Effect | None:
        """The effect of this model whose ``key`` is ``key`` (e.g. "plasticity"), or None."""
        return next((e for e in self.effects if e.key == key), None)

    def contact_length(self) -> float:
        """The length that sets the default contact penalties, κ = factor·E/h_min [mm] (seed eq. 41):
        the shortest edge of the run's first mesh."""
        if self._h_min is None:
            self._h_min = _min_edge(self.mech.mesh)
        return self._h_min

    @property
    def h_min(self) -> float | None:
        """The contact length (None for a scene without contact)."""
        return self._h_min if any(e.penalties for e in self.effects) else None

    @property
    def penalties(self) -> list[tuple]:
        """(κ constant, κ [N/mm³]) of every contact term (scaled by a penalty continuation)."""
        return [p for e in self.effects for p in e.penalties]

    # ---------------------------------------------------------------- sizes
    @property
    def n_cells(self) -> int:
        return self.mech.mesh.topology.index_map(self.mech.tdim).size_global

    @property
    def n_particles(self) -> int:
        return self.mech.mesh.topology.index_map(0).size_global

    @property
    def n_dofs(self) -> int:
        return self.mech.W.dofmap.index_map.size_global * self.mech.W.dofmap.index_map_bs

    def effect_names(self) -> list[str]:
        """``scene.effects`` and the names of registered effects beyond the built-in ones."""
        names = list(self.scene.effects)
        for e in self.effects:
            name = e.scene_name or e.key
            if name not in names:
                names.append(name)
        return names

    def columns(self) -> list[str]:
        """History columns of the effects (and the contact penetration), in effect order."""
        cols = [c for e in self.effects for c in e.columns()]
        return cols + (["penetration_max"] if self.h_min is not None else [])

    def load_columns(self) -> list[str]:
        """History columns of the prescribed loads and their resultants, in effect order."""
        return [c for e in self.effects for c in e.load_columns()]

    def limit(self) -> dict | None:
        """The first effect's evidence that the structure has reached a limit load, or None."""
        return next((lim for e in self.effects if (lim := e.limit()) is not None), None)

    # ---------------------------------------------------------------- state
    def state(self) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """Nodal and cell arrays of every effect (what a regeneration or a checkpoint carries)."""
        nodal, cells = {}, {}
        for e in self.effects:
            n, c = e.state()
            nodal.update(n)
            cells.update(c)
        return nodal, cells

    def load(self, nodal: dict[str, np.ndarray], cells: dict[str, np.ndarray]) -> None:
        for e in self.effects:
            e.load(nodal, cells)

    def memo(self) -> dict:
        """The scalars of every effect that outlive this mesh, by effect key (JSON-able)."""
        return {e.key: e.memo() for e in self.effects}

    def restore(self, memo: dict, *, force_scale: float | None = None) -> None:
        """Take over :meth:`memo` of the previous mesh's model (or of a checkpoint)."""
        for e in self.effects:
            if e.key in memo:
                e.restore(memo[e.key])
        if force_scale is not None:
            self.solver.force_scale = force_scale

    # ---------------------------------------------------------------- one step
    def begin_step(self, t_new: float, dt: float) -> None:
        """Prescribed values of every effect at the end of the step."""
        for e in self.effects:
            e.begin_step(t_new, dt)

    def predict(self, dt: float, dt_prev: float | None) -> None:
        """The step's initial guess; from zero when the previous increment would invert an element
        of this mesh (a thin element made by the last regeneration)."""
        guess = next((g for e in self.effects[1:] if (g := e.predictor(dt)) is not None), None)
        self.mech.predict(dt, dt_prev, guess)
        if self.solver.admissible is not None and not self.solver.admissible():
            self.mech.predict(dt, None, guess)

    def solve(self, soft_first: bool = False):
        """Newton for the step from the predictor in ``w``: (:class:`~pfemx.solver.NewtonResult`,
        whether the penalty continuation was used).

        After a converged solve, an effect with multipliers (augmented-Lagrangian contact with a
        penetration bound) may update them (:meth:`Effect.augment`): the step is solved again
        from the converged iterate, at most ``MAX_AUGMENTATIONS`` times; the iterations of every
        solve are counted, and a step still over the bound is cut back by the effect's ``judge``.

        With ``solver.penalty_continuation`` = (f₁ < f₂ < … < 1) and contact, a failed solve is
        retried from the same predictor as a sequence of solves with every contact penalty scaled
        by f₁, f₂, …, 1, each started from the last. A stiff penalty makes Newton cycle as particles
        enter and leave contact; the soft one finds the contact set, and the stiffer ones then only
        push the particles out of the tool by the small difference of the penetrations.
        ``soft_first`` goes to the continuation at once. The iterations of every attempt are counted.
        """
        res, used = self._solve_continued(soft_first)
        iterations = res.iterations
        for _ in range(MAX_AUGMENTATIONS):
            # every effect updates its multipliers (no short-circuit), then one more solve if any did
            if not res.converged or sum(e.augment() for e in self.effects) == 0:
                break
            res = self.solver.solve()
            iterations += res.iterations
        return dataclasses.replace(res, iterations=iterations), used

    def _solve_continued(self, soft_first: bool):
        """One Newton solve, or the penalty continuation's sequence of solves (see :meth:`solve`)."""
        factors = self.scene.solver.penalty_continuation
        penalties = self.penalties
        if not factors or not penalties:
            return self.solver.solve(), False
        w = self.mech.w
        start = w.x.array.copy()
        iterations = 0
        if not soft_first:
            res = self.solver.solve()
            if res.converged:
                return res, False
            iterations = res.iterations
            w.x.array[:] = start
            w.x.scatter_forward()
        try:
            for f in factors + (1.0,):
                for const, kappa in penalties:
                    const.value = f * kappa
                res = self.solver.solve()
                iterations += res.iterations
                if not res.converged:
                    break
        finally:
            for const, kappa in penalties:
                const.value = kappa
        return dataclasses.replace(res, iterations=iterations), True

    def judge(self, dt: float) -> str | None:
        """Why the converged step is too large for an effect's accuracy bound, or None."""
        return next((why for e in self.effects if (why := e.judge(dt)) is not None), None)

    def commit(self, t_new: float, dt: float) -> dict[str, float]:
        """Accept the converged step: reactions and the effects' converged measures, their commits
        at the converged iterate, the particles' move, then what lives on the new configuration.
        Returns the history values measured before the commit."""
        row = self.reactions()
        for e in self.effects:
            row.update(e.converged())
        t0 = time.perf_counter()
        for e in self.effects[1:]:
            e.commit(dt)
        self.mech.commit(dt)
        self.timers["constitutive"] += time.perf_counter() - t0
        for e in self.effects:
            spent = e.after_move(t_new, dt)
            if e.phase:
                self.timers[e.phase] = self.timers.get(e.phase, 0.0) + spent
        return row

    # ---------------------------------------------------------------- measures
    def measure(self) -> tuple[dict[str, float], np.ndarray, np.ndarray]:
        """History values of the committed state, with the cell stress S [MPa] and von Mises σ [MPa]."""
        comm = self.comm
        row = {}
        for e in self.effects:
            row.update(e.measure())
        if self.h_min is not None:
            row["penetration_max"] = max(p for e in self.effects if (p := e.penetration()) is not None)
        S = self.cell_stress()
        vm = von_mises(S)
        s1 = np.linalg.eigvalsh(0.5 * (S + S.transpose(0, 2, 1)))[:, -1]
        row["sigma1_max"] = comm.allreduce(float(s1.max()) if s1.size else -np.inf, op=MPI.MAX)
        row["von_mises_max"] = comm.allreduce(float(vm.max()) if vm.size else -np.inf, op=MPI.MAX)
        row["strain_energy"] = self.integral(self.energy_form)
        row["volume"] = self.integral(self.volume_form)  # current volume [mm³] (the mesh moved)
        return row, S, vm

    def cell_stress(self) -> np.ndarray:
        """Cauchy stress of the converged state per local cell, (cells, 3, 3) [MPa]."""
        return self.stress_expr.eval(self.mech.mesh, self.cells_local).reshape(-1, 3, 3)

    def residual_vector(self):
        """Assembled residual of the current iterate without Dirichlet rows applied (PETSc Vec)."""
        for hook in self.solver.hooks:  # return map, tool gaps at the current iterate
            hook()
        vec = petsc.assemble_vector(self.solver.F)
        vec.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        return vec

    def regenerated(self) -> None:
        """After a regeneration that changed the mesh: let the effects rebalance (e.g. inertia)."""
        for e in self.effects:
            e.regenerated()

    def reactions(self) -> dict[str, float]:
        vec = petsc.assemble_vector(self.solver.F)
        vec.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        arr = vec.getArray(readonly=True)
        # at equilibrium this vector holds the support reactions: the run's force scale
        self.solver.force_scale = max(self.solver.force_scale, vec.norm())
        res = {}
        for name, dofs in self.reaction_dofs.items():
            for c, d in zip("xyz", dofs, strict=True):
                res[f"R_{name}_{c}"] = float(self.comm.allreduce(arr[d].sum(), op=MPI.SUM))
        for e in self.effects:  # plus the force of an effect's conditions on a named region (a load)
            for name, force in e.reactions().items():
                for c, f in zip("xyz", force, strict=True):
                    res[f"R_{name}_{c}"] += float(f)
        vec.destroy()
        return res

    def obstacles(self) -> tuple:
        """Rigid bodies, at their current place, that new particles must start outside of."""
        return tuple(o for e in self.effects for o in e.obstacles())

    def integral(self, form) -> float:
        return float(self.comm.allreduce(fem.assemble_scalar(form), op=MPI.SUM))

    def write_fields(self, series: FieldSeries, step: int, t: float, S: np.ndarray, vm: np.ndarray):
        t0 = time.perf_counter()
        m = self.mech.mesh
        pdata, cdata = {}, {"sigma": S.reshape(-1, 9), "von_mises": vm}
        for e in self.effects:
            pdata.update(e.point_data())
            cdata.update(e.cell_data())
        series.write(step, t, m.geometry.x, m.geometry.dofmaps[0][: self.ncell], pdata, cdata)
        self.timers["output"] += time.perf_counter() - t0

    def summary(self) -> dict:
        """The model's entries of summary.json: fields, history fields and the effects' own."""
        out = {"fields": [f for e in self.effects for f in e.fields],
               "history_fields": [f for e in self.effects for f in e.history_fields]}
        for e in self.effects:
            out.update(e.summary())
        return out

    def destroy(self):
        """Free the PETSc objects of this mesh."""
        self.solver.destroy()
        for e in self.effects:
            e.destroy()

