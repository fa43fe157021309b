# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: light
# ---

# # Thermo-mechanical necking of a round bar: axisymmetric triangles against 3D tetrahedra
#
# **Objective.** The round bar of Simo (1988) and Simo & Miehe (1992), radius 6.413 mm and
# length 53.334 mm, with the material and heat of the rectangular bar (`necking.toml`, seed
# §4.1, Table 1), stretched by 14 mm: the axisymmetric model on P1 triangles
# (`necking_axi.toml`) against one eighth of the bar on P1 tetrahedra of the same element size
# (`necking_round.toml`), each with its wall time, and both against the peak force derived from
# the hardening law (the Considère point, below).
#
# Run: `python demos/necking/run_round.py --out results/necking_round` (axisymmetric at
# h = 0.8, 0.4, 0.2 mm, 3D at h = 0.8 mm); `--sizes-3d ""` skips the 3D run. Also under
# `mpiexec -n 2`.

# +
import argparse
import csv
import time
from pathlib import Path

import numpy as np
from scipy.optimize import brentq

import pfemx

HERE = Path(__file__).resolve().parent
THETA0 = 293.15  # K
RADIUS = 6.413   # mm, initial radius of the bar away from the imperfection
HALF_LENGTH = 26.667  # mm
IMPERFECTION = 0.015  # relative radius reduction at mid-length (the scenes' transform)
NECK_RADIUS0 = RADIUS * (1 - IMPERFECTION)  # mm, the probes' initial radius at z = 0


def considere_force(sigma_y=450.0, K_inf=715.0, delta=16.93, H=129.24, radius=RADIUS):
    """Peak axial force [N] of a homogeneous rigid-plastic bar under the Voce law (seed eq. 35,
    Table 1, no thermal softening): the true stress σ(ε) = σ_y + (K∞ − σ_y)(1 − e^{−δε}) + Hε
    meets Considère's condition dσ/dε = σ at ε_c, and the force is σ(ε_c) e^{−ε_c} π r².
    Thermal softening lowers the real peak: this is an upper bound.

    Returns (force [N], ε_c, σ(ε_c) [MPa]).
    """
    def sigma(e):
        return sigma_y + (K_inf - sigma_y) * (1 - np.exp(-delta * e)) + H * e

    def slope(e):
        return (K_inf - sigma_y) * delta * np.exp(-delta * e) + H

    e_c = brentq(lambda e: slope(e) - sigma(e), 1e-6, 2.0)
    return sigma(e_c) * np.exp(-e_c) * np.pi * radius**2, e_c, sigma(e_c)


def run_case(kind: str, size: float, formulation: str = "u-p", out: Path | None = None,
             progress=False) -> dict:
    """One run: ``kind`` "axisymmetric" (necking_axi.toml, a box of triangles with h = ``size``)
    or "3d" (necking_round.toml, gmsh tetrahedra of maximum size ``size`` [mm]). Returns the
    curves of the whole bar: force [N] against total elongation [mm], the neck radius ratio
    r/r₀ at mid-length, ΔT_max [K]."""
    from mpi4py import MPI

    if kind == "axisymmetric":
        scene = pfemx.load_scene(HERE / "necking_axi.toml").replace(**{
            "geometry.divisions": [round(RADIUS / size), round(HALF_LENGTH / size)]})
        force_column, share = "R_end_y", 1.0  # axisymmetric: the whole bar's force
    elif kind == "3d":
        scene = pfemx.load_scene(HERE / "necking_round.toml").replace(**{"geometry.size": size})
        force_column, share = "R_end_z", 4.0  # one eighth; the mid-plane is a symmetry plane
    else:
        raise ValueError(f"kind: expected 'axisymmetric' or '3d', got {kind!r}")
    scene = scene.replace(**{"formulation.type": formulation, "output.fields": out is not None})
    t0 = time.perf_counter()
    r = pfemx.run(scene, out, progress=progress, overwrite=True)
    wall = MPI.COMM_WORLD.allreduce(time.perf_counter() - t0, op=MPI.MAX)
    h = r.history
    return {
        "kind": kind, "size": size, "formulation": formulation, "status": r.summary["status"],
        "cells": r.summary["cells"], "dofs": r.summary["dofs"], "steps": r.summary["steps"],
        "cutbacks": r.summary["cutbacks"], "newton": int(h["newton_iterations"].sum()),
        "max_newton": int(h["newton_iterations"].max()),
        # the curves start at the unloaded state; each end moves 1 mm/s
        "elongation": np.r_[0.0, 2 * h["time"]], "force": np.r_[0.0, share * h[force_column]],
        "neck_ratio": np.r_[1.0, 1 + h["neck_ux"] / NECK_RADIUS0],
        "quarter_ux": np.r_[0.0, h["quarter_ux"]],
        "dT": np.r_[0.0, h["theta_max"] - THETA0], "ep": np.r_[0.0, h["ep_max"]],
        "wall_s": wall, "history": h,
    }
# -


# ## Post-processing: curves and table

# +
def table(results: list[dict]) -> str:
    """Markdown table: peak force and where it falls, the neck at the end, ΔT_max, cost."""
    F_c = considere_force()[0]
    lines = [("| model | h [mm] | cells | peak force [kN] | elongation at peak [mm] | neck r/r₀ at 10 mm "
              "| neck r/r₀ at 14 mm | ΔT_max at 14 mm [K] | steps / Newton | wall [s] |"),
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
             f"| Considère point (isothermal) | — | — | {F_c / 1e3:.2f} | — | — | — | — | — | — |"]
    for r in results:
        k = int(np.argmax(r["force"]))
        lines.append(
            f"| {r['kind']} {r['formulation']} | {r['size']:g} | {r['cells']} | {r['force'][k] / 1e3:.2f} | "
            f"{r['elongation'][k]:.2f} | {np.interp(10.0, r['elongation'], r['neck_ratio']):.3f} | "
            f"{r['neck_ratio'][-1]:.3f} | {r['dT'][-1]:.1f} | "
            f"{r['steps']} / {r['newton']} | {r['wall_s']:.1f} |")
    return "\n".join(lines)


def write_outputs(results: list[dict], out: Path) -> str:
    """CSV of the curves, PNG (force and neck radius against elongation) and the table."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    with open(out / "necking_round_curves.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["model", "h_mm", "elongation_mm", "force_N", "neck_r_over_r0", "dT_max_K", "ep_max"])
        for r in results:
            for row in zip(r["elongation"], r["force"], r["neck_ratio"], r["dT"], r["ep"], strict=True):
                w.writerow([r["kind"], r["size"], *(f"{v:.6g}" for v in row)])
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4.2), dpi=120)
    for r in results:
        label = f"{r['kind']}, h {r['size']:g} mm"
        ax.plot(r["elongation"], r["force"] / 1e3, label=label)
        bx.plot(r["elongation"], r["neck_ratio"], label=label)
    ax.axhline(considere_force()[0] / 1e3, color="k", ls=":", lw=1, label="Considère (isothermal)")
    ax.set_xlabel("total elongation [mm]")
    ax.set_ylabel("axial force, whole bar [kN]")
    bx.set_xlabel("total elongation [mm]")
    bx.set_ylabel("neck radius / initial radius")
    for a in (ax, bx):
        a.grid(True, alpha=0.3)
        a.legend()
    fig.suptitle("round bar R 6.413 mm, L 53.334 mm: axisymmetric triangles and 3D tetrahedra")
    fig.tight_layout()
    fig.savefig(out / "necking_round.png")
    plt.close(fig)
    text = table(results)
    (out / "necking_round_table.md").write_text(text + "\n")
    return text
# -


# ## Verification
# Every run completes without a cutback, the force peaks and softens, and the neck forms at
# mid-length.

if __name__ == "__main__":
    from mpi4py import MPI

    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--out", default="results/necking_round")
    p.add_argument("--sizes-axi", default="0.8,0.4,0.2", help="element sizes [mm] of the axisymmetric runs")
    p.add_argument("--sizes-3d", default="0.8", help="element sizes [mm] of the 3D runs ('' for none)")
    p.add_argument("--formulation", default="u-p")
    a = p.parse_args()
    sizes = [("axisymmetric", float(s)) for s in a.sizes_axi.split(",") if s]
    sizes += [("3d", float(s)) for s in a.sizes_3d.split(",") if s]
    root = MPI.COMM_WORLD.rank == 0
    results = [run_case(kind, s, a.formulation, progress=root) for kind, s in sizes]
    if root:
        print(write_outputs(results, Path(a.out)))
        for r in results:
            k = int(np.argmax(r["force"]))
            assert r["status"] == "completed" and r["cutbacks"] == 0, r["status"]
            assert 0 < k < len(r["force"]) - 1 and r["force"][-1] < 0.9 * r["force"][k], "no softening"
            assert 1 - r["neck_ratio"][-1] > 2 * -r["quarter_ux"][-1] / RADIUS, "no neck at mid-length"
        print(f"results in {a.out}/ (necking_round_curves.csv, necking_round.png, necking_round_table.md)")
