"""What accuracy costs on Cook's membrane: error against the reference next to wall time.

For each formulation (u, u–p, u–φ) and mesh level n (n × n × 1 hexahedra, 6 tets each), runs
the plane-strain Cook's membrane (linear elastic, E 240.565 MPa, ν 0.4999, reference tip
displacement 8.0 mm; and E 70 MPa, ν 1/3, reference 32.25 mm) and records dofs, tip
displacement, relative error and wall time (median of ``--repeat`` runs, whole solve
including mesh, forms and factorization). Timings of one invocation are comparable with
each other: the table also gives each run's time relative to the u run at the same level.

    python bench/cook_cost.py --out results/bench            # serial
    mpiexec -n 2 python bench/cook_cost.py --out results/bench_np2

Writes ``cook_cost.csv`` and ``cook_cost.png`` (error vs wall time, log–log).
"""

from __future__ import annotations

import argparse
import csv
import statistics
import time
from pathlib import Path

from mpi4py import MPI

import pfemx
from pfemx.benchmarks import COOK_REFERENCE, cook_scene

FORMULATIONS = ("u", "u-p", "u-phi")
CASES = {"incompressible": {"E": 240.565, "nu": 0.4999}, "compressible": {"E": 70.0, "nu": 1 / 3}}


def measure(case: str, formulation: str, n: int, repeat: int) -> dict:
    """One table row: median wall time over ``repeat`` runs (max over ranks)."""
    times, r = [], None
    for _ in range(repeat):
        MPI.COMM_WORLD.Barrier()
        t0 = time.perf_counter()
        r = pfemx.run(cook_scene(n, formulation, **CASES[case]), progress=False)
        times.append(MPI.COMM_WORLD.allreduce(time.perf_counter() - t0, op=MPI.MAX))
    ref = COOK_REFERENCE[case]
    tip = float(r.history["tip_uy"][-1])
    return {"case": case, "formulation": formulation, "n": n, "dofs": r.summary["dofs"],
            "cells": r.summary["cells"], "tip_uy": tip, "error": abs(tip - ref) / ref,
            "wall_s": statistics.median(times), "assembly_s": r.summary["wall_time_phases"]["assembly"],
            "solve_s": r.summary["wall_time_phases"]["solve"], "ranks": MPI.COMM_WORLD.size}


def plot(rows: list[dict], path: Path) -> None:
    """Error against wall time, one line per formulation and case."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4), dpi=120)
    for ax, case in zip(axes, CASES, strict=True):
        for f in FORMULATIONS:
            rs = [r for r in rows if r["case"] == case and r["formulation"] == f]
            ax.loglog([r["wall_s"] for r in rs], [r["error"] for r in rs], "o-", label=f)
            for r in rs:
                ax.annotate(str(r["n"]), (r["wall_s"], r["error"]), fontsize=7, xytext=(3, 3),
                            textcoords="offset points")
        ax.axhline(0.02, color="k", lw=0.8, ls=":", label="2 %")
        ax.set_xlabel("wall time [s]")
        ax.set_ylabel("relative error of tip displacement")
        ax.set_title(f"Cook, {case} (ref. {COOK_REFERENCE[case]} mm)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="results/bench")
    p.add_argument("--levels", default="8,16,32,64,128")
    p.add_argument("--repeat", type=int, default=3)
    a = p.parse_args()
    levels = [int(v) for v in a.levels.split(",")]
    rows = [measure(c, f, n, a.repeat) for c in CASES for f in FORMULATIONS for n in levels]
    base = {(r["case"], r["n"]): r["wall_s"] for r in rows if r["formulation"] == "u"}
    for r in rows:
        r["time_vs_u"] = r["wall_s"] / base[(r["case"], r["n"])]
    if MPI.COMM_WORLD.rank != 0:
        return
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "cook_cost.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    plot(rows, out / "cook_cost.png")
    print("| case | formulation | n | dofs | tip [mm] | error | wall [s] | time / u |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['case']} | {r['formulation']} | {r['n']} | {r['dofs']} | {r['tip_uy']:.4f} | "
              f"{100 * r['error']:.2f} % | {r['wall_s']:.3f} | {r['time_vs_u']:.2f} |")
    print(f"\n{MPI.COMM_WORLD.size} rank(s); CSV and PNG in {out}/")


if __name__ == "__main__":
    main()
