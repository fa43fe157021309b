# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: light
# ---

# # Cook's membrane: volumetric locking and how the mixed P1 formulations avoid it
#
# **Objective.** Show that on linear tetrahedra the displacement-only formulation locks for a
# nearly incompressible material, while the PPP-stabilized mixed u–p and u–φ formulations
# (seed eqs. 11–23) converge to the reference tip displacement — and what each costs in time.
#
# **Problem.** A tapered panel (0,0)–(48,44)–(48,60)–(0,44) mm, clamped at x = 0, carries a
# vertical shear traction of 100 N per unit thickness on x = 48. Plane strain is modelled by
# one layer of tetrahedra with u_z = 0. Linear elasticity, E = 240.565 MPa, ν = 0.4999.
# The reference tip displacement is 8.0 mm (Elguedj et al. 2008, B-bar Q1 sequence).
#
# **Equations.** Small-strain limit of the seed's forms (see `forms/`):
#
# - u:   ∫ σ(ε(u)) : ε(η) = ∫_Γ t·η
# - u–p: ∫ (2μ dev ε + p I) : ε(η) = ∫_Γ t·η,  ∫ q (tr ε − p/κ) − (αs/μ) ∫ (p − Π₀p)(q − Π₀q) = 0
# - u–φ: the same with p = κφ (it coincides with u–p in this limit).
#
# Run it: `python demos/cook_membrane/demo_cook.py --out results/cook` (also under
# `mpiexec -n 2`, which gives the serial numbers).

# +
import argparse
import csv
import time
from pathlib import Path

import pfemx
from pfemx.benchmarks import COOK_REFERENCE, cook_scene

FORMULATIONS = ("u", "u-p", "u-phi")


def run_demo(out: Path | None = None, levels=(4, 8, 16, 32), fields_level: int | None = None) -> list[dict]:
    """Solve every formulation on every level; returns one row per run (tip [mm], error, wall [s])."""
    from mpi4py import MPI

    rows = []
    ref = COOK_REFERENCE["incompressible"]
    for f in FORMULATIONS:
        for n in levels:
            scene = cook_scene(n, f, fields=(out is not None and n == fields_level))
            t0 = time.perf_counter()
            run_out = out / f"{f}_n{n}" if (out is not None and n == fields_level) else None
            r = pfemx.run(scene, run_out, progress=False, overwrite=True)  # a re-run replaces its results
            wall = MPI.COMM_WORLD.allreduce(time.perf_counter() - t0, op=MPI.MAX)
            tip = float(r.history["tip_uy"][-1])
            rows.append({"formulation": f, "n": n, "dofs": r.summary["dofs"], "tip_uy": tip,
                         "error": abs(tip - ref) / ref, "wall_s": wall})
    return rows


def run_finite(n: int = 16, steps: int = 8) -> dict[str, dict]:
    """Finite-strain Cook (Neo-Hookean, same E, ν): load–tip curves, where u–p and u–φ differ."""
    curves = {}
    for f in FORMULATIONS:
        r = pfemx.run(cook_scene(n, f, kinematics="finite", steps=steps), progress=False)
        curves[f] = {"load": 100.0 * r.history["time"], "tip_uy": r.history["tip_uy"],
                     "newton": r.history["newton_iterations"]}
    return curves
# -


# ## Post-processing: table and plot

# +
def write_outputs(rows: list[dict], curves: dict, out: Path) -> None:
    """CSV table and a PNG: tip displacement against mesh divisions, and finite-strain curves."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    with open(out / "cook_tip.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4.2), dpi=120)
    style = {"u": "o-", "u-p": "s-", "u-phi": "^--"}
    for f in FORMULATIONS:
        rs = [r for r in rows if r["formulation"] == f]
        ax.plot([r["n"] for r in rs], [r["tip_uy"] for r in rs], style[f], label=f, mfc="none")
    ax.axhline(COOK_REFERENCE["incompressible"], color="k", ls=":", lw=1, label="reference 8.0 mm")
    ax.set_xscale("log", base=2)
    ax.set_xlabel("elements per side n (n × n × 1 hexahedra, 6 tets each)")
    ax.set_ylabel("tip vertical displacement [mm]")
    ax.set_title("small strain, ν = 0.4999 (u–p ≡ u–φ here)")
    ax.grid(True, alpha=0.3)
    ax.legend()
    for f, c in curves.items():
        bx.plot(c["tip_uy"], c["load"], style[f], label=f, mfc="none")
    bx.set_xlabel("tip vertical displacement [mm]")
    bx.set_ylabel("applied shear force [N per mm thickness]")
    bx.set_title("finite strain, Neo-Hookean, n = 16")
    bx.grid(True, alpha=0.3)
    bx.legend()
    fig.suptitle("Cook's membrane: P1 locks, mixed P1–P1 + PPP does not")
    fig.tight_layout()
    fig.savefig(out / "cook_tip.png")
    plt.close(fig)
# -


# ## Verification
# The mixed forms must approach 8.0 while P1 stays locked below half of it.

if __name__ == "__main__":
    from mpi4py import MPI

    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", default="results/cook")
    parser.add_argument("--levels", default="4,8,16,32", help="comma-separated n")
    a = parser.parse_args()
    levels = tuple(int(v) for v in a.levels.split(","))
    out = Path(a.out)
    rows = run_demo(out, levels, fields_level=levels[-1])
    curves = run_finite()
    if MPI.COMM_WORLD.rank == 0:
        write_outputs(rows, curves, out)
        print(f"{'formulation':>11} {'n':>4} {'dofs':>7} {'tip [mm]':>9} {'error':>7} {'wall [s]':>8}")
        for r in rows:
            print(f"{r['formulation']:>11} {r['n']:>4} {r['dofs']:>7} {r['tip_uy']:9.4f} "
                  f"{100 * r['error']:6.2f}% {r['wall_s']:8.3f}")
        finest = {r["formulation"]: r["tip_uy"] for r in rows if r["n"] == levels[-1]}
        assert finest["u"] < 0.5 * COOK_REFERENCE["incompressible"], "P1 should lock"
        assert finest["u-p"] > finest["u"] and finest["u-phi"] > finest["u"]
        print("finite strain, n = 16, tip at 100 N: "
              + ", ".join(f"{f} {c['tip_uy'][-1]:.4f} mm" for f, c in curves.items()))
        print(f"results in {out}/ (cook_tip.csv, cook_tip.png, fields of n = {levels[-1]} in */fields.pvd)")
