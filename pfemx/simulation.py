"""The driver: compose the effects a scene declares and run the (pseudo-)time loop.

One step (seed §2.1): set the prescribed increments, predict, solve the step with SNES on
the mesh of the last converged state, and on success commit (history update, particles
move), measure (reactions, probes, energy) and write. On failure the step is cut back
(:class:`~pfemx.solver.StepControl`); when no cutback is left the run stops cleanly, with
``history.csv``, ``fields.pvd`` and ``summary.json`` holding everything up to the last
converged step.
"""

from __future__ import annotations

import json
import logging
import platform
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
from .forms.kinematics import volumetric_kirchhoff
from .geometry import create_body
from .io import FieldSeries, HistoryWriter
from .scene import Scene
from .solver import StepControl, StepFailure, StepSolver
from .solver.snes import reason_name

__all__ = ["Result", "run"]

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


class _Probes:
    """Particles nearest to given points at t = 0, followed through the run (particles = nodes)."""

    def __init__(self, mech: Mechanics, probes: dict[str, tuple[float, float, float]]):
        comm = mech.mesh.comm
        x = mech.mesh.geometry.x
        n_owned = mech.mesh.geometry.index_map().size_local
        self.mech, self.items = mech, []
        for name, p in probes.items():
            d = np.linalg.norm(x[:n_owned] - np.asarray(p), axis=1)
            i = int(np.argmin(d)) if n_owned else -1
            dist = float(d[i]) if n_owned else np.inf
            best, owner = comm.allreduce((dist, comm.rank), op=MPI.MINLOC)
            self.items.append((name, owner, i if comm.rank == owner else -1, best))

    def values(self) -> dict[str, float]:
        comm = self.mech.mesh.comm
        U = self.mech.nodal(self.mech.U.x.array, 3)
        s = self.mech.scalar_nodal()
        out = {}
        for name, owner, i, _ in self.items:
            v = np.zeros(4)
            if comm.rank == owner:
                v[:3] = U[i]
                if s is not None:
                    v[3] = s[i]
            v = comm.bcast(v, root=owner)
            out[f"{name}_ux"], out[f"{name}_uy"], out[f"{name}_uz"] = map(float, v[:3])
            if s is not None:
                out[f"{name}_{self.mech.scalar_name}"] = float(v[3])
        return out


def run(scene: Scene, out: str | Path | None = None, *, comm=None, progress: bool = True) -> Result:
    """Run a scene; write results to ``out`` (none written when ``out`` is None).

    Args:
        scene: a validated scene (:func:`pfemx.load_scene`, or ``scene.replace(...)``).
        out: output folder; it receives ``history.csv``, ``summary.json`` and ``fields.pvd``.
        comm: MPI communicator (``MPI.COMM_WORLD`` by default).
        progress: log one line per step on rank 0.

    Returns:
        :class:`Result` with the history as arrays. A run that fails after every cutback
        returns with ``summary["status"] == "failed"`` and the reason in ``summary["message"]``.
    """
    comm = MPI.COMM_WORLD if comm is None else comm
    if progress and comm.rank == 0:
        _ensure_progress_handler()
    wall0 = time.perf_counter()
    out = Path(out) if out is not None else None
    if out is not None and comm.rank == 0:
        out.mkdir(parents=True, exist_ok=True)
    comm.Barrier()

    # -- build only the declared effects -------------------------------------------------
    registry: dict = {}
    body = create_body(comm, scene.geometry, scene.base_dir)
    mech = Mechanics(scene, body, registry)
    plastic = None
    if "plasticity" in scene.effects:
        plastic = mech.plasticity = J2Plasticity(mech, registry)
    loads = SurfaceLoads(mech, registry) if "surface_loads" in scene.effects else None
    dynamics = None
    if "dynamics" in scene.effects:
        dynamics = mech.dynamics = Newmark(mech, registry)
    walls = Walls(mech, registry) if "contact" in scene.effects else None
    # last: the heat equation builds its form at once, which freezes the shared boundary tags
    thermal = None
    if "thermal" in scene.effects:
        thermal = Thermal(mech, registry)
        if thermal.thermal_pressure is not None:
            mech.tau_vol = volumetric_kirchhoff(mech.kappa, thermal.thermal_pressure)
        if plastic is not None:
            plastic.theta_cell = thermal.theta_cell
    F = mech.residual()
    for effect in (loads, dynamics, walls):
        if effect is not None:
            F = F + effect.residual()
    J = ufl.derivative(F, mech.w)
    forms_built = ["residual", "jacobian"] + (["surface_loads"] if loads is not None else [])
    if thermal is not None:
        forms_built += ["heat_residual", "heat_jacobian"]
    if dynamics is not None:
        forms_built += ["mass", "kinetic_energy"]
    if walls is not None:
        forms_built += ["contact"]
    phases = PHASES + (("thermal",) if thermal is not None else ())
    timers = dict.fromkeys(phases, 0.0)

    admissible = None
    if mech.kinematics == "finite":
        Q0 = fem.functionspace(mech.mesh, ("DG", 0))
        det_expr = fem.Expression(mech.step_jacobian_det(), Q0.element.interpolation_points)
        cells = np.arange(mech.mesh.topology.index_map(3).size_local, dtype=np.int32)

        def admissible():
            local = det_expr.eval(mech.mesh, cells)
            ok = bool(local.size == 0 or (np.all(np.isfinite(local)) and local.min() > 0.0))
            return bool(comm.allreduce(ok, op=MPI.LAND))

    solver = StepSolver(F, J, mech.w, mech.bcs, scene.solver, prefix=f"pfemx_{id(mech)}_",
                        timers=timers, admissible=admissible,
                        hooks=(plastic.update,) if plastic is not None else ())
    probes = _Probes(mech, scene.output.probes)
    reaction_dofs = {name: mech.region_dofs(name) for name in scene.output.reactions}
    energy_form = fem.form(mech.strain_energy())
    volume_form = fem.form(fem.Constant(mech.mesh, PETSc.ScalarType(1.0)) * mech.dx1)
    forms_built += ["strain_energy", "volume"]
    ncell_local = mech.mesh.topology.index_map(3).size_local
    cells_local = np.arange(ncell_local, dtype=np.int32)
    Qs = fem.functionspace(mech.mesh, ("DG", 0, (3, 3)))
    stress_expr = fem.Expression(mech.cauchy_now(), Qs.element.interpolation_points)
    forms_built.append("cauchy_stress")

    def cell_stress() -> np.ndarray:
        """Cauchy stress of the converged state per local cell, (cells, 3, 3) [MPa]."""
        return stress_expr.eval(mech.mesh, cells_local).reshape(-1, 3, 3)

    def stress_measures(S: np.ndarray) -> dict[str, float]:
        dev = S - np.trace(S, axis1=1, axis2=2)[:, None, None] / 3 * np.eye(3)
        vm = np.sqrt(1.5 * np.einsum("cij,cij->c", dev, dev))
        s1 = np.linalg.eigvalsh(0.5 * (S + S.transpose(0, 2, 1)))[:, -1]
        out = {"sigma1_max": comm.allreduce(float(s1.max()) if s1.size else -np.inf, op=MPI.MAX),
               "von_mises_max": comm.allreduce(float(vm.max()) if vm.size else -np.inf, op=MPI.MAX)}
        if plastic is not None:
            ep = plastic.ep_cells()
            out["ep_max"] = comm.allreduce(float(ep.max()) if ep.size else 0.0, op=MPI.MAX)
        if mech.J_n is not None:  # every element positively oriented: J > 0 (seed's promise 2)
            Jc = mech.J_n.x.array[mech.J_n.function_space.dofmap.list[:ncell_local, 0]]
            out["J_min"] = comm.allreduce(float(Jc.min()) if Jc.size else np.inf, op=MPI.MIN)
        if thermal is not None:
            out["theta_min"], out["theta_max"] = thermal.extremes()
            out["heat_content"] = thermal.heat_content()
        return out, vm

    n_cells = mech.mesh.topology.index_map(3).size_global
    n_particles = mech.mesh.topology.index_map(0).size_global
    n_dofs = mech.W.dofmap.index_map.size_global * mech.W.dofmap.index_map_bs

    columns = ["step", "time", "dt", "newton_iterations", "residual", "cutbacks"]
    for name in scene.output.reactions:
        columns += [f"R_{name}_x", f"R_{name}_y", f"R_{name}_z"]
    columns += list(probes.values())
    columns += ["strain_energy", "volume", "sigma1_max", "von_mises_max"]
    columns += ["J_min"] if mech.J_n is not None else []
    columns += (["ep_max", "plastic_work"] if plastic is not None else [])
    columns += ["theta_min", "theta_max", "heat_content"] if thermal else []
    columns += ["kinetic_energy"] if dynamics is not None else []
    columns += [f"F_{w.name}" for w in scene.walls] + (["penetration_max"] if walls is not None else [])
    columns += [f"t_{p}" for p in phases] + ["t_step"]
    history = HistoryWriter(out / "history.csv", columns, comm.rank) if out is not None else None
    series = FieldSeries(out, comm) if (out is not None and scene.output.fields) else None

    def reactions() -> dict[str, float]:
        vec = petsc.assemble_vector(solver.F)
        vec.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        arr = vec.getArray(readonly=True)
        # at equilibrium this vector holds the support reactions: the run's force scale
        solver.force_scale = max(solver.force_scale, vec.norm())
        res = {}
        for name, dofs in reaction_dofs.items():
            for c, d in zip("xyz", dofs):
                res[f"R_{name}_{c}"] = float(comm.allreduce(arr[d].sum(), op=MPI.SUM))
        vec.destroy()
        return res

    def integral(form) -> float:
        return float(comm.allreduce(fem.assemble_scalar(form), op=MPI.SUM))

    initial_volume = integral(volume_form)

    def write_fields(step: int, t: float, S: np.ndarray, vm: np.ndarray):
        t0 = time.perf_counter()
        m = mech.mesh
        pdata = {"u": mech.nodal(mech.U.x.array, 3)}
        if mech.scalar_name is not None:
            pdata[mech.scalar_name] = mech.scalar_nodal()
        if thermal is not None:
            pdata["theta"] = thermal.nodal()
        cdata = {"sigma": S.reshape(-1, 9), "von_mises": vm}
        if mech.J_n is not None:
            cdata["J"] = mech.J_n.x.array[mech.J_n.function_space.dofmap.list[:ncell_local, 0]]
        if plastic is not None:
            cdata["ep"] = plastic.ep_cells()
        series.write(step, t, m.geometry.x, m.geometry.dofmaps[0][:ncell_local], pdata, cdata)
        timers["output"] += time.perf_counter() - t0

    rows: list[dict] = []
    control = StepControl(scene.time)
    status, message = "completed", ""
    step, dt_prev, total_newton = 0, None, 0
    plastic_work = 0.0
    if series is not None:
        S0 = cell_stress()
        write_fields(0, control.t, S0, stress_measures(S0)[1])
    last = {}
    if progress and comm.rank == 0:
        log.info(f"pfemx {scene.title}: {scene.formulation.type} ({scene.formulation.kinematics}), "
                 f"{n_cells} tets, {n_particles} particles, {n_dofs} dofs, {comm.size} rank(s), "
                 f"effects: {', '.join(scene.effects)}")
    try:
        while not control.finished:
            step_t0 = time.perf_counter()
            before = dict(timers)
            dt = control.propose()
            t_new = control.t + dt
            mech.update_bcs(t_new, dt)
            if loads is not None:
                loads.update(t_new)
            backup = mech.w.x.array.copy()
            if plastic is not None:
                plastic.dt = dt
            if dynamics is not None:
                dynamics.dt.value = dt
            mech.predict(dt, dt_prev)
            res = solver.solve()
            if not res.converged:
                mech.w.x.array[:] = backup
                mech.w.x.scatter_forward()
                why = f"SNES {reason_name(res.reason)} after {res.iterations} iterations"
                if progress and comm.rank == 0:
                    log.info(f"  step at t = {control.t:.6g} with dt = {dt:.3g} failed ({why}): cutting back")
                control.reject(dt, why)
                continue
            step += 1
            total_newton += res.iterations
            row = {"step": step, "time": t_new, "dt": dt, "newton_iterations": res.iterations,
                   "residual": float(res.residuals[-1]) if res.residuals.size else 0.0,
                   "cutbacks": control.consecutive_cutbacks}
            row.update(reactions())
            if walls is not None:
                row.update(walls.forces())
            t0 = time.perf_counter()
            mech.commit(dt)
            timers["constitutive"] += time.perf_counter() - t0
            if thermal is not None:  # isothermal split: heat conduction on the configuration reached
                J_old = mech.J_n_old[thermal.cell_dofs]
                timers["thermal"] += thermal.step(t_new, dt, plastic.work if plastic is not None else None, J_old)
            control.accept(dt, res.iterations)
            dt_prev = dt
            row.update(probes.values())
            if plastic is not None:
                plastic_work += plastic.step_work()
                row["plastic_work"] = plastic_work
            if dynamics is not None:
                row["kinetic_energy"] = dynamics.kinetic_energy()
            if walls is not None:
                row["penetration_max"] = walls.penetration()
            S_cells = cell_stress()
            measures, vm_cells = stress_measures(S_cells)
            row.update(measures)
            row["strain_energy"] = integral(energy_form)
            row["volume"] = integral(volume_form)  # current volume [mm³] (the mesh moved)
            row["residual_history"] = res.residuals
            write_now = series is not None and scene.output.interval > 0 and step % scene.output.interval == 0
            if series is not None and (write_now or control.finished):
                write_fields(step, t_new, S_cells, vm_cells)
            for p in phases:
                row[f"t_{p}"] = timers[p] - before[p]
            row["t_step"] = time.perf_counter() - step_t0
            rows.append(row)
            last = row
            if history is not None:
                history.write(row)
            if progress and comm.rank == 0:
                log.info(f"step {step:4d}  t = {t_new:.6g}  dt = {dt:.3g}  newton {res.iterations:2d}  "
                         f"|R| = {row['residual']:.2e}")
    except (StepFailure, FloatingPointError) as err:  # FloatingPointError: the heat equation failed
        status, message = "failed", str(err)
        if progress and comm.rank == 0:
            log.error(f"pfemx: run stopped: {message}")
    finally:
        if history is not None:
            history.close()
        solver.destroy()
        if thermal is not None:
            thermal.destroy()

    wall = time.perf_counter() - wall0
    summary = {
        "pfemx": __version__, "title": scene.title, "source": scene.source, "status": status,
        "message": message, "time_reached": control.t, "end_time": scene.time.end, "steps": step,
        "cutbacks": control.total_cutbacks, "newton_iterations": total_newton,
        "formulation": scene.formulation.type, "kinematics": scene.formulation.kinematics,
        "effects": list(scene.effects), "spaces": sorted(k for k, v in registry.items() if hasattr(v, "mesh")),
        "fields": ["u"] + ([mech.scalar_name] if mech.scalar_name else []) + (["theta"] if thermal else []),
        "history_fields": [n for n in ("b_n", "J_n") if n in registry] + (["ep"] if plastic else []),
        "forms": forms_built, "cells": n_cells, "particles": n_particles, "initial_volume": initial_volume, "dofs": n_dofs, "ranks": comm.size,
        "wall_time": wall, "wall_time_phases": {p: timers[p] for p in phases},
        "final": {k: v for k, v in last.items() if k not in ("residual_history",)},
        "python": platform.python_version(),
        "initial_kinetic_energy": dynamics.initial_kinetic_energy if dynamics is not None else None,
        "h_min": walls.h_min if walls is not None else None,
    }
    if out is not None and comm.rank == 0:
        tmp = out / "summary.json.tmp"
        tmp.write_text(json.dumps(summary, indent=2, default=float))
        tmp.replace(out / "summary.json")
    if progress and comm.rank == 0 and status == "completed":
        log.info(f"pfemx: done, {step} steps, {total_newton} Newton iterations, {control.total_cutbacks} "
                 f"cutbacks, {wall:.2f} s (assembly {timers['assembly']:.2f} s, solve {timers['solve']:.2f} s)"
                 + (f"; results in {out}" if out is not None else ""))
    hist = {c: np.array([r.get(c, np.nan) for r in rows], dtype=float) for c in columns}
    return Result(hist, summary, out, rows)
