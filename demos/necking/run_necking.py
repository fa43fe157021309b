# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: light
# ---

# # Thermo-mechanical necking of a steel bar (seed §4.1)
#
# **Objective.** Reproduce the 3D necking benchmark of Simo & Miehe (1992) with the
# PPP-stabilized u–p and u–φ P1 tetrahedra: the force must peak and soften without step
# failure, and the temperature rise and maximum principal stress at t = 6 s are compared with
# the published values, each next to the wall time it cost.
#
# **Model** (`necking.toml`): one eighth of the 16 × 4 × 52 mm bar, J2 finite-strain
# plasticity (Simo's multiplicative form) with Voce hardening and thermal softening
# (seed eq. 35, Table 1), heat equation by the isothermal split with plastic dissipation
# (χ = 0.9) and thermoelastic coupling; 12 mm total elongation in 6 s; ends at 293.15 K.
#
# Run: `python demos/necking/run_necking.py --out results/necking` (seed mesh 10 × 4 × 50);
# `--divisions 5,2,13` for a quick coarse run. Also under `mpiexec -n 2`.

# +
import argparse
import csv
import time
from pathlib import Path

import numpy as np

import pfemx

HERE = Path(__file__).resolve().parent
THETA0 = 293.15
#: published values at t = 6 s (seed §4.1, quoting Simo & Miehe 1992 for the first row)
PUBLISHED = [
    ("Simo & Miehe 1992 (hexahedra)", 85.04, 117.7),
    ("seed paper, u-p", 97.98, 125.9),
    ("seed paper, u-phi", 101.39, 133.0),
]


def run_case(formulation: str, divisions=(10, 4, 50), out: Path | None = None, progress=False,
             imperfection: float = 0.015) -> dict:
    """One necking run; returns the curves (full-bar force [N] vs elongation [mm]) and t = 6 s results.

    ``imperfection``: relative width reduction at mid-length (cosine taper to zero at the ends).
    """
    from mpi4py import MPI

    scene = pfemx.load_scene(HERE / "necking.toml").replace(**{
        "formulation.type": formulation, "geometry.divisions": list(divisions),
        "output.fields": out is not None,
        "geometry.transform": [f"x*(1 - {imperfection / 2!r}*(1 + cos(pi*z/26)))", "y", "z"]})
    t0 = time.perf_counter()
    r = pfemx.run(scene, out, progress=progress, overwrite=True)  # a script re-run replaces its own results
    wall = MPI.COMM_WORLD.allreduce(time.perf_counter() - t0, op=MPI.MAX)
    h = r.history
    width0 = 8.0 * (1 - imperfection)  # initial half width at mid-length [mm]
    width_mid = width0 + h["neck_ux"]
    return {
        "formulation": formulation, "divisions": tuple(divisions), "status": r.summary["status"],
        "cells": r.summary["cells"], "dofs": r.summary["dofs"], "steps": r.summary["steps"],
        "cutbacks": r.summary["cutbacks"], "max_newton": int(h["newton_iterations"].max()),
        # the curves start at the unloaded state (0, 0)
        "elongation": np.r_[0.0, 2 * h["time"] * 1.0], "force": np.r_[0.0, 4 * h["R_end_z"]],
        "dT": np.r_[0.0, h["theta_max"] - THETA0], "sigma1": np.r_[0.0, h["sigma1_max"]],
        "ep": np.r_[0.0, h["ep_max"]],
        "neck_contraction": 1 - width_mid / width0, "wall_s": wall, "history": h, "rows": r.rows,
    }
# -


# ## Post-processing: curve, table

# +
def write_outputs(results: list[dict], out: Path) -> str:
    """CSV of the curves, PNG of force–elongation and ΔT, and the comparison table (markdown)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    with open(out / "necking_curves.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["formulation", "elongation_mm", "force_N", "dT_max_K", "sigma1_max_MPa", "ep_max"])
        for r in results:
            for row in zip(r["elongation"], r["force"], r["dT"], r["sigma1"], r["ep"], strict=True):
                w.writerow([r["formulation"], *(f"{v:.6g}" for v in row)])
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4.2), dpi=120)
    for r in results:
        ax.plot(r["elongation"], r["force"] / 1e3, label=r["formulation"])
        bx.plot(r["elongation"], r["dT"], label=r["formulation"])
    ax.set_xlabel("total elongation [mm]")
    ax.set_ylabel("axial force, full bar [kN]")
    ax.set_title("necking bar 16 × 4 × 52 mm: load–displacement")
    bx.set_xlabel("total elongation [mm]")
    bx.set_ylabel("ΔT_max [K]")
    bx.set_title("maximum temperature rise")
    for a in (ax, bx):
        a.grid(True, alpha=0.3)
        a.legend()
    fig.tight_layout()
    fig.savefig(out / "necking.png")
    plt.close(fig)
    lines = [("| source | mesh | ΔT_max at 6 s [K] | max principal stress at 6 s [MPa] | peak force [kN] "
              "| wall time [s] |"),
             "|---|---|---:|---:|---:|---:|"]
    for name, dT, s1 in PUBLISHED:
        lines.append(f"| {name} | — | {dT:.2f} | {s1:.1f} | — | — |")
    for r in results:
        d = "×".join(map(str, r["divisions"]))
        lines.append(f"| pfemx {r['formulation']} | {d} ({r['cells']} tets) | {r['dT'][-1]:.2f} | "
                     f"{r['sigma1'][-1]:.1f} | {r['force'].max() / 1e3:.2f} | {r['wall_s']:.1f} |")
    table = "\n".join(lines)
    (out / "necking_table.md").write_text(table + "\n")
    return table
# -


# ## Verification
# The force must peak and soften, and no step may fail.

if __name__ == "__main__":
    from mpi4py import MPI

    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--out", default="results/necking")
    p.add_argument("--divisions", default="10,4,50")
    p.add_argument("--formulations", default="u-p,u-phi")
    p.add_argument("--fields", action="store_true", help="also write fields.pvd per formulation")
    p.add_argument("--imperfection", type=float, default=0.015, help="relative width reduction at mid-length")
    a = p.parse_args()
    div = tuple(int(v) for v in a.divisions.split(","))
    out = Path(a.out)
    results = [run_case(f, div, out / f if a.fields else None, progress=MPI.COMM_WORLD.rank == 0,
                        imperfection=a.imperfection) for f in a.formulations.split(",")]
    if MPI.COMM_WORLD.rank == 0:
        print(write_outputs(results, out))
        for r in results:
            k = int(np.argmax(r["force"]))
            assert r["status"] == "completed" and r["cutbacks"] == 0, r["status"]
            assert 0 < k < len(r["force"]) - 1 and r["force"][-1] < 0.9 * r["force"][k], "no softening"
        print(f"results in {out}/ (necking_curves.csv, necking.png, necking_table.md)")
