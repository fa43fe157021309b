"""Cook's membrane against a peer: pfemx (u–p, u–φ) next to Kratos Multiphysics on one mesh.

Plane-strain Cook's membrane as :func:`pfemx.benchmarks.cook_scene` builds it (panel
(0,0)–(48,44)–(48,60)–(0,44) mm, one layer of thickness 1 mm, clamped u_x = u_y = 0 at x = 0,
u_z = 0 everywhere, vertical traction 6.25 MPa on the 16 mm × 1 mm edge x = 48, i.e. 100 N;
linear elastic E = 240.565 MPa, ν = 0.4999; reference tip deflection u_y(48, 60, 0) = 8.0 mm,
the converged B-bar Q1 value of the OGS regression after Elguedj et al. 2008, see
``pfemx/benchmarks/cook.py``).

For each level n the *same* tetrahedra are used by both codes: the driver builds pfemx's
initial mesh (``pfemx.geometry.create_body`` on the scene's ``mapped_box``, i.e. DOLFINx's
``create_box`` with its 6-tetrahedra split of each of the n × n × 1 hexahedra, mapped
trilinearly onto the panel) and writes exactly these nodes and cells to a Kratos ``.mdpa``
(cells reordered to positive volume, the loaded edge as ``SurfaceLoadCondition3D3N``
triangles). Kratos solves it with ``SmallDisplacementMixedVolumetricStrainElement3D4N``
(P1 displacement / P1 volumetric strain, ASGS-stabilized; Zorrilla, Rossi et al.) and its
linear static strategy with Eigen's SparseLU; pfemx with its P1–P1 + PPP u–p and u–φ
formulations and MUMPS.

Timing: each solve is one fresh process (``python -c``/``python script --worker``), timed
from the driver, so "process" is what a user waits for: interpreter and library start-up,
mesh, assembly, factorization, output. pfemx's forms come from the warm FFCx JIT cache (one
untimed warm-up per formulation first); the .mdpa is written before the Kratos clock starts
(Kratos reads it, pfemx builds its mesh itself). Both serial (Kratos with
``OMP_NUM_THREADS=1`` unless ``--kratos-threads``). Runs are sequential and interleaved per
level, median of ``--repeat``; on a shared machine compare the ratios, not the seconds.

    .venv/bin/python bench/peers/kratos_cook.py --levels 8,16,32,64,128 --repeat 3

The Kratos linear solver can be swapped with ``KRATOS_COOK_SOLVER='{"solver_type": ...}'``
(JSON of Kratos' ``linear_solver_settings``; default Eigen SparseLU). The script
needs the separate Kratos venv (see bench/peers/README.md) at ``--kratos-python``. Writes
``kratos_cook.csv``, ``kratos_cook.md`` and ``kratos_cook.png`` (error against process time,
log–log) into ``--out`` (default: bench/peers/).
"""

from __future__ import annotations

import argparse
import csv
import itertools
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
REFERENCE = 8.0  # mm, pfemx.benchmarks.COOK_REFERENCE["incompressible"]
E, NU = 240.565, 0.4999  # MPa, –
TRACTION = 100.0 / 16.0  # MPa on the 16 mm × 1 mm edge: 100 N
TIP = (48.0, 60.0, 0.0)  # mm, pfemx's probe
FORMULATIONS = ("u-p", "u-phi")

# --------------------------------------------------------------------------- mesh export


def pfemx_mesh(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Nodes (N, 3) [mm] and tetrahedra (M, 4) of pfemx's initial Cook mesh at level n."""
    from mpi4py import MPI

    from pfemx.benchmarks import cook_scene
    from pfemx.geometry import create_body

    body = create_body(MPI.COMM_SELF, cook_scene(n, "u-p").geometry)
    x = np.array(body.mesh.geometry.x[:, :3], dtype=float)
    g = body.mesh.geometry
    cells = np.array(g.dofmaps[0] if hasattr(g, "dofmaps") else g.dofmap, dtype=np.int64).reshape(-1, 4)
    return x, cells


def positive_tets(x: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """Swap two nodes of every tetrahedron with negative signed volume
    6V = (x1 − x0)·[(x2 − x0) × (x3 − x0)]: Kratos' elements expect det J > 0."""
    a, b, c, d = (x[cells[:, i]] for i in range(4))
    vol6 = np.einsum("ij,ij->i", b - a, np.cross(c - a, d - a))
    if np.any(np.abs(vol6) < 1e-14):
        raise ValueError("degenerate tetrahedron in the exported mesh")
    out = cells.copy()
    neg = vol6 < 0
    out[neg, 1], out[neg, 2] = cells[neg, 2], cells[neg, 1]
    return out


def boundary_faces_on(x: np.ndarray, cells: np.ndarray, axis: int, value: float,
                      tol: float = 1e-6) -> np.ndarray:
    """Triangles (K, 3) of the tetrahedra whose three nodes lie on the plane x[axis] = value."""
    on = np.abs(x[:, axis] - value) < tol
    faces = np.concatenate([cells[:, [1, 2, 3]], cells[:, [0, 2, 3]], cells[:, [0, 1, 3]],
                            cells[:, [0, 1, 2]]])
    return faces[on[faces].all(axis=1)]


def write_mdpa(path: Path, x: np.ndarray, cells: np.ndarray,
               element: str = "SmallDisplacementMixedVolumetricStrainElement3D4N") -> dict:
    """Kratos model part: elements, the loaded edge's conditions and the sub model parts
    ``domain`` (all), ``clamp`` (x = 0), ``edge`` (x = 48, nodes + conditions). Ids 1-based."""
    tets = positive_tets(x, cells)
    tris = boundary_faces_on(x, tets, 0, 48.0)
    clamp = np.flatnonzero(np.abs(x[:, 0]) < 1e-6)
    edge = np.unique(tris)
    tip = int(np.argmin(np.linalg.norm(x - np.array(TIP), axis=1)))
    if np.linalg.norm(x[tip] - TIP) > 1e-9:
        raise ValueError("no mesh node at the tip (48, 60, 0)")

    def block(name, rows):
        return [f"Begin {name}"] + rows + [f"End {name.split()[0]}", ""]

    lines = ["Begin ModelPartData", "End ModelPartData", "", "Begin Properties 1", "End Properties", ""]
    lines += block("Nodes", [f"{i + 1} {p[0]:.16g} {p[1]:.16g} {p[2]:.16g}" for i, p in enumerate(x)])
    lines += block(f"Elements {element}",
                   [f"{e + 1} 1 " + " ".join(str(v + 1) for v in t) for e, t in enumerate(tets)])
    lines += block("Conditions SurfaceLoadCondition3D3N",
                   [f"{c + 1} 1 " + " ".join(str(v + 1) for v in t) for c, t in enumerate(tris)])

    def sub(name, nodes, elements=(), conditions=()):
        out = [f"Begin SubModelPart {name}"]
        out += block("SubModelPartNodes", [str(i + 1) for i in nodes])[:-1]
        out += block("SubModelPartElements", [str(i + 1) for i in elements])[:-1]
        out += block("SubModelPartConditions", [str(i + 1) for i in conditions])[:-1]
        return out + ["End SubModelPart", ""]

    lines += sub("domain", range(len(x)), range(len(tets)))
    lines += sub("clamp", clamp)
    lines += sub("edge", edge, (), range(len(tris)))
    path.write_text("\n".join(lines))
    return {"nodes": len(x), "cells": len(tets), "load_faces": len(tris), "tip_id": tip + 1,
            "load_area": float(0.5 * np.linalg.norm(np.cross(x[tris[:, 1]] - x[tris[:, 0]],
                                                             x[tris[:, 2]] - x[tris[:, 0]]), axis=1).sum())}


# --------------------------------------------------------------------------- workers


def kratos_parameters(mdpa_stem: str, materials: str, mixed: bool = True) -> dict:
    """ProjectParameters of a linear static solve (mixed u–εv element unless ``mixed`` is False)."""
    vec = "assign_vector_variable_process"
    return {
        "problem_data": {"problem_name": "cook", "parallel_type": "OpenMP", "echo_level": 0,
                         "start_time": 0.0, "end_time": 1.0},
        "solver_settings": {
            "solver_type": "Static", "model_part_name": "Structure", "domain_size": 3, "echo_level": 0,
            "analysis_type": "linear", "volumetric_strain_dofs": mixed,
            "model_import_settings": {"input_type": "mdpa", "input_filename": mdpa_stem},
            "material_import_settings": {"materials_filename": materials},
            "time_stepping": {"time_step": 1.0},
            "linear_solver_settings": json.loads(os.environ.get("KRATOS_COOK_SOLVER", json.dumps(
                {"solver_type": "LinearSolversApplication.sparse_lu"}))),
        },
        "processes": {
            "constraints_process_list": [
                {"python_module": vec, "kratos_module": "KratosMultiphysics",
                 "Parameters": {"model_part_name": "Structure.clamp", "variable_name": "DISPLACEMENT",
                                "constrained": [True, True, False], "value": [0.0, 0.0, None],
                                "interval": [0.0, "End"]}},
                {"python_module": vec, "kratos_module": "KratosMultiphysics",
                 "Parameters": {"model_part_name": "Structure.domain", "variable_name": "DISPLACEMENT",
                                "constrained": [False, False, True], "value": [None, None, 0.0],
                                "interval": [0.0, "End"]}}],
            "loads_process_list": [
                {"python_module": "assign_vector_by_direction_to_condition_process",
                 "kratos_module": "KratosMultiphysics",
                 "Parameters": {"model_part_name": "Structure.edge", "variable_name": "SURFACE_LOAD",
                                "modulus": TRACTION, "direction": [0.0, 1.0, 0.0],
                                "interval": [0.0, "End"]}}],
        },
        "output_processes": {},
    }


def kratos_worker(mdpa: str, tip_id: int, e: float = E, nu: float = NU, mixed: bool = True) -> dict:
    """Run Kratos on ``mdpa`` (stem, no suffix) in this process; return tip u_y and sizes."""
    t0 = time.perf_counter()
    import KratosMultiphysics as KM
    import KratosMultiphysics.LinearSolversApplication  # registers sparse_lu
    import KratosMultiphysics.StructuralMechanicsApplication
    from KratosMultiphysics.StructuralMechanicsApplication.structural_mechanics_analysis import (
        StructuralMechanicsAnalysis,
    )

    KM.Logger.GetDefaultOutput().SetSeverity(KM.Logger.Severity.WARNING)
    t_import = time.perf_counter() - t0
    materials = mdpa + "_materials.json"
    Path(materials).write_text(json.dumps({"properties": [{
        "model_part_name": "Structure.domain", "properties_id": 1,
        "Material": {"constitutive_law": {"name": "LinearElastic3DLaw"},
                     "Variables": {"YOUNG_MODULUS": e, "POISSON_RATIO": nu, "DENSITY": 1.0},
                     "Tables": {}}}]}))
    model = KM.Model()
    analysis = StructuralMechanicsAnalysis(model, KM.Parameters(json.dumps(kratos_parameters(mdpa, materials, mixed))))
    t1 = time.perf_counter()
    analysis.Run()
    t_run = time.perf_counter() - t1
    mp = model["Structure"]
    node = mp.GetNode(tip_id)
    dofs = sum(1 for _ in analysis._GetSolver()._GetBuilderAndSolver().GetDofSet()) \
        if hasattr(analysis._GetSolver()._GetBuilderAndSolver(), "GetDofSet") else None
    return {"tip_uy": node.GetSolutionStepValue(KM.DISPLACEMENT_Y),
            "tip_xyz": [node.X0, node.Y0, node.Z0], "dofs": dofs,
            "import_s": t_import, "solve_s": t_run}


def pfemx_worker(n: int, formulation: str, e: float = E, nu: float = NU) -> dict:
    """Run pfemx's Cook scene at level n in this process; return tip u_y and sizes."""
    t0 = time.perf_counter()
    import pfemx
    import pfemx.simulation  # DOLFINx, PETSc, FFCx: start-up, not solve
    from pfemx.benchmarks import cook_scene

    scene = cook_scene(n, formulation, E=e, nu=nu)
    t1 = time.perf_counter()
    r = pfemx.run(scene, progress=False)
    return {"tip_uy": float(r.history["tip_uy"][-1]), "dofs": r.summary["dofs"],
            "import_s": t1 - t0, "solve_s": time.perf_counter() - t1}


# --------------------------------------------------------------------------- driver


def timed(cmd: list[str], env: dict | None = None) -> tuple[float, dict]:
    """Wall time of one fresh process and the JSON it prints last."""
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=ROOT, check=False)  # returncode read below
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{p.stdout[-2000:]}\n{p.stderr[-4000:]}")
    last = [ln for ln in p.stdout.splitlines() if ln.startswith("{")][-1]
    return wall, json.loads(last)


def measure(level: int, repeat: int, work: Path, kratos_python: str, threads: int) -> list[dict]:
    """One row per code at this level: median process time over ``repeat`` sequential runs."""
    x, cells = pfemx_mesh(level)
    stem = work / f"cook_{level}"
    info = write_mdpa(stem.with_suffix(".mdpa"), x, cells)
    kenv = dict(os.environ, OMP_NUM_THREADS=str(threads))
    penv = dict(os.environ, OMP_NUM_THREADS="1")
    script = str(Path(__file__).resolve())
    cmds = {"kratos": ([kratos_python, script, "--worker", "kratos", "--mdpa", str(stem),
                        "--tip-id", str(info["tip_id"])], kenv)}
    for f in FORMULATIONS:
        cmds[f"pfemx {f}"] = ([sys.executable, script, "--worker", "pfemx", "--n", str(level),
                               "--formulation", f], penv)
    walls = {k: [] for k in cmds}
    last = {}
    for _ in range(repeat):  # interleaved, so a load spike hits all codes alike
        for k, (cmd, env) in cmds.items():
            w, out = timed(cmd, env)
            walls[k].append(w)
            last[k] = out
    rows = []
    for k in cmds:
        tip = last[k]["tip_uy"]
        dofs = last[k]["dofs"]
        if k == "kratos" and not dofs:
            dofs = 4 * info["nodes"]  # 3 displacements + 1 volumetric strain per node
        rows.append({"code": k, "n": level, "nodes": info["nodes"], "cells": info["cells"], "dofs": dofs,
                     "tip_uy": tip, "error": abs(tip - REFERENCE) / REFERENCE,
                     "process_s": statistics.median(walls[k]), "process_min_s": min(walls[k]),
                     "solve_s": last[k]["solve_s"], "import_s": last[k]["import_s"], "repeat": repeat})
        print(f"n={level:4d} {k:12s} tip {tip:.4f} mm  err {100 * rows[-1]['error']:6.2f} %  "
              f"process {rows[-1]['process_s']:.2f} s  (in-process solve {last[k]['solve_s']:.2f} s)",
              flush=True)
    return rows


def same_problem_check(level: int, work: Path, kratos_python: str) -> str:
    """Both codes' plain displacement P1 tetrahedron on the same mesh, loads and BCs must give
    the same tip deflection to solver round-off: this checks the export (nodes, cells,
    clamp, plane strain, traction edge) before any comparison of formulations. Compressible
    case (E 70 MPa, ν 1/3) so that the locking element gives a meaningful number."""
    x, cells = pfemx_mesh(level)
    stem = work / f"check_{level}"
    info = write_mdpa(stem.with_suffix(".mdpa"), x, cells, element="SmallDisplacementElement3D4N")
    script = str(Path(__file__).resolve())
    env = dict(os.environ, OMP_NUM_THREADS="1")
    _, k = timed([kratos_python, script, "--worker", "kratos", "--mdpa", str(stem), "--tip-id",
                  str(info["tip_id"]), "--E", "70", "--nu", repr(1 / 3), "--p1"], env)
    _, q = timed([sys.executable, script, "--worker", "pfemx", "--n", str(level), "--formulation", "u",
                  "--E", "70", "--nu", repr(1 / 3)], env)
    d = abs(k["tip_uy"] - q["tip_uy"]) / abs(q["tip_uy"])
    return (f"Same-problem check (n = {level}, plain P1 in both, E 70 MPa, ν 1/3): tip u_y Kratos "
            f"SmallDisplacementElement3D4N {k['tip_uy']:.8f} mm, pfemx u {q['tip_uy']:.8f} mm, "
            f"relative difference {d:.1e}.")


def time_to(rows: list[dict], code: str, target: float) -> tuple[float | None, int | None]:
    """Process time of the coarsest level whose error is at most ``target`` (None if none)."""
    ok = [r for r in sorted(rows, key=lambda r: r["n"]) if r["code"] == code and r["error"] <= target]
    return (ok[0]["process_s"], ok[0]["n"]) if ok else (None, None)


def time_to_interpolated(rows: list[dict], code: str, target: float) -> float | None:
    """Process time at which the error crosses ``target``, interpolating log t against log e
    between the two levels that bracket it (the levels jump by 4× in dofs, so the coarsest
    level below the target can be far more accurate than asked)."""
    rs = sorted((r for r in rows if r["code"] == code), key=lambda r: r["n"])
    for a, b in itertools.pairwise(rs):
        if a["error"] > target >= b["error"]:
            s = (np.log(target) - np.log(a["error"])) / (np.log(b["error"]) - np.log(a["error"]))
            return float(np.exp(np.log(a["process_s"]) + s * (np.log(b["process_s"]) - np.log(a["process_s"]))))
    return None


def markdown(rows: list[dict], target: float) -> str:
    by_level = {r["n"]: r for r in rows if r["code"] == "kratos"}
    out = ["| code | n | nodes | dofs | tip u_y [mm] | error | process [s] | in-process solve [s] | Kratos / this |",
           "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in sorted(rows, key=lambda r: (r["code"] != "kratos", r["code"], r["n"])):
        ratio = by_level[r["n"]]["process_s"] / r["process_s"]
        out.append(f"| {r['code']} | {r['n']} | {r['nodes']:,} | {r['dofs']:,} | {r['tip_uy']:.4f} | "
                   f"{100 * r['error']:.2f} % | {r['process_s']:.2f} | {r['solve_s']:.2f} | {ratio:.2f} |"
                   .replace(",", " "))
    out.append("")
    tk, nk = time_to(rows, "kratos", target)
    for f in FORMULATIONS:
        tp, npf = time_to(rows, f"pfemx {f}", target)
        if tk and tp:
            line = (f"- {100 * target:g} % error: pfemx {f} at n = {npf} in {tp:.2f} s, Kratos at n = {nk} in "
                    f"{tk:.2f} s: pfemx {tk / tp:.1f}× faster")
            ik, ip = time_to_interpolated(rows, "kratos", target), time_to_interpolated(rows, f"pfemx {f}", target)
            if ik and ip:
                line += (f"; interpolated on the log–log lines to exactly {100 * target:g} %: {ip:.2f} s against "
                         f"{ik:.2f} s, {ik / ip:.1f}×")
            out.append(line + ".")
        else:
            out.append(f"- {100 * target:g} % error: pfemx {f} "
                       + (f"at n = {npf} in {tp:.2f} s" if tp else "not reached")
                       + ", Kratos " + (f"at n = {nk} in {tk:.2f} s" if tk else "not reached") + " on these levels.")
    return "\n".join(out) + "\n"


def plot(rows: list[dict], path: Path, target: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.2), dpi=120)
    for code, style in (("kratos", "s-"), ("pfemx u-p", "o-"), ("pfemx u-phi", "^--")):
        rs = sorted((r for r in rows if r["code"] == code), key=lambda r: r["n"])
        if not rs:
            continue
        ax.loglog([r["process_s"] for r in rs], [r["error"] for r in rs], style, label=code)
        for r in rs:
            ax.annotate(str(r["n"]), (r["process_s"], r["error"]), fontsize=7, xytext=(3, 3),
                        textcoords="offset points")
    ax.axhline(target, color="k", lw=0.8, ls=":", label=f"{100 * target:g} %")
    ax.set_xlabel("process wall time [s] (serial, median)")
    ax.set_ylabel("relative error of tip u_y (ref. 8.0 mm)")
    ax.set_title("Cook's membrane, ν = 0.4999, same tetrahedra")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--levels", default="8,16,32,64")
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--out", default=str(HERE))
    p.add_argument("--target", type=float, default=0.01, help="error level for the time-to-accuracy line")
    p.add_argument("--kratos-python", default=str(ROOT / ".venv-kratos" / "bin" / "python"))
    p.add_argument("--kratos-threads", type=int, default=1)
    p.add_argument("--worker", choices=["kratos", "pfemx"], help=argparse.SUPPRESS)
    p.add_argument("--mdpa", help=argparse.SUPPRESS)
    p.add_argument("--tip-id", type=int, help=argparse.SUPPRESS)
    p.add_argument("--n", type=int, help=argparse.SUPPRESS)
    p.add_argument("--formulation", help=argparse.SUPPRESS)
    p.add_argument("--E", type=float, default=E, help=argparse.SUPPRESS)
    p.add_argument("--nu", type=float, default=NU, help=argparse.SUPPRESS)
    p.add_argument("--p1", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--check-level", type=int, default=16,
                   help="level of the same-problem check (plain P1 in both codes, E 70 MPa, nu 1/3)")
    a = p.parse_args()
    if a.worker == "kratos":
        print(json.dumps(kratos_worker(a.mdpa, a.tip_id, a.E, a.nu, not a.p1)))
        return
    if a.worker == "pfemx":
        print(json.dumps(pfemx_worker(a.n, a.formulation, a.E, a.nu)))
        return
    if not Path(a.kratos_python).exists():
        sys.exit(f"--kratos-python: {a.kratos_python} not found; install Kratos as bench/peers/README.md says")
    levels = [int(v) for v in a.levels.split(",")]
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    script = str(Path(__file__).resolve())
    for f in FORMULATIONS:  # warm the FFCx cache so no timed pfemx run compiles forms
        timed([sys.executable, script, "--worker", "pfemx", "--n", "2", "--formulation", f])
    rows = []
    with tempfile.TemporaryDirectory(prefix="kratos_cook_") as tmp:
        check = same_problem_check(a.check_level, Path(tmp), a.kratos_python)
        print(check, flush=True)
        for n in levels:
            rows += measure(n, a.repeat, Path(tmp), a.kratos_python, a.kratos_threads)
    with open(out / "kratos_cook.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    md = markdown(rows, a.target) + "\n" + check + "\n"
    (out / "kratos_cook.md").write_text(md)
    plot(rows, out / "kratos_cook.png", a.target)
    print("\n" + md)
    print(f"CSV, markdown and PNG in {out}/")


if __name__ == "__main__":
    main()
