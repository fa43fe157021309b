"""The driver: compose the effects a scene declares and run the (pseudo-)time loop.

One step (seed §2.1): set the prescribed increments, predict, solve the step with SNES on
the mesh of the last converged state, and on success commit (history update, particles
move), measure (reactions, probes, energy) and write. On failure the step is cut back
(:class:`~pfemx.solver.StepControl`); when no cutback is left the run stops cleanly, with
``history.csv``, ``fields.pvd`` and ``summary.json`` holding everything up to the last
converged step.
"""

from __future__ import annotations

import dataclasses
import logging
import platform
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import ufl

from . import __version__
from ._dolfinx import MPI, PETSc, fem, petsc
from .effects import Mechanics, SurfaceLoads
from .effects.contact import Walls
from .effects.dynamics import Newmark
from .effects.plasticity import J2Plasticity
from .effects.thermal import Thermal
from .effects.tools import Tools
from .forms.kinematics import volumetric_kirchhoff
from .geometry import Body, create_body
from .interrupt import Interrupted, StopOnSignal
from .io import FieldSeries, HistoryWriter
from .io.rundir import RunFolder
from .parallel import collective
from .remesh import RemeshCriteria, RemeshError, remesh_with_fallbacks
from .remesh.adapter import distribute_cloud, gather_cloud
from .remesh.pipeline import FALLBACK_HOW
from .scene import Scene, SceneError
from .scene.errors import printable
from .solver import StepControl, StepFailure, StepSolver
from .solver.snes import reason_name

__all__ = ["Result", "regenerate", "run"]

log = logging.getLogger("pfemx")

PHASES = ("assembly", "solve", "constitutive", "output")


@dataclass
class Result:
    """What a run returns: ``history`` columns as arrays, the ``summary`` dict, the output folder."""

    history: dict[str, np.ndarray]
    summary: dict
    out: Path | None
    rows: list[dict] = field(default_factory=list, repr=False)

    @property
    def completed(self) -> bool:
        """True when the run reached the end time."""
        return self.summary["status"] == "completed"


class _ProgressHandler(logging.Handler):
    """Progress lines to whatever ``sys.stdout`` is at the time (terminal, Jupyter, pytest)."""

    def emit(self, record):
        import sys

        print(self.format(record), file=sys.stdout, flush=True)


def _ensure_progress_handler():
    """Print progress unless the user gave the "pfemx" logger handlers of their own."""
    if not log.handlers:
        log.addHandler(_ProgressHandler())
        log.propagate = False
    if log.level == logging.NOTSET:
        log.setLevel(logging.INFO)


def _mean_cell_size(msh) -> float:
    """Mean cell diameter (longest edge of a tetrahedron) over the whole mesh [mm]."""
    n = msh.topology.index_map(3).size_local
    x = msh.geometry.x[msh.geometry.dofmaps[0][:n, :4]]  # (cells, 4 vertices, 3)
    i, j = np.triu_indices(4, 1)
    h = np.linalg.norm(x[:, i] - x[:, j], axis=2).max(axis=1) if n else np.zeros(0)
    total, count = msh.comm.allreduce(np.array([float(h.sum()), float(n)]), op=MPI.SUM)
    return total / max(count, 1.0)


class _Probes:
    """Particles nearest to given points at t = 0, followed through the run by their persistent
    id (particles are the nodes; a regeneration keeps them: they are marked fixed)."""

    def __init__(self, mech: Mechanics, probes: dict[str, tuple[float, float, float]], source: str | None = None):
        comm = mech.mesh.comm
        x = mech.mesh.geometry.x
        n_owned = mech.mesh.geometry.index_map().size_local
        h_mean = _mean_cell_size(mech.mesh) if probes else 0.0
        self.items = []
        for name, p in probes.items():
            d = np.linalg.norm(x[:n_owned] - np.asarray(p), axis=1)
            i = int(np.argmin(d)) if n_owned else -1
            dist = float(d[i]) if n_owned else np.inf
            best, owner = comm.allreduce((dist, comm.rank), op=MPI.MINLOC)
            if best > h_mean:  # the same on every rank (both allreduced): all raise together
                raise SceneError(f"output.probes.{name}", f"the point {list(p)} is {best:.4g} mm from the nearest "
                                 f"particle, farther than the mean element size {h_mean:.4g} mm: it is not on the "
                                 "body", source=source)
            pid = comm.bcast(int(mech.node_ids[i]) if comm.rank == owner else None, root=owner)
            self.items.append((name, pid, best))

    @property
    def ids(self) -> np.ndarray:
        """Persistent particle ids of the probes."""
        return np.array([pid for _, pid, _ in self.items], dtype=np.int64)

    def values(self, mech: Mechanics) -> dict[str, float]:
        comm = mech.mesh.comm
        n_owned = mech.mesh.geometry.index_map().size_local
        U = mech.nodal(mech.U.x.array, 3)
        s = mech.scalar_nodal()
        out = {}
        for name, pid, _ in self.items:
            v = np.zeros(5)
            hit = np.flatnonzero(mech.node_ids[:n_owned] == pid)
            if len(hit):
                i = hit[0]
                v[:3], v[4] = U[i], 1.0
                if s is not None:
                    v[3] = s[i]
            v = comm.allreduce(v, op=MPI.SUM)  # exactly one rank owns the particle
            out[f"{name}_ux"], out[f"{name}_uy"], out[f"{name}_uz"] = map(float, v[:3])
            if s is not None:
                out[f"{name}_{mech.scalar_name}"] = float(v[3])
        return out


class _Model:
    """Everything a scene builds on one mesh: the declared effects, the step solver, the forms of
    the measured quantities. A regeneration (PFEM) builds a new one from the particle cloud;
    the forms come from the JIT cache, so a rebuild compiles nothing."""

    def __init__(self, scene: Scene, body, timers: dict, *, state=None, h_min: float | None = None):
        comm = body.mesh.comm
        self.scene, self.comm, self.timers = scene, comm, timers
        self.registry = registry = {}
        mech = self.mech = Mechanics(scene, body, registry)
        plastic = self.plastic = None
        if "plasticity" in scene.effects:
            plastic = self.plastic = mech.plasticity = J2Plasticity(mech, registry)
        self.loads = SurfaceLoads(mech, registry) if "surface_loads" in scene.effects else None
        self.dynamics = None
        if "dynamics" in scene.effects:
            self.dynamics = mech.dynamics = Newmark(mech, registry)
        self.walls = Walls(mech, registry, h_min=h_min) if scene.walls else None
        self.tools = Tools(mech, registry, h_min=self.walls.h_min if self.walls else h_min) if scene.tools else None
        # last: the heat equation builds its form at once, which freezes the shared boundary tags
        thermal = self.thermal = None
        if "thermal" in scene.effects:
            thermal = self.thermal = Thermal(mech, registry, self.tools.heat_sources() if self.tools else ())
            if thermal.thermal_pressure is not None:
                mech.tau_vol = volumetric_kirchhoff(mech.kappa, thermal.thermal_pressure)
            if plastic is not None:
                plastic.theta_cell = thermal.theta_cell
        if state is not None:
            self.load(state.nodal, state.cell_data)
        F = mech.residual()
        for effect in (self.loads, self.dynamics, self.walls, self.tools):
            if effect is not None:
                F = F + effect.residual()
        J = ufl.derivative(F, mech.w)
        forms = ["residual", "jacobian"] + (["surface_loads"] if self.loads is not None else [])
        if thermal is not None:
            forms += ["heat_residual", "heat_jacobian"]
        if self.dynamics is not None:
            forms += ["mass", "kinetic_energy"]
        if self.walls is not None:
            forms += ["contact"]
        if self.tools is not None:
            forms += ["tool_contact"] + (["tool_friction"] if "tool_traction" in registry else [])

        admissible = None
        if mech.kinematics == "finite":
            Q0 = fem.functionspace(mech.mesh, ("DG", 0))
            det_expr = fem.Expression(mech.step_jacobian_det(), Q0.element.interpolation_points)
            cells = np.arange(mech.mesh.topology.index_map(3).size_local, dtype=np.int32)

            def admissible():
                local = det_expr.eval(mech.mesh, cells)
                ok = bool(local.size == 0 or (np.all(np.isfinite(local)) and local.min() > 0.0))
                return bool(comm.allreduce(ok, op=MPI.LAND))

        hooks = (plastic.update,) if plastic is not None else ()  # run at every iterate, before assembly
        hooks += (self.tools.refresh,) if self.tools is not None else ()
        fields = None
        if scene.solver.linear == "fieldsplit":  # owned u dofs (Vu node order) and p dofs of W
            n_u = mech.Vu.dofmap.index_map.size_local
            fields = (mech.u_map[:3 * n_u], mech.s_map[:mech.Vs.dofmap.index_map.size_local],
                      mech.Vu.tabulate_dof_coordinates()[:n_u])
        self.solver = StepSolver(F, J, mech.w, mech.bcs, scene.solver, prefix=f"pfemx_{id(mech)}_",
                                 timers=timers, admissible=admissible, hooks=hooks, step_dofs=mech.u_map,
                                 fields=fields)
        self.reaction_dofs = {name: mech.region_dofs(name) for name in scene.output.reactions}
        self.energy_form = fem.form(mech.strain_energy())
        self.volume_form = fem.form(fem.Constant(mech.mesh, PETSc.ScalarType(1.0)) * mech.dx1)
        forms += ["strain_energy", "volume"]
        self.ncell = mech.mesh.topology.index_map(3).size_local
        self.cells_local = np.arange(self.ncell, dtype=np.int32)
        Qs = fem.functionspace(mech.mesh, ("DG", 0, (3, 3)))
        self.stress_expr = fem.Expression(mech.cauchy_now(), Qs.element.interpolation_points)
        forms.append("cauchy_stress")
        self.forms_built = forms
        self.phases = PHASES + (("thermal",) if thermal is not None else ())

    # ---------------------------------------------------------------- sizes
    @property
    def n_cells(self) -> int:
        return self.mech.mesh.topology.index_map(3).size_global

    @property
    def n_particles(self) -> int:
        return self.mech.mesh.topology.index_map(0).size_global

    @property
    def n_dofs(self) -> int:
        return self.mech.W.dofmap.index_map.size_global * self.mech.W.dofmap.index_map_bs

    # ---------------------------------------------------------------- state
    def state(self) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """Nodal and cell arrays of every effect (what a regeneration carries)."""
        nodal, cells = self.mech.state()
        if self.plastic is not None:
            cells.update(self.plastic.state())
        if self.dynamics is not None:
            nodal.update(self.dynamics.state())
        if self.thermal is not None:
            nodal.update(self.thermal.state())
        if self.tools is not None:  # tangential traction history of frictional tools
            nodal.update(self.tools.state())
        return nodal, cells

    def load(self, nodal: dict[str, np.ndarray], cells: dict[str, np.ndarray]) -> None:
        self.mech.load(nodal, cells)
        if self.plastic is not None:
            self.plastic.load(cells)
        if self.dynamics is not None:
            self.dynamics.load(nodal)
        if self.thermal is not None:
            self.thermal.load(nodal)
        if self.tools is not None:
            self.tools.load(nodal)

    # ---------------------------------------------------------------- measures
    def cell_stress(self) -> np.ndarray:
        """Cauchy stress of the converged state per local cell, (cells, 3, 3) [MPa]."""
        return self.stress_expr.eval(self.mech.mesh, self.cells_local).reshape(-1, 3, 3)

    def J_cells(self) -> np.ndarray:
        J_n = self.mech.J_n
        return J_n.x.array[J_n.function_space.dofmap.list[: self.ncell, 0]]

    def stress_measures(self, S: np.ndarray) -> tuple[dict[str, float], np.ndarray]:
        comm = self.comm
        dev = S - np.trace(S, axis1=1, axis2=2)[:, None, None] / 3 * np.eye(3)
        vm = np.sqrt(1.5 * np.einsum("cij,cij->c", dev, dev))
        s1 = np.linalg.eigvalsh(0.5 * (S + S.transpose(0, 2, 1)))[:, -1]
        out = {"sigma1_max": comm.allreduce(float(s1.max()) if s1.size else -np.inf, op=MPI.MAX),
               "von_mises_max": comm.allreduce(float(vm.max()) if vm.size else -np.inf, op=MPI.MAX)}
        if self.plastic is not None:
            ep = self.plastic.ep_cells()
            out["ep_max"] = comm.allreduce(float(ep.max()) if ep.size else 0.0, op=MPI.MAX)
        if self.mech.J_n is not None:  # every element positively oriented: J > 0 (promise 2)
            Jc = self.J_cells()
            out["J_min"] = comm.allreduce(float(Jc.min()) if Jc.size else np.inf, op=MPI.MIN)
        if self.thermal is not None:
            out["theta_min"], out["theta_max"] = self.thermal.extremes()
            out["heat_content"] = self.thermal.heat_content()
        return out, vm

    def residual_vector(self):
        """Assembled residual of the current iterate without Dirichlet rows applied (PETSc Vec)."""
        for hook in self.solver.hooks:  # return map, tool gaps at the current iterate
            hook()
        vec = petsc.assemble_vector(self.solver.F)
        vec.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        return vec

    def equilibrate(self) -> float | None:
        """After a regeneration: the acceleration that balances the forces on this mesh (dynamics)."""
        if self.dynamics is None:
            return None
        mech = self.mech
        mech.w.x.array[mech.u_map] = 0.0
        mech.w.x.scatter_forward()
        vec = self.residual_vector()
        n = mech.W.dofmap.index_map.size_local * mech.W.dofmap.index_map_bs
        arr = np.zeros(mech.w.x.array.size)
        arr[:n] = vec.getArray(readonly=True)
        vec.destroy()
        return self.dynamics.equilibrate(arr)

    def reactions(self) -> dict[str, float]:
        vec = petsc.assemble_vector(self.solver.F)
        vec.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        arr = vec.getArray(readonly=True)
        # at equilibrium this vector holds the support reactions: the run's force scale
        self.solver.force_scale = max(self.solver.force_scale, vec.norm())
        res = {}
        for name, dofs in self.reaction_dofs.items():
            for c, d in zip("xyz", dofs):
                res[f"R_{name}_{c}"] = float(self.comm.allreduce(arr[d].sum(), op=MPI.SUM))
        vec.destroy()
        return res

    def solve(self, soft_first: bool = False):
        """Newton for the step from the predictor in ``w``: (:class:`~pfemx.solver.NewtonResult`,
        whether the penalty continuation was used).

        With ``solver.penalty_continuation`` = (f₁ < f₂ < … < 1) and contact, a failed solve is
        retried from the same predictor as a sequence of solves with every contact penalty scaled
        by f₁, f₂, …, 1, each started from the last. A stiff penalty makes Newton cycle as particles
        enter and leave contact; the soft one finds the contact set, and the stiffer ones then only
        push the particles out of the tool by the small difference of the penetrations.
        ``soft_first`` goes to the continuation at once (the run does so for the ``SOFT_STEPS``
        steps after one needed it, then tries the direct solve again).
        The iterations of every attempt are counted.
        """
        factors = self.scene.solver.penalty_continuation
        penalties = [p for c in (self.walls, self.tools) if c is not None for p in c.penalties]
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

    @property
    def h_min(self) -> float | None:
        """Shortest initial edge that sets the default contact penalty [mm] (None without contact)."""
        contact = self.walls or self.tools
        return contact.h_min if contact is not None else None

    def penetration(self) -> float:
        """Largest penetration of a particle into any wall or tool [mm]."""
        return max(c.penetration() for c in (self.walls, self.tools) if c is not None)

    def integral(self, form) -> float:
        return float(self.comm.allreduce(fem.assemble_scalar(form), op=MPI.SUM))

    def write_fields(self, series: FieldSeries, step: int, t: float, S: np.ndarray, vm: np.ndarray):
        t0 = time.perf_counter()
        mech = self.mech
        m = mech.mesh
        pdata = {"u": mech.nodal(mech.U.x.array, 3), "particle_id": mech.node_ids.astype(float)}
        if mech.scalar_name is not None:
            pdata[mech.scalar_name] = mech.scalar_nodal()
        if self.thermal is not None:
            pdata["theta"] = self.thermal.nodal()
        if self.dynamics is not None:
            pdata["v"] = mech.nodal(self.dynamics.v.x.array, 3)
        cdata = {"sigma": S.reshape(-1, 9), "von_mises": vm}
        if mech.J_n is not None:
            cdata["J"] = self.J_cells()
        if self.plastic is not None:
            cdata["ep"] = self.plastic.ep_cells()
            rate = getattr(self.plastic, "rate", None)  # none before the first step on this mesh
            cdata["ep_rate"] = rate if rate is not None else np.zeros(self.ncell)
        series.write(step, t, m.geometry.x, m.geometry.dofmaps[0][: self.ncell], pdata, cdata)
        self.timers["output"] += time.perf_counter() - t0

    def destroy(self):
        """Free the PETSc objects of this mesh."""
        self.solver.destroy()
        if self.thermal is not None:
            self.thermal.destroy()


SOFT_STEPS = 10  # steps solved by penalty continuation from the start after one needed it


def _criteria(scene: Scene, h_mean: float, plastic: bool) -> RemeshCriteria:
    """The pipeline's criteria from a scene's ``[remesh]`` (h_max default: h_factor × initial mean
    edge); the planes of the symmetry conditions keep the boundary refinement's normals exact."""
    from .scene.schema import AXES

    r = scene.remesh
    planes = tuple((tuple(float(i == AXES[reg.axis]) for i in range(3)), reg.value)
                   for bc in scene.bcs if bc.type == "symmetry"
                   for reg in [scene.regions[bc.region]] if reg.kind == "plane")
    return RemeshCriteria(
        h_max=r.h_max if r.h_max is not None else r.h_factor * h_mean,
        refine_field="work" if (r.plastic_work is not None and plastic) else None,
        refine_threshold=r.plastic_work if r.plastic_work is not None else np.inf,
        refine_min_edge=r.h_min if r.h_min is not None else 0.5 * h_mean,
        remove_fraction=r.remove_fraction, smooth_field="ep" if plastic else None,
        smooth_threshold=r.smooth_threshold, min_quality=r.min_quality, reconnect=r.reconnect,
        refine_boundary=r.refine_boundary, curve_ridges=r.refine_boundary, symmetry_planes=planes,
        alpha=r.alpha, transfer=r.transfer)


def regenerate(model: _Model, criteria: RemeshCriteria | None, fixed_ids: np.ndarray | None = None,
               keep_old: bool = False):
    """One PFEM regeneration: gather the cloud on rank 0, remesh it (or, with ``criteria`` None,
    keep its tessellation), distribute the new mesh and build a new model carrying the state.

    Returns ``(new_model, report)``; the old model is destroyed (unless ``keep_old``: the caller
    then owns it, e.g. to go back to it when no step converges on the new mesh). If the tessellation fails
    (:class:`RemeshError`) the old model is returned unchanged with ``report`` None.
    """
    comm = model.comm
    nodal, cells = model.state()
    cloud = gather_cloud(model.mech.mesh, model.mech.node_ids, nodal, cells, fixed_ids)
    report, error = None, None
    if criteria is not None and model.tools is not None:  # new particles start outside the tools
        criteria = dataclasses.replace(criteria, obstacles=tuple(term.now for term in model.tools.terms))
    if comm.rank == 0:
        if criteria is None:
            new = cloud
        else:
            try:  # by the criteria, else by the fallbacks (remesh_with_fallbacks); if even the last
                # fails, the caller keeps the old mesh (summary: remesh_fallbacks, remesh_failures)
                new, report = remesh_with_fallbacks(cloud, criteria)
            except RemeshError as err:
                error = str(err)
            else:
                if report.fallback is not None:
                    log.warning(f"pfemx: regeneration failed ({report.first_error}); {FALLBACK_HOW[report.fallback]}")
    error = comm.bcast(error, root=0)
    if error is not None:
        log.warning(f"pfemx: regeneration failed ({error}); the mesh is kept") if comm.rank == 0 else None
        return model, None
    report = comm.bcast(report, root=0)
    local = distribute_cloud(comm, new if comm.rank == 0 else None)
    regions = {name: local.nodal[f"region:{name}"] > 0.5 for name in model.scene.regions}
    body = Body(local.mesh, node_ids=local.ids, node_regions=regions)
    h_min = model.h_min
    old_tools = model.tools
    force_scale = model.solver.force_scale
    if not keep_old:
        model.destroy()
    dt = float(model.dynamics.dt.value) if model.dynamics is not None else None
    new_model = _Model(model.scene, body, model.timers, state=local, h_min=h_min)
    new_model.solver.force_scale = force_scale
    if old_tools is not None:  # the tools stay where the step left them
        new_model.tools.take_over(old_tools)
    if dt is not None:
        new_model.dynamics.dt.value = dt
        if new_model.plastic is not None:
            new_model.plastic.dt = dt
        if criteria is not None:  # an unchanged mesh keeps its balanced acceleration exactly
            new_model.equilibrate()
    return new_model, report


def _signal_name(signum: int) -> str:
    return signal.Signals(signum).name


def _write_last_fields(model: _Model, series: FieldSeries | None, step: int, t: float) -> None:
    """A run that stops early writes the fields of its last converged step if the output
    interval skipped them: the state the history ends with must be viewable."""
    if series is None or step == 0 or series.last_step == step:
        return
    try:
        S = model.cell_stress()
        model.write_fields(series, step, t, S, model.stress_measures(S)[1])
    except FloatingPointError as err:  # a NaN field is not written; the run's own message stays
        log.warning(f"pfemx: last fields not written: {err}")


def _steady_forces(rows: list[dict], columns: list[str]) -> dict | None:
    """Steady-state mean, standard deviation and 95 % interval of each force column over its
    MSER window, steps weighted by Δt (:func:`pfemx.stats.steady_stats`); a history too short or
    too irregular for it gets the reason instead."""
    from .stats import steady_stats

    if not columns:
        return None
    t = np.array([r["time"] for r in rows], dtype=float)
    dt = np.array([r["dt"] for r in rows], dtype=float)
    out = {}
    for c in columns:
        try:
            out[c] = steady_stats(t, np.array([r.get(c, np.nan) for r in rows], dtype=float), dt=dt).as_dict()
        except ValueError as err:
            out[c] = {"error": str(err)}
    return out


def run(scene: Scene, out: str | Path | None = None, *, comm=None, progress: bool = True,
        overwrite: bool = False) -> Result:
    """Run a scene; write results to ``out`` (none written when ``out`` is None).

    Args:
        scene: a validated scene (:func:`pfemx.load_scene`, or ``scene.replace(...)``).
        out: output folder; it receives ``history.csv``, ``summary.json``, ``fields.pvd``, the
            resolved ``scene.toml`` and ``run.json`` (:mod:`pfemx.io.rundir`); it is locked
            while the run lasts.
        comm: MPI communicator (``MPI.COMM_WORLD`` by default).
        progress: log one line per step on rank 0.
        overwrite: replace another run's results in ``out`` (refused otherwise).

    Returns:
        :class:`Result` with the history as arrays. A run that fails after every cutback
        returns with ``summary["status"] == "failed"`` and the reason in ``summary["message"]``;
        one stopped by SIGINT/SIGTERM after a whole step with ``"interrupted"`` (and
        ``summary["signal"]``).

    Raises:
        pfemx.io.rundir.OutputError: the output folder cannot be used (on every rank).
        OSError: writing failed (on every rank; ``summary.json`` says "failed" if still writable).
    """
    comm = MPI.COMM_WORLD if comm is None else comm
    # run-folder guard: everything the loop does sits between open() and close(); a crash on
    # any rank leaves a "failed" summary, never the "running" one or a previous run's
    folder = RunFolder(out, comm, overwrite=overwrite)
    folder.open(scene)  # collective
    try:
        with StopOnSignal() as stop:
            return _run(scene, folder, comm, progress, stop)
    except KeyboardInterrupt as err:  # InterruptedNow (a second signal), or Python's own SIGINT handler
        signum = getattr(err, "signum", int(signal.SIGINT))
        folder.write_failure(f"interrupted by {_signal_name(signum)}", status="interrupted",
                             signal=_signal_name(signum))
        raise
    except BaseException as err:
        folder.write_failure(f"{type(err).__name__}: {err}".splitlines()[0])
        raise
    finally:
        folder.close()


def _run(scene: Scene, folder: RunFolder, comm, progress: bool, stop: StopOnSignal) -> Result:
    """The body of :func:`run` inside its open output folder and signal handlers."""
    if progress and comm.rank == 0:
        _ensure_progress_handler()
    wall0 = time.perf_counter()
    out = folder.out

    timers = dict.fromkeys(PHASES + ("thermal", "remesh"), 0.0)
    model = _Model(scene, create_body(comm, scene.geometry, scene.base_dir), timers)
    phases = model.phases + (("remesh",) if scene.remesh is not None else ())
    timers = model.timers
    probes = _Probes(model.mech, scene.output.probes, scene.source)
    initial = {"cells": model.n_cells, "particles": model.n_particles, "dofs": model.n_dofs,
               "spaces": sorted(k for k, v in model.registry.items() if hasattr(v, "mesh")),
               "forms": model.forms_built + (["remesh"] if scene.remesh is not None else []),
               "initial_kinetic_energy": model.dynamics.initial_kinetic_energy if model.dynamics else None,
               "h_min": model.h_min}
    criteria = None
    if scene.remesh is not None:
        from .remesh.particles import local_size

        cloud = gather_cloud(model.mech.mesh, model.mech.node_ids, {}, {})
        h_mean = comm.bcast(float(local_size(cloud.x, cloud.cells).mean()) if comm.rank == 0 else None, root=0)
        criteria = _criteria(scene, h_mean, model.plastic is not None)
    fixed_ids = probes.ids
    for name, r in scene.regions.items():  # point regions are particles that must survive
        if r.kind == "point":
            own = model.mech.node_regions[name][: model.mech.mesh.geometry.index_map().size_local]
            fixed_ids = np.concatenate([fixed_ids, *comm.allgather(model.mech.node_ids[: len(own)][own])])

    columns = ["step", "time", "dt", "newton_iterations", "residual", "cutbacks"]
    for name in scene.output.reactions:
        columns += [f"R_{name}_x", f"R_{name}_y", f"R_{name}_z"]
    columns += list(probes.values(model.mech))
    columns += ["strain_energy", "volume", "sigma1_max", "von_mises_max"]
    columns += ["J_min"] if model.mech.J_n is not None else []
    columns += (["ep_max", "plastic_work"] if model.plastic is not None else [])
    columns += ["theta_min", "theta_max", "heat_content"] if model.thermal else []
    columns += ["kinetic_energy"] if model.dynamics is not None else []
    columns += [f"F_{w.name}" for w in scene.walls] + Tools.columns(scene)
    columns += ["penetration_max"] if model.h_min is not None else []
    columns += ["particles", "cells", "inserted", "removed"] if scene.remesh is not None else []
    columns += [f"t_{p}" for p in phases] + ["t_step"]
    history = collective(comm, HistoryWriter, out / "history.csv", columns, comm.rank) if out is not None else None
    series = FieldSeries(out, comm) if (out is not None and scene.output.fields) else None

    initial_volume = model.integral(model.volume_form)
    rows: list[dict] = []
    control = StepControl(scene.time)
    status, message, signum = "completed", "", 0
    step, dt_prev, total_newton = 0, None, 0
    plastic_work = 0.0
    remesh_failures = remesh_rollbacks = remesh_fallbacks = 0
    continued = 0
    soft_left = 0  # steps that start with the penalty continuation (after one needed it)
    fallback = None  # the model before the last regeneration, until a step converges on the new one
    if series is not None:
        S0 = model.cell_stress()
        model.write_fields(series, 0, control.t, S0, model.stress_measures(S0)[1])
    last = {}
    if progress and comm.rank == 0:
        log.info(f"pfemx {printable(scene.title)}: {scene.formulation.type} ({scene.formulation.kinematics}), "
                 f"{initial['cells']} tets, {initial['particles']} particles, {initial['dofs']} dofs, "
                 f"{comm.size} rank(s), effects: {', '.join(scene.effects)}")
    try:
        while not control.finished:
            stop.check(comm)  # a signal stops the run here, after the last step's writes (all ranks)
            mech, solver = model.mech, model.solver
            step_t0 = time.perf_counter()
            before = dict(timers)
            dt = control.propose()
            t_new = control.t + dt
            mech.update_bcs(t_new, dt)
            if model.loads is not None:
                model.loads.update(t_new)
            if model.tools is not None:
                model.tools.update(t_new)
            backup = mech.w.x.array.copy()
            if model.plastic is not None:
                model.plastic.dt = dt
            if model.dynamics is not None:
                model.dynamics.dt.value = dt
            mech.predict(dt, dt_prev)
            if solver.admissible is not None and not solver.admissible():
                # the previous increment inverts an element of this mesh (a thin element made by
                # the last regeneration): start from zero instead
                mech.predict(dt, None)
            soft_first = soft_left > 0
            res, used = model.solve(soft_first)
            continued += used and res.converged
            soft_left = max(soft_left - 1, 0) if soft_first else (SOFT_STEPS if used else 0)
            if not res.converged:
                mech.w.x.array[:] = backup
                mech.w.x.scatter_forward()
                why = f"SNES {reason_name(res.reason)} after {res.iterations} iterations"
                if progress and comm.rank == 0:
                    log.info(f"  step at t = {control.t:.6g} with dt = {dt:.3g} failed ({why}): cutting back")
                try:
                    control.reject(dt, why)
                except StepFailure:
                    if fallback is None:
                        raise
                    # no step size converges on the regenerated mesh (its transferred state is out
                    # of balance at any Δt): take this step on the mesh before the regeneration
                    model.destroy()
                    model, fallback = fallback, None
                    control.consecutive_cutbacks, control.dt = 0, dt_prev or scene.time.dt
                    remesh_rollbacks += 1
                    if comm.rank == 0:
                        log.warning(f"pfemx: no step converges on the regenerated mesh at t = {control.t:.6g}; "
                                    "back to the mesh before the regeneration")
                continue
            if fallback is not None:  # the regenerated mesh carried a step: the old one is not needed
                fallback.destroy()
                fallback = None
            step += 1
            total_newton += res.iterations
            row = {"step": step, "time": t_new, "dt": dt, "newton_iterations": res.iterations,
                   "residual": float(res.residuals[-1]) if res.residuals.size else 0.0,
                   "cutbacks": control.consecutive_cutbacks}
            row.update(model.reactions())
            if model.walls is not None:
                row.update(model.walls.forces())
            if model.tools is not None:
                row.update(model.tools.forces())
                model.tools.commit()  # friction history, before the particles move
            t0 = time.perf_counter()
            mech.commit(dt)
            timers["constitutive"] += time.perf_counter() - t0
            if model.thermal is not None:  # isothermal split: heat conduction on the configuration reached
                J_old = mech.J_n_old[model.thermal.cell_dofs]
                work = model.plastic.work if model.plastic is not None else None
                timers["thermal"] += model.thermal.step(t_new, dt, work, J_old)
            control.accept(dt, res.iterations)
            dt_prev = dt
            row.update(probes.values(mech))
            if model.plastic is not None:
                plastic_work += model.plastic.step_work()
                row["plastic_work"] = plastic_work
            if model.dynamics is not None:
                row["kinetic_energy"] = model.dynamics.kinetic_energy()
            if model.h_min is not None:
                row["penetration_max"] = model.penetration()
            S_cells = model.cell_stress()
            measures, vm_cells = model.stress_measures(S_cells)
            row.update(measures)
            row["strain_energy"] = model.integral(model.energy_form)
            row["volume"] = model.integral(model.volume_form)  # current volume [mm³] (the mesh moved)
            row["residual_history"] = res.residuals
            write_now = series is not None and scene.output.interval > 0 and step % scene.output.interval == 0
            if series is not None and (write_now or control.finished):
                model.write_fields(series, step, t_new, S_cells, vm_cells)
            if scene.remesh is not None:  # Box 1: regenerate the domain for the next step
                row["inserted"] = row["removed"] = 0
                if step % scene.remesh.every == 0 and not control.finished:
                    t0 = time.perf_counter()
                    old = model
                    model, rep = regenerate(model, criteria, fixed_ids, keep_old=True)
                    timers["remesh"] += time.perf_counter() - t0
                    if model is not old:
                        fallback = old
                    if rep is None:
                        remesh_failures += 1
                    else:
                        row["inserted"], row["removed"] = rep.inserted, rep.removed
                        remesh_fallbacks += rep.fallback is not None
                row["particles"], row["cells"] = model.n_particles, model.n_cells
            for p in phases:
                row[f"t_{p}"] = timers[p] - before[p]
            row["t_step"] = time.perf_counter() - step_t0
            rows.append(row)
            last = row
            if history is not None:
                collective(comm, history.write, row)  # a full disk on rank 0 must not hang the others
            if progress and comm.rank == 0:
                extra = f"  particles {row['particles']}" if scene.remesh is not None else ""
                log.info(f"step {step:4d}  t = {t_new:.6g}  dt = {dt:.3g}  newton {res.iterations:2d}  "
                         f"|R| = {row['residual']:.2e}{extra}")
    except (StepFailure, FloatingPointError, Interrupted) as err:  # FloatingPointError: the heat equation failed
        status, message = ("interrupted" if isinstance(err, Interrupted) else "failed"), str(err)
        if progress and comm.rank == 0:
            log.error(f"pfemx: run stopped: {message}")
        if isinstance(err, Interrupted):
            signum = err.signum
        if not isinstance(err, FloatingPointError):  # the model holds the last converged state
            _write_last_fields(model, series, step, control.t)
    finally:
        if history is not None:
            history.close()
        model.destroy()
        if fallback is not None:
            fallback.destroy()

    wall = time.perf_counter() - wall0
    summary = {**({"signal": _signal_name(signum)} if status == "interrupted" else {}),
        "pfemx": __version__, "title": scene.title, "source": scene.source, "status": status,
        "message": message, "time_reached": control.t, "end_time": scene.time.end, "steps": step,
        "cutbacks": control.total_cutbacks, "newton_iterations": total_newton,
        "formulation": scene.formulation.type, "kinematics": scene.formulation.kinematics,
        "effects": list(scene.effects), "spaces": initial["spaces"],
        "fields": ["u"] + ([model.mech.scalar_name] if model.mech.scalar_name else [])
        + (["theta"] if model.thermal else []) + (["v"] if model.dynamics else []),
        "history_fields": [n for n in ("b_n", "J_n") if n in model.registry] + (["ep"] if model.plastic else []),
        "forms": initial["forms"], "cells": initial["cells"], "particles": initial["particles"],
        "initial_volume": initial_volume, "dofs": initial["dofs"], "ranks": comm.size,
        "final_cells": model.n_cells, "final_particles": model.n_particles,
        "remesh_failures": remesh_failures if scene.remesh is not None else None,
        "remesh_fallbacks": remesh_fallbacks if scene.remesh is not None else None,
        "remesh_rollbacks": remesh_rollbacks if scene.remesh is not None else None,
        "penalty_continuations": continued if scene.solver.penalty_continuation else None,
        "wall_time": wall, "wall_time_phases": {p: timers[p] for p in phases},
        "final": {k: v for k, v in last.items() if k not in ("residual_history",)},
        "python": platform.python_version(),
        "initial_kinetic_energy": initial["initial_kinetic_energy"], "h_min": initial["h_min"],
        "steady": _steady_forces(rows, [f"F{c}_{t.name}" for t in scene.tools for c in ("c", "f")]),
    }
    folder.write_summary(summary)
    if progress and comm.rank == 0 and status == "completed":
        log.info(f"pfemx: done, {step} steps, {total_newton} Newton iterations, {control.total_cutbacks} "
                 f"cutbacks, {wall:.2f} s (assembly {timers['assembly']:.2f} s, solve {timers['solve']:.2f} s)"
                 + (f"; results in {out}" if out is not None else ""))
    hist = {c: np.array([r.get(c, np.nan) for r in rows], dtype=float) for c in columns}
    return Result(hist, summary, out, rows)
