# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: light
# ---

# # Taylor impact of a copper bar (seed §4.2)
#
# **Objective.** A 32.4 mm × Ø6.4 mm copper bar hits a rigid frictionless wall at 227 m/s;
# after 80 µs the kinetic energy has been absorbed by plastic flow. Compare the final base
# (mushroom) radius and length with the seed (PFEM u–p 6.47 mm, u–φ 6.43 mm) and the literature
# band (6.99–7.24 mm; length 21.2–21.7 mm), and check the energy balance.
#
# **Model** (`taylor.toml`): quarter bar with symmetry planes x = 0, y = 0; finite-strain J2
# plasticity with linear hardening (σy 400 MPa, H 100 MPa), Neo-Hookean elasticity
# (E 117 GPa, ν 0.35), ρ 8930 kg/m³; implicit Newmark (average acceleration) with a consistent
# mass matrix; the impact face keeps zero normal displacement (frictionless wall), and a penalty
# wall catches lateral particles that fold onto it.
#
# **PFEM.** With `--remesh-every N` (default 5) the domain is regenerated every N steps
# (seed Box 1): particles inserted at the midpoint of the longest edge of elements longer than
# 1.5 × the initial mean edge, too-close interior particles removed, Laplacian smoothing where
# ēᵖ ≥ 0.5, constrained Delaunay reconnection with the boundary particles (symmetry walls
# included) kept, Gauss-point history by the scene's `remesh.transfer` (default "sampled": the
# volume-weighted, mass-conserving average over the old elements a new one overlaps;
# `--transfer closest` restores the seed's closest-element rule). `--remesh-every 0` runs on the initial
# mesh (the elements at the impact corner then distort, which costs step cutbacks). With
# remeshing the demo uses a slightly dissipative Newmark (γ = 0.6, β = (γ + ½)²/4). With the
# closest-element transfer and γ = ½ the energy balance drifted upward (+2 % per 10 µs) and a
# folded-rim element collapsed at ≈ 36 µs. The sampled transfer removes the drift (γ = ½:
# within 0.5 % up to 37 µs), but the γ = ½ run still stops at 37.7 µs (Newton), so γ = 0.6
# stays the default: u–p and u–φ complete, also with β perturbed by 5·10⁻¹⁷.
#
# Measured results (radius, length, energy K + W + Dᵖ against the analytic 239.6 J, steps,
# wall time) for each transfer rule and Newmark setting: docs/results.md, Taylor section.
#
# Run: `python demos/taylor/run_taylor.py --out results/taylor [--size 0.8] [--remesh-every 5]
# [--formulations u-p] [--transfer sampled|nodal|closest] [--gamma 0.5] [--beta 0.30250000000000005]`.

# +
import argparse
import time
from pathlib import Path

import numpy as np

import pfemx

HERE = Path(__file__).resolve().parent
R0, L0 = 3.2, 32.4  # mm
KE0 = 0.5 * 8.93e-9 * 227e3**2 * np.pi * R0**2 * L0  # full bar [N·mm] (= 239.6 J)
PUBLISHED = [("seed PFEM u-p", 6.47, None), ("seed PFEM u-phi", 6.43, None),
             ("literature (2D axisym. / 3D)", "6.99–7.24", "21.2–21.7")]


def run_case(formulation: str, size: float = 1.2, end: float = 8e-5, out: Path | None = None,
             progress: bool = False, remesh_every: int = 0, dt: float | None = None,
             gamma: float | None = None, transfer: str | None = None, beta: float | None = None,
             changes: dict | None = None) -> dict:
    """One Taylor run (remeshing every ``remesh_every`` steps, 0: never); returns radius/length
    histories, energies, particle counts and the final state. ``transfer``: the Gauss-point
    history rule of the regeneration (``remesh.transfer``); ``beta``: Newmark β instead of
    (γ + ½)²/4; ``changes``: further dotted scene keys."""
    from mpi4py import MPI

    extra = dict(changes or {})
    changes = {"formulation.type": formulation, "geometry.size": size, "time.end": end,
               "output.fields": out is not None}
    if remesh_every:
        changes["remesh.every"] = remesh_every
        if transfer is not None:
            changes["remesh.transfer"] = transfer
    if dt is not None:  # time step [s] (taylor.toml: 0.2 µs)
        changes["time.dt"] = changes["time.dt_max"] = dt
    if gamma is not None:  # Newmark γ > ½ damps the high frequencies a regeneration excites
        changes["dynamics.gamma"] = gamma
        changes["dynamics.beta"] = round(0.25 * (gamma + 0.5) ** 2, 12)
    if beta is not None:
        changes["dynamics.beta"] = beta
    changes.update(extra)
    scene = pfemx.load_scene(HERE / "taylor.toml").replace(**changes)
    t0 = time.perf_counter()
    r = pfemx.run(scene, out, progress=progress, overwrite=True)  # a script re-run replaces its own results
    wall = MPI.COMM_WORLD.allreduce(time.perf_counter() - t0, op=MPI.MAX)
    h = r.history
    energy = 4 * (h["kinetic_energy"] + h["strain_energy"] + h["plastic_work"])  # full bar [N·mm]
    return {
        "formulation": formulation, "size": size, "status": r.summary["status"],
        "message": r.summary["message"], "cells": r.summary["cells"], "particles": r.summary["particles"],
        "steps": r.summary["steps"], "cutbacks": r.summary["cutbacks"], "time": h["time"],
        "radius": R0 + h["rim_ux"], "length": L0 + h["top_uz"], "ep_max": h["ep_max"],
        "kinetic": 4 * h["kinetic_energy"], "energy": energy,
        "initial_kinetic_model": 4 * r.summary["initial_kinetic_energy"],
        "penetration": h["penetration_max"], "h_min": r.summary["h_min"], "wall_s": wall, "history": h,
        "remesh_every": remesh_every, "transfer": scene.remesh.transfer if scene.remesh else None,
        "dt": scene.time.dt, "gamma": scene.dynamics.gamma, "beta": scene.dynamics.beta,
        "final_particles": r.summary["final_particles"],
        "final_cells": r.summary["final_cells"], "initial_particles": r.summary["particles"],
    }
# -


# ## Post-processing

# +
def write_outputs(results: list[dict], out: Path) -> str:
    """PNG of radius/length against time and the deformed profiles; the comparison table."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4.2), dpi=120)
    for r in results:
        t_us = 1e6 * r["time"]
        ax.plot(t_us, r["radius"], label=f"base radius, {r['formulation']}")
        ax.plot(t_us, r["length"] / 5, "--", label=f"length / 5, {r['formulation']}")
        bx.plot(t_us, r["energy"] / KE0, label=f"K + W + Dᵖ, {r['formulation']}")
        bx.plot(t_us, r["kinetic"] / KE0, ":", label=f"kinetic, {r['formulation']}")
    ax.axhspan(6.99, 7.24, color="0.85", label="literature radius band")
    ax.set_xlabel("t [µs]")
    ax.set_ylabel("[mm]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    bx.set_xlabel("t [µs]")
    bx.set_ylabel("energy / initial kinetic energy (239.6 J)")
    bx.grid(True, alpha=0.3)
    bx.legend(fontsize=7)
    fig.suptitle("Taylor impact, copper, 227 m/s")
    fig.tight_layout()
    fig.savefig(out / "taylor.png")
    plt.close(fig)
    lines = ["| source | mesh | final base radius [mm] | final length [mm] | max ēᵖ | energy balance | wall [s] |",
             "|---|---|---:|---:|---:|---:|---:|"]
    for name, rad, length in PUBLISHED:
        lines.append(f"| {name} | — | {rad} | {length or '—'} | — | — | — |")
    for r in results:
        bal = r["energy"][-1] / KE0
        mesh = "no remeshing" if not r["remesh_every"] else \
            f"remesh every {r['remesh_every']} steps ({r['transfer']} history) → {r['final_cells']} tets / " \
            f"{r['final_particles']} particles"
        if r["status"] != "completed":
            mesh += f", **stopped at {1e6 * r['time'][-1]:.1f} µs**"
        lines.append(f"| pfemx {r['formulation']} | h = {r['size']} mm ({r['cells']} tets), {mesh}, "
                     f"dt = {r['dt'] * 1e6:g} µs, γ = {r['gamma']:g}, β = {r['beta']:.17g}, {r['steps']} steps, "
                     f"{r['cutbacks']} cutbacks | {r['radius'][-1]:.3f} | {r['length'][-1]:.3f} | "
                     f"{r['ep_max'][-1]:.2f} | {100 * bal:.1f} % | {r['wall_s']:.0f} |")
    table = "\n".join(lines)
    (out / "taylor_table.md").write_text(table + "\n")
    return table


def plot_profile(run_dir: Path, png: Path) -> None:
    """Deformed outline in the symmetry plane y = 0 from the last field snapshot."""
    import matplotlib

    from pfemx.io import read_last_snapshot

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = read_last_snapshot(run_dir)[0]
    fig, ax = plt.subplots(figsize=(4, 6), dpi=120)
    on = np.abs(x[:, 1]) < 1e-6
    ax.scatter(x[on, 0], x[on, 2], s=2, c="k")
    ax.set_aspect("equal")
    ax.set_xlabel("r [mm]")
    ax.set_ylabel("z [mm]")
    ax.set_title("particles in the plane y = 0, t = 80 µs")
    fig.tight_layout()
    fig.savefig(png)
    plt.close(fig)
# -


if __name__ == "__main__":
    from mpi4py import MPI

    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--out", default="results/taylor")
    p.add_argument("--size", type=float, default=1.2, help="gmsh element size [mm]")
    p.add_argument("--end", type=float, default=8e-5, help="end time [s]")
    p.add_argument("--formulations", default="u-p,u-phi")
    p.add_argument("--remesh-every", type=int, default=5, help="steps between regenerations (0: none)")
    p.add_argument("--dt", type=float, default=1e-7, help="time step [s]")
    p.add_argument("--gamma", type=float, default=0.6,
                   help="Newmark gamma (beta = (gamma + 1/2)^2 / 4); 0.5 is the energy-conserving rule")
    p.add_argument("--beta", type=float, default=None, help="Newmark beta instead of (gamma + 1/2)^2 / 4")
    p.add_argument("--transfer", choices=("closest", "sampled", "nodal"), default=None,
                   help="Gauss-point history rule of the regeneration (remesh.transfer; default: the scene's)")
    p.add_argument("--plastic-work", type=float, default=None,
                   help="also insert particles where the plastic work of the last step exceeds this [MPa] "
                        "(remesh.plastic_work, seed §4.2)")
    a = p.parse_args()
    out = Path(a.out)
    extra = {"remesh.plastic_work": a.plastic_work} if a.plastic_work is not None and a.remesh_every else None
    results = [run_case(f, a.size, a.end, out / f, progress=MPI.COMM_WORLD.rank == 0, remesh_every=a.remesh_every,
                        dt=a.dt, gamma=a.gamma, transfer=a.transfer, beta=a.beta, changes=extra)
               for f in a.formulations.split(",")]
    if MPI.COMM_WORLD.rank == 0:
        print(write_outputs(results, out))
        plot_profile(out / results[0]["formulation"], out / "taylor_profile.png")
        for r in results:
            assert r["status"] == "completed", r["message"]
        print(f"results in {out}/ (taylor.png, taylor_profile.png, taylor_table.md, */fields.pvd)")
