"""The driver: compose the effects a scene declares and run the (pseudo-)time loop.

One step (seed §2.1): set the prescribed increments, predict, solve the step with SNES on
the mesh of the last converged state, and on success commit (history update, particles
move), measure (reactions, probes, energy) and write. On failure the step is cut back
(:class:`~pfemx.solver.StepControl`); when no cutback is left the run stops cleanly, with
``history.csv``, ``fields.pvd`` and ``summary.json`` holding everything up to the last
converged step: status "limit reached" when an effect's load path shows the structure at a limit
load (:meth:`Model.limit`), else "failed".
"""

from __future__ import annotations

import dataclasses
import gc
import logging
import platform
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import __version__
from ._dolfinx import MPI
from .effects import Mechanics
from .geometry import Body, create_body
from .interrupt import Interrupted, StopOnSignal
from .io import FieldSeries, HistoryWriter
from .io.rundir import RunFolder
from .model import PHASES, Model, von_mises
from .parallel import collective
from .remesh import RemeshCriteria, RemeshError, remesh_with_fallbacks
from .remesh.adapter import distribute_cloud, gather_cloud
from .remesh.pipeline import FALLBACK_HOW
from .scene import Scene, SceneError
from .scene.errors import printable
from .solver import StepControl, StepFailure

__all__ = ["LIMIT_REACHED", "PHASES", "Model", "Result", "regenerate", "run"]

#: summary status of a run that stopped at a limit load of the structure
LIMIT_REACHED = "limit reached"

_Model = Model  # the name the tests and bench scripts used

#: a full garbage collection after every GC_EVERY-th freed mesh (see Simulation.accept)
GC_EVERY = 8
log = logging.getLogger("pfemx")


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

    @property
    def limit_reached(self) -> bool:
        """True when the run stopped at a limit load (``summary["limit"]`` holds the load factor)."""
        return self.summary["status"] == LIMIT_REACHED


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
    """Mean cell diameter (longest edge of a tetrahedron or triangle) over the whole mesh [mm]."""
    nv = msh.topology.dim + 1
    n = msh.topology.index_map(nv - 1).size_local
    x = msh.geometry.x[msh.geometry.dofmaps[0][:n, :nv]]  # (cells, vertices, 3)
    i, j = np.triu_indices(nv, 1)
    h = np.linalg.norm(x[:, i] - x[:, j], axis=2).max(axis=1) if n else np.zeros(0)
    total, count = msh.comm.allreduce(np.array([float(h.sum()), float(n)]), op=MPI.SUM)
    return total / max(count, 1.0)


class _Probes:
    """Particles nearest to given points at t = 0, followed through the run by their persistent
    id (particles are the nodes; a regeneration keeps them: they are marked fixed)."""

    def __init__(self, mech: Mechanics, probes: dict[str, tuple[float, float, float]], source: str | None = None,
                 items=None):
        if items is not None:  # a restart: the particles chosen at t = 0
            self.items = [(name, int(pid), float(dist)) for name, pid, dist in items]
            return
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
            pid = comm.bcast(int(mech.node_ids[i]) if comm.rank == owner else None, root=owner)
            if best > h_mean:  # the same on every rank (both allreduced): all raise together
                raise SceneError(f"output.probes.{name}", f"the point {list(p)} is {best:.4g} mm from the nearest "
                                 f"particle, farther than the mean element size {h_mean:.4g} mm: it is not on the "
                                 "body", source=source)
            self.items.append((name, pid, best))

    @property
    def ids(self) -> np.ndarray:
        """Persistent particle ids of the probes."""
        return np.array([pid for _, pid, _ in self.items], dtype=np.int64)

    def values(self, mech: Mechanics) -> dict[str, float]:
        comm = mech.mesh.comm
        n_owned = mech.mesh.geometry.index_map().size_local
        U = mech.nodal_u(mech.U.x.array)
        s = mech.scalar_nodal()
        out = {}
        for name, pid, _ in self.items:
            v = np.zeros(5)
            hit = np.flatnonzero(mech.node_ids[:n_owned] == pid)
            if len(hit):
                i = hit[0]
                v[: mech.gdim], v[4] = U[i], 1.0
                if s is not None:
                    v[3] = s[i]
            v = comm.allreduce(v, op=MPI.SUM)  # exactly one rank owns the particle
            out[f"{name}_ux"], out[f"{name}_uy"], out[f"{name}_uz"] = map(float, v[:3])
            if s is not None:
                out[f"{name}_{mech.scalar_name}"] = float(v[3])
        return out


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
        alpha=r.alpha, transfer=r.transfer, size=_size_field(r, h_mean), zz_field=r.zz_field,
        zz_tolerance=r.zz_tolerance, coarsen=r.coarsen)


def _size_field(r, h_mean: float):
    """The size field of ``[remesh]`` (None when neither ``size_edge`` nor ``size_zone`` is given);
    ``size_far`` defaults to the regeneration's h_max."""
    from .remesh.sizing import SizeField

    if r.size_edge is None and r.size_zone is None:
        return None
    far = r.size_far if r.size_far is not None else (r.h_max if r.h_max is not None else r.h_factor * h_mean)
    return SizeField(edge=r.size_edge, far=far, slope=r.size_slope, grading=r.size_grading, zone=r.size_zone,
                     work=r.size_work, profile=r.size_profile, band=r.size_band)


def regenerate(model: Model, criteria: RemeshCriteria | None, fixed_ids: np.ndarray | None = None,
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
    obstacles = model.obstacles()
    if criteria is not None and obstacles:  # new particles start outside the tools
        criteria = dataclasses.replace(criteria, obstacles=obstacles)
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
    new_model = rebuild(model, new if comm.rank == 0 else None, keep_old=keep_old)
    if criteria is not None:  # an unchanged mesh keeps its balanced acceleration exactly
        new_model.regenerated()
    return new_model, report


def model_from_cloud(scene: Scene, comm, cloud, timers: dict, *, h_min: float | None, memo: dict,
                     force_scale: float, kernels=None) -> Model:
    """A model on the mesh of ``cloud`` (on rank 0, None elsewhere) carrying its state, with the
    scalars ``memo`` of the effects (:meth:`Model.memo`), the solver's force scale and the run's
    compiled ``kernels`` (:class:`pfemx.jit.Kernels`; a new set when None)."""
    local = distribute_cloud(comm, cloud)
    regions = {name: local.nodal[f"region:{name}"] > 0.5 for name in scene.regions}
    body = Body(local.mesh, node_ids=local.ids, node_regions=regions)
    model = Model(scene, body, timers, state=local, h_min=h_min, kernels=kernels)
    model.restore(memo, force_scale=force_scale)  # e.g. the tools stay where the step left them
    return model


def rebuild(model: Model, cloud, *, keep_old: bool = False) -> Model:
    """The model of ``cloud`` (rank 0) in place of ``model`` (destroyed unless ``keep_old``)."""
    h_min, memo, force_scale = model.h_min, model.memo(), model.solver.force_scale
    if not keep_old:
        model.destroy()
    return model_from_cloud(model.scene, model.comm, cloud, model.timers, h_min=h_min, memo=memo,
                            force_scale=force_scale, kernels=model.kernels)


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


def _plain(row: dict | None) -> dict | None:
    """A history row without its arrays (JSON-able)."""
    return None if row is None else {k: v for k, v in row.items() if k != "residual_history"}


class LimitPassed(RuntimeError):
    """An arc-length run has reached a limit load with a converged step: it ends there."""


class _Run:
    """One run's bookkeeping around the model of the current mesh: step control, counters, the model
    before the last regeneration (until a step converges on the new one), history and fields."""

    def __init__(self, scene: Scene, out: Path | None, comm, progress: bool, resume: tuple | None = None):
        """``resume``: (cloud on rank 0 / None, state) of a checkpoint (:mod:`pfemx.io.checkpoint`)."""
        self.wall0 = time.perf_counter()
        self.scene, self.out, self.comm, self.progress = scene, out, comm, progress
        self.timers = timers = dict.fromkeys(PHASES + ("remesh",), 0.0)  # shared by every model of the run
        st = resume[1] if resume is not None else None
        if st is None:
            model = Model(scene, create_body(comm, scene.geometry, scene.base_dir), timers)
        else:
            model = model_from_cloud(scene, comm, resume[0], timers, h_min=st["h_min"], memo=st["memo"],
                                     force_scale=st["force_scale"])
            timers.update(st["timers"])
        self.model = model
        timers.update({p: 0.0 for p in model.phases if p not in timers})
        self.phases = model.phases + (("remesh",) if scene.remesh is not None else ())
        self.probes = _Probes(model.mech, scene.output.probes, scene.source, items=st and st["probes"])
        if st is None:
            self.initial = {"cells": model.n_cells, "particles": model.n_particles, "dofs": model.n_dofs,
                            "spaces": sorted(k for k, v in model.registry.items() if hasattr(v, "mesh")),
                            "forms": model.forms_built + (["remesh"] if scene.remesh is not None else []),
                            "h_min": model.h_min, "volume": model.integral(model.volume_form),
                            "initial_kinetic_energy": None, "effects": model.effect_names()} | model.summary()
            self.h_mean = self._mean_size() if scene.remesh is not None else None
            self.fixed_ids = self._fixed_ids()
        else:
            self.initial, self.h_mean = st["initial"], st["h_mean"]
            self.fixed_ids = np.asarray(st["fixed_ids"], dtype=np.int64)
        self.criteria = (_criteria(scene, self.h_mean, "ep" in model.state()[1])  # a plastic history to follow
                         if scene.remesh is not None else None)
        self.columns = (["step", "time", "dt", "newton_iterations", "residual", "cutbacks"]
                        + [f"R_{name}_{c}" for name in scene.output.reactions for c in "xyz"]
                        + list(self.probes.values(model.mech)) + ["strain_energy", "volume", "sigma1_max",
                                                                  "von_mises_max"] + model.columns()
                        + (["particles", "cells", "inserted", "removed"] if scene.remesh is not None else [])
                        + [f"t_{p}" for p in self.phases] + ["t_step"])
        self.history = (collective(comm, HistoryWriter, out / "history.csv", self.columns, comm.rank)
                        if out is not None else None)
        self.series = FieldSeries(out, comm) if (out is not None and scene.output.fields) else None
        self.rows: list[dict] = []
        self.control = StepControl(scene.time)
        self.status, self.message = "completed", ""
        self.limit = None  # the limit load reached (summary "limit"), when the run ends on one
        self.arc_ds = None  # arc-length control: the arc of a step time.dt [mm] (from the first step)
        self.step, self.dt_prev, self.newton = 0, None, 0
        self.counts = dict.fromkeys(self._COUNTS, 0)
        # the Jacobians of the mechanics' Newton solves: factored, solved on a kept factorization,
        # kept but factored after all (solver.reuse_factorization), and solved on a double LU
        # where the single one failed (solver.lu_precision; summary.json)
        self.lu = dict.fromkeys(self._LU, 0)
        self.continued = self.soft_left = 0  # steps that start with the penalty continuation
        self.fallback = None  # the model before the last regeneration
        self._regenerated = (0, 0)  # (inserted, removed) by the regeneration that made the current model
        self._undone = (0, 0)  # (inserted, removed) by a rollback since the last row
        self._freed = 0  # models freed after a regeneration (for the periodic gc.collect)
        self.last_checkpoint, self.wall_before = 0, 0.0
        if st is not None:
            self._resume(st)
        elif self.series is not None:
            S0 = model.cell_stress()
            model.write_fields(self.series, 0, self.control.t, S0, von_mises(S0))
        self.log(f"pfemx {printable(scene.title)}: {scene.formulation.type} ({scene.formulation.kinematics}), "
                 f"{self.initial['cells']} {'tets' if scene.geometry.dimension == 3 else 'triangles'}, "
                 f"{self.initial['particles']} particles, {self.initial['dofs']} "
                 f"dofs, {comm.size} rank(s), effects: {', '.join(self.initial['effects'])}"
                 + (f"; resumed at step {self.step}, t = {self.control.t:.6g}" if st is not None else ""))

    # ---------------------------------------------------------------- checkpoints
    _COUNTERS = ("step", "dt_prev", "newton", "counts", "continued", "soft_left", "lu")
    _COUNTS = ("remesh_failures", "remesh_rollbacks", "remesh_fallbacks", "symmetry_joined")  # summary.json
    _LU = ("factored", "kept", "kept_then_factored", "in_double")  # summary.json lu_factorizations

    def _resume(self, st: dict) -> None:
        """Continue from a checkpoint's state: counters, step control, history rows, field series."""
        for k in self._COUNTERS:
            setattr(self, k, st.get(k, getattr(self, k)))  # a checkpoint may predate a counter
        self.counts = {**dict.fromkeys(self._COUNTS, 0), **self.counts}  # a checkpoint may predate a counter
        self.lu = {**dict.fromkeys(self._LU, 0), **self.lu}
        c = st["control"]
        self.control.t, self.control.dt = c["t"], c["dt"]
        self.control.consecutive_cutbacks, self.control.total_cutbacks = c["consecutive"], c["total"]
        self.rows, self.last_checkpoint, self.wall_before = st["rows"], self.step, st["wall_time"]
        self.arc_ds = st.get("arc_ds")
        if st["columns"] != self.columns:
            raise ValueError("the checkpoint's history columns differ from this scene's")
        if self.history is not None:
            for row in self.rows:
                self.history.write(row)
        if self.series is not None:
            self.series.resume([tuple(e) for e in st["fields"]])
        if st["pending"] is not None:  # the checkpointed step's regeneration and row
            self.finish(st["pending"], dict(self.timers), time.perf_counter())

    def _checkpoint_state(self, wall: float) -> dict:
        c = self.control
        return {k: getattr(self, k) for k in self._COUNTERS} | {
            "scene": self.scene.raw, "columns": self.columns, "initial": self.initial, "h_mean": self.h_mean,
            "fixed_ids": self.fixed_ids, "probes": self.probes.items, "h_min": self.model.h_min,
            "memo": self.model.memo(), "force_scale": self.model.solver.force_scale, "arc_ds": self.arc_ds,
            "control": {"t": c.t, "dt": c.dt, "consecutive": c.consecutive_cutbacks, "total": c.total_cutbacks},
            "rows": [_plain(r) for r in self.rows],
            "fields": self.series.entries if self.series is not None else [], "timers": self.timers,
            "wall_time": self.wall_before + wall}

    def checkpoint(self, wall: float, *, rebuild_model: bool, pending: dict | None = None) -> None:
        """Write the checkpoint of the converged state (collective). With ``rebuild_model`` the run
        continues on the model rebuilt from the cloud just written, as a restart from it would:
        the continued and a resumed run take the same path to the last bit. ``pending``: the
        history row of the step just committed, which the regeneration still has to complete."""
        from .io.checkpoint import write_checkpoint

        model, comm = self.model, self.comm
        nodal, cells = model.state()
        cloud = gather_cloud(model.mech.mesh, model.mech.node_ids, nodal, cells, self.fixed_ids)
        error = None
        if comm.rank == 0:
            try:
                write_checkpoint(self.out, cloud, self._checkpoint_state(wall) | {"pending": _plain(pending)})
            except OSError as err:
                error = f"{type(err).__name__}: {err}"
        error = comm.bcast(error, root=0)
        if error is not None:
            raise OSError(f"checkpoint not written ({error})")
        self.last_checkpoint = self.step
        if rebuild_model:
            self.model = rebuild(model, cloud)

    def checkpoint_due(self) -> bool:
        """Every ``output.checkpoint`` steps, after the step's commit and before its regeneration."""
        every = self.scene.output.checkpoint
        return (self.out is not None and every > 0 and self.step - self.last_checkpoint >= every
                and not self.control.finished)

    def log(self, text: str, level=logging.INFO):
        if self.progress and self.comm.rank == 0:
            log.log(level, text)

    def _mean_size(self) -> float:
        """Mean local element size of the initial mesh [mm] (the regeneration's default h_max)."""
        from .remesh.particles import local_size

        m = self.model
        cloud = gather_cloud(m.mech.mesh, m.mech.node_ids, {}, {})
        return self.comm.bcast(float(local_size(cloud.x, cloud.cells).mean()) if self.comm.rank == 0 else None)

    def _fixed_ids(self) -> np.ndarray:
        """Probes and point regions: particles that every regeneration must keep."""
        mech, ids = self.model.mech, [self.probes.ids]
        for name, r in self.scene.regions.items():
            if r.kind == "point":
                own = mech.node_regions[name][: mech.mesh.geometry.index_map().size_local]
                ids += self.comm.allgather(mech.node_ids[: len(own)][own])
        return np.concatenate(ids)

    # ---------------------------------------------------------------- one step
    def advance(self) -> None:
        """One attempt at the next step: accepted (committed, measured, written, the domain
        regenerated when due) or rejected and cut back. With ``time.control = "arc_length"`` the
        step's load factor is an unknown (:meth:`advance_arc`)."""
        if self.scene.time.control == "arc_length":
            self.advance_arc()
            return
        model, control, timers = self.model, self.control, self.timers
        step_t0, before = time.perf_counter(), dict(timers)
        dt = control.propose()
        t_new = control.t + dt
        model.begin_step(t_new, dt)
        backup = model.mech.w.x.array.copy()
        model.predict(dt, self.dt_prev)
        soft_first = self.soft_left > 0
        res, used = self._solve(model, soft_first)
        self.continued += used and res.converged
        self.soft_left = max(self.soft_left - 1, 0) if soft_first else (SOFT_STEPS if used else 0)
        why = res.failure()
        why = why or model.judge(dt)  # a converged step may still be too large for accuracy
        if why is not None:
            model.mech.w.x.array[:] = backup
            model.mech.w.x.scatter_forward()
            self.reject(dt, why)
            return
        self.accept(t_new, dt, dt, res.iterations, res.residuals, before, step_t0)

    def accept(self, t_new: float, dt: float, dt_control: float, iterations: int, residuals: np.ndarray,
               before: dict, step_t0: float) -> None:
        """The converged step to ``t_new`` (Δt = ``dt`` [s]; ``dt_control`` the step control's): commit,
        measure, write, regenerate when due."""
        model, control = self.model, self.control
        if self.fallback is not None:  # the regenerated mesh carried a step: the old one is not needed
            self.fallback.destroy()
            self.fallback = None
            # The old mesh and its spaces sit in reference cycles, and each of their index maps
            # holds MPI communicators: left to the cyclic collector's own passes, up to 16 dead
            # meshes piled up, and a long run on 2 ranks exhausted MPICH's 2 048 communicators
            # (seed_plane.toml, step 277). Collect every GC_EVERY freed meshes, at the same step
            # on every rank (a full pass costs about 0.1 s: every step would be 14 % of the plane cut).
            self._freed += 1
            if self._freed % GC_EVERY == 0:
                gc.collect()
        self.step += 1
        self.newton += iterations
        row = {"step": self.step, "time": t_new, "dt": dt, "newton_iterations": iterations,
               "residual": float(residuals[-1]) if residuals.size else 0.0,
               "cutbacks": control.consecutive_cutbacks}
        row.update(model.commit(t_new, dt_control))
        control.accept(dt_control, iterations)
        if self.scene.time.control == "arc_length":  # the time the load factor reached, not t + Δt of the control
            control.t = t_new
        self.dt_prev = dt_control
        row.update(self.probes.values(model.mech))
        measures, S, vm = model.measure()
        row.update(measures)
        row["residual_history"] = residuals
        interval = self.scene.output.interval
        if self.series is not None and ((interval > 0 and self.step % interval == 0) or control.finished):
            model.write_fields(self.series, self.step, t_new, S, vm)
        if self.checkpoint_due():  # before the regeneration: the mesh just carried the step
            self.checkpoint(time.perf_counter() - self.wall0, rebuild_model=True, pending=row)
        self.finish(row, before, step_t0)

    def advance_arc(self) -> None:
        """One arc-length step (:func:`~pfemx.solver.arclength.arc_length_step`): the arc is Δs =
        Δs₁ · Δt/time.dt, Δt the step control's step (cut back and grown as for load control) and Δs₁
        the arc of a load step time.dt along the initial tangent. The time reached is
        t = start + λ (end − start). A step that would pass ``end`` is taken load-controlled to land
        on it; a converged step whose stiffness parameter shows a limit load ends the run there
        (:class:`LimitPassed`)."""
        from .solver.arclength import arc_length_step

        model, control, timers, ts = self.model, self.control, self.timers, self.scene.time
        mech = model.mech
        step_t0, before = time.perf_counter(), dict(timers)
        span = ts.end - ts.start
        dt = control.propose()
        lam0 = (control.t - ts.start) / span
        n_owned = mech.W.dofmap.index_map.size_local * mech.W.dofmap.index_map_bs
        owned = mech.u_map < n_owned
        backup = mech.w.x.array.copy()
        mech.predict(dt, None)  # Δu = 0: the arc step predicts along its tangent
        res = arc_length_step(model.solver, lambda lam: model.begin_step(ts.start + lam * span, dt), lam0,
                              ds=None if self.arc_ds is None else self.arc_ds * dt / ts.dt,
                              dlam_first=dt / span, u_dofs=mech.u_map[owned],
                              previous=mech.du_prev[owned] if self.step else None)
        lam = lam0 + res.dlam
        why = None if res.converged else f"arc-length Newton: {res.why}"
        if why is None and lam > 1.0:  # past the end of the load: land on it load-controlled
            mech.w.x.array[:] = backup
            mech.w.x.scatter_forward()
            self.arc_ds = self.arc_ds if self.arc_ds is not None else res.ds * ts.dt / dt
            self._land(lam0, before, step_t0)
            return
        why = why or model.judge(dt)
        if why is not None:
            mech.w.x.array[:] = backup
            mech.w.x.scatter_forward()
            self.reject(dt, why)
            return
        if self.arc_ds is None:
            self.arc_ds = res.ds * ts.dt / dt
        t_new = ts.start + lam * span
        self.accept(t_new, t_new - control.t, dt, res.iterations, res.residuals, before, step_t0)
        if model.limit() is not None:
            raise LimitPassed(f"the load factor stopped rising at {lam:.6g} (arc-length control)")

    def _solve(self, model: Model, soft_first: bool):
        """``model.solve``, counting its factorizations (``self.lu``)."""
        s = model.solver
        before = (s.factorizations, s.reuses, s.refactored, s.in_double)
        out = model.solve(soft_first)
        for k, b, a in zip(self.lu, before, (s.factorizations, s.reuses, s.refactored, s.in_double), strict=True):
            self.lu[k] += a - b
        return out

    def _land(self, lam0: float, before: dict, step_t0: float) -> None:
        """The last step of an arc-length run, load-controlled from λ₀ to 1 (t = end)."""
        model, control, ts = self.model, self.control, self.scene.time
        dt = ts.end - control.t
        model.begin_step(ts.end, dt)
        backup = model.mech.w.x.array.copy()
        model.predict(dt, None)
        res, _ = self._solve(model, False)
        why = res.failure()
        why = why or model.judge(dt)
        if why is not None:
            model.mech.w.x.array[:] = backup
            model.mech.w.x.scatter_forward()
            self.reject(min(control.dt, dt), why)
            return
        self.accept(ts.end, dt, dt, res.iterations, res.residuals, before, step_t0)

    def finish(self, row: dict, before: dict, step_t0: float) -> None:
        """The rest of an accepted step: the regeneration when due, wall times, the history row."""
        if self.scene.remesh is not None:
            row.update(self.regenerate_if_due())
        row.update({f"t_{p}": self.timers[p] - before[p] for p in self.phases}, t_step=time.perf_counter() - step_t0)
        self.rows.append(row)
        if self.history is not None:  # a full disk on rank 0 must not hang the others
            collective(self.comm, self.history.write, row)
        extra = f"  particles {row['particles']}" if self.scene.remesh is not None else ""
        self.log(f"step {self.step:4d}  t = {row['time']:.6g}  dt = {row['dt']:.3g}  newton "
                 f"{row['newton_iterations']:2d}  |R| = {row['residual']:.2e}{extra}")

    def write_last_fields(self) -> None:
        """A run that stops early writes the fields of its last converged step if the output
        interval skipped them: the state the history ends with must be viewable."""
        series = self.series
        if series is None or self.step == 0 or series.last_step == self.step:
            return
        try:
            S = self.model.cell_stress()
            self.model.write_fields(series, self.step, self.control.t, S, von_mises(S))
        except FloatingPointError as err:  # a NaN field is not written; the run's own message stays
            log.warning(f"pfemx: last fields not written: {err}")

    def reject(self, dt: float, why: str) -> None:
        """Cut the step back; when no cutback is left on a freshly regenerated mesh, go back to the
        mesh before the regeneration (its transferred state may be out of balance at any Δt)."""
        self.log(f"  step at t = {self.control.t:.6g} with dt = {dt:.3g} failed ({why}): cutting back")
        try:
            self.control.reject(dt, why)
        except StepFailure:
            if self.fallback is None:
                raise
            self.model.destroy()
            self.model, self.fallback = self.fallback, None
            self.control.consecutive_cutbacks, self.control.dt = 0, self.dt_prev or self.scene.time.dt
            self.counts["remesh_rollbacks"] += 1
            # the last row counted the regeneration this undoes: the next row counts its undoing (the
            # particles it inserted are removed again and the removed ones come back), so that every
            # row's particles are the last row's + inserted − removed
            ins, rem = self._regenerated
            self._undone = (self._undone[0] + rem, self._undone[1] + ins)
            self._regenerated = (0, 0)
            if self.comm.rank == 0:
                log.warning(f"pfemx: no step converges on the regenerated mesh at t = {self.control.t:.6g}; "
                            "back to the mesh before the regeneration")

    def regenerate_if_due(self) -> dict[str, int]:
        """Box 1: regenerate the domain for the next step every ``remesh.every`` steps."""
        out = {"inserted": self._undone[0], "removed": self._undone[1]}
        self._undone = (0, 0)
        if self.step % self.scene.remesh.every == 0 and not self.control.finished:
            t0 = time.perf_counter()
            old = self.model
            self.model, rep = regenerate(old, self.criteria, self.fixed_ids, keep_old=True)
            self.timers["remesh"] += time.perf_counter() - t0
            if self.model is not old:
                self.fallback = old
            if rep is None:
                self.counts["remesh_failures"] += 1
            else:
                out = {"inserted": out["inserted"] + rep.inserted, "removed": out["removed"] + rep.removed}
                self._regenerated = (rep.inserted, rep.removed)
                self.counts["remesh_fallbacks"] += rep.fallback is not None
                self.counts["symmetry_joined"] += self.model.mech.joined
                if self.model.mech.joined:
                    self.log(f"  {self.model.mech.joined} particle(s) reached a symmetry plane: the next step "
                             "puts them back on it")
        return out | {"particles": self.model.n_particles, "cells": self.model.n_cells}

    # ---------------------------------------------------------------- the end
    def judge_limit(self, failure: Exception) -> None:
        """No cutback left: "limit reached" when an effect's load path shows the structure at a limit
        load (:meth:`Model.limit`) at the last converged step; the load factor λ is the fraction of
        the time axis reached, (t − time.start)/(time.end − time.start) — of the final load, for
        loads proportional to t from 0 —, with the load and reaction columns of that step."""
        evidence = self.model.limit() if self.rows else None
        if evidence is None:
            return
        last, ts = self.rows[-1], self.scene.time
        lam = (last["time"] - ts.start) / (ts.end - ts.start)
        columns = self.model.load_columns() + [f"R_{n}_{c}" for n in self.scene.output.reactions for c in "xyz"]
        self.limit = {"load_factor": lam, "time": last["time"], "step": last["step"], **evidence,
                      "loads": {c: last[c] for c in columns if c in last}}
        self.status = LIMIT_REACHED
        self.message = (f"limit load reached at t = {last['time']:.6g} s, load factor {lam:.6g}: stiffness "
                        f"parameter {evidence['stiffness_parameter']:.3g} < time.limit_stiffness = "
                        f"{evidence['limit_stiffness']:g} at the last converged step; then {failure}")

    def close(self, destroy: bool = True) -> None:
        """Close the history; free the models' PETSc objects unless ``destroy`` is False."""
        if self.history is not None:
            self.history.close()
        if destroy:
            self.model.destroy()
            if self.fallback is not None:
                self.fallback.destroy()

    def summary(self, wall: float) -> dict:
        scene, model, control, initial = self.scene, self.model, self.control, self.initial
        remeshed = scene.remesh is not None
        last = self.rows[-1] if self.rows else {}
        return {
            "pfemx": __version__, "title": scene.title, "source": scene.source, "status": self.status,
            "message": self.message, "limit": self.limit, "time_reached": control.t, "end_time": scene.time.end,
            "steps": self.step,
            "cutbacks": control.total_cutbacks, "newton_iterations": self.newton,
            "formulation": scene.formulation.type, "kinematics": scene.formulation.kinematics,
            "effects": initial["effects"], "spaces": initial["spaces"],
            "fields": initial["fields"], "history_fields": initial["history_fields"],
            "forms": initial["forms"], "cells": initial["cells"], "particles": initial["particles"],
            "initial_volume": initial["volume"], "dofs": initial["dofs"], "ranks": self.comm.size,
            "final_cells": model.n_cells, "final_particles": model.n_particles,
            **{k: (v if remeshed else None) for k, v in self.counts.items()},
            "penalty_continuations": self.continued if scene.solver.penalty_continuation else None,
            "lu_factorizations": (dict(self.lu) if scene.solver.reuse_factorization > 0
                                  or scene.solver.lu_precision == "single" else None),
            "wall_time": wall, "wall_time_phases": {p: self.timers[p] for p in self.phases},
            "final": {k: v for k, v in last.items() if k != "residual_history"},
            "python": platform.python_version(),
            "initial_kinetic_energy": initial["initial_kinetic_energy"], "h_min": initial["h_min"],
            "steady": _steady_forces(self.rows, [f"F{c}_{t.name}" for t in scene.tools for c in ("c", "f")]),
        }


def run(scene: Scene, out: str | Path | None = None, *, comm=None, progress: bool = True,
        overwrite: bool = False, restart: bool = False) -> Result:
    """Run a scene; write results to ``out`` (none written when ``out`` is None).

    Args:
        scene: a validated scene (:func:`pfemx.load_scene`, or ``scene.replace(...)``).
        out: output folder; it receives ``history.csv``, ``summary.json``, ``fields.pvd``,
            ``checkpoint/`` (every ``output.checkpoint`` steps and at the end), the resolved
            ``scene.toml`` and ``run.json`` (:mod:`pfemx.io.rundir`); it is locked while the run lasts.
        comm: MPI communicator (``MPI.COMM_WORLD`` by default).
        progress: log one line per step on rank 0.
        overwrite: replace another run's results in ``out`` (refused otherwise).
        restart: continue from the last checkpoint in ``out`` (on any number of ranks); the scene
            may differ from the checkpoint's only in ``[time]``, ``[solver]``, ``[output]`` and the
            title (:func:`restart_scene_check`).

    Returns:
        :class:`Result` with the history as arrays. A run that fails after every cutback
        returns with ``summary["status"] == "failed"`` and the reason in ``summary["message"]``,
        or, when its surface loads' path shows a limit load there, with ``"limit reached"`` and
        ``summary["limit"]`` (load factor, stiffness parameter, the loads of the last step);
        one stopped by SIGINT/SIGTERM after a whole step with ``"interrupted"`` (and
        ``summary["signal"]``).

    Raises:
        pfemx.io.rundir.OutputError: the output folder cannot be used (on every rank).
        OSError: writing failed (on every rank; ``summary.json`` says "failed" if still writable).
    """
    comm = MPI.COMM_WORLD if comm is None else comm
    if progress and comm.rank == 0:
        _ensure_progress_handler()
    # everything the run does sits between open() and close(): a crash on any rank leaves a
    # "failed" summary, never the "running" one or a previous run's
    folder = RunFolder(out, comm, overwrite=overwrite, resume=restart)
    folder.open(scene)  # collective
    try:
        with StopOnSignal() as stop:
            return _run(scene, folder, comm, progress, stop, restart)
    except KeyboardInterrupt as err:  # InterruptedNow (a second signal), or Python's own SIGINT handler
        name = signal.Signals(getattr(err, "signum", int(signal.SIGINT))).name
        folder.write_failure(f"interrupted by {name}", status="interrupted", signal=name)
        raise
    except BaseException as err:
        folder.write_failure(f"{type(err).__name__}: {err}".splitlines()[0])
        raise
    finally:
        folder.close()


def _run(scene: Scene, folder: RunFolder, comm, progress: bool, stop: StopOnSignal, restart: bool) -> Result:
    """The body of :func:`run` inside its open output folder and signal handlers."""
    wall0 = time.perf_counter()
    out = folder.out
    r = _Run(scene, out, comm, progress, resume=_read_restart(scene, out, comm) if restart else None)
    signum = 0
    try:
        try:
            while not r.control.finished:
                stop.check(comm)  # a signal stops the run here, after the last step's writes (all ranks)
                r.advance()
        except (StepFailure, Interrupted, LimitPassed) as err:  # the model holds the last converged state
            r.status = "interrupted" if isinstance(err, Interrupted) else "failed"
            r.message, signum = str(err), getattr(err, "signum", 0)
            if not isinstance(err, Interrupted):
                r.judge_limit(err)
            r.log(f"pfemx: run stopped: {r.message}", logging.INFO if r.limit else logging.ERROR)
            r.write_last_fields()
        if out is not None:  # resumable: at the end, after a failure, after an interrupt
            r.checkpoint(time.perf_counter() - r.wall0, rebuild_model=False)
    except FloatingPointError as err:  # the heat equation failed after the mechanics committed
        r.status, r.message = "failed", str(err)
        r.log(f"pfemx: run stopped: {r.message}", logging.ERROR)
    except BaseException:
        # another rank may be anywhere: PETSc's destroys are collective (MUMPS ends in a collective
        # call), so on several ranks the error goes up without them, to the job's abort
        r.close(destroy=comm.size == 1)
        raise
    r.close()
    summary = ({"signal": signal.Signals(signum).name} if r.status == "interrupted" else {}) | r.summary(
        time.perf_counter() - wall0)
    folder.write_summary(summary)
    if r.status == "completed":
        t = r.timers
        r.log(f"pfemx: done, {r.step} steps, {r.newton} Newton iterations, {r.control.total_cutbacks} cutbacks, "
              f"{summary['wall_time']:.2f} s (assembly {t['assembly']:.2f} s, solve {t['solve']:.2f} s)"
              + (f"; results in {out}" if out is not None else ""))
    hist = {c: np.array([row.get(c, np.nan) for row in r.rows], dtype=float) for c in r.columns}
    return Result(hist, summary, out, r.rows)


#: the tables a restart may change (step control, solver settings, output) besides the title
RESTART_MAY_CHANGE = ("title", "time", "solver", "output", "study")


def restart_scene_check(scene: Scene, saved: dict) -> None:
    """Refuse a restart whose scene differs from the checkpoint's outside :data:`RESTART_MAY_CHANGE`
    (a :class:`~pfemx.scene.SceneError` naming the first key that differs)."""
    from .scene import SceneError

    def diff(a, b, path=""):
        if isinstance(a, dict) and isinstance(b, dict):
            for k in sorted(set(a) | set(b)):
                if not path and k in RESTART_MAY_CHANGE:
                    continue
                found = diff(a.get(k), b.get(k), f"{path}.{k}" if path else k)
                if found:
                    return found
            return None
        return path if a != b else None

    key = diff(scene.raw, saved)
    if key is not None:
        raise SceneError(key, "differs from the checkpoint's scene; a restart may change only "
                              + ", ".join(f"[{t}]" for t in RESTART_MAY_CHANGE[1:]) + " and the title")


def _read_restart(scene: Scene, out: Path | None, comm):
    """(cloud on rank 0, state on every rank) of the last checkpoint in ``out``."""
    from .io.checkpoint import read_checkpoint
    from .scene import SceneError

    if out is None:
        raise SceneError("restart", "needs the output folder of the run to continue")
    cloud, state, error = None, None, None
    if comm.rank == 0:
        try:
            cloud, state = read_checkpoint(out)
            restart_scene_check(scene, state.pop("scene"))
        except SceneError as err:
            error = err
        except (OSError, ValueError) as err:  # no or an unreadable checkpoint
            error = SceneError("restart", str(err))
    error = comm.bcast(error, root=0)
    if error is not None:
        raise error
    return cloud, comm.bcast(state, root=0)
