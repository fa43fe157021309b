"""Taylor impact against a peer: Kratos Multiphysics' MPM application on pfemx's copper bar.

The problem of ``demos/taylor/taylor.toml`` (seed §4.2): copper bar L = 32.4 mm, R = 3.2 mm,
axis z, quarter model x >= 0, y >= 0 (symmetry planes x = 0, y = 0), initial velocity
(0, 0, -227e3) mm/s, impact face z = 0 on a rigid frictionless wall z = 0 from t = 0; units
mm, s, N, MPa: E 1.17e5, nu 0.35, rho 8.93e-9, J2 plasticity with linear isotropic hardening
sigma_y = 400 + 100 eps_p; end time 80 us. Outputs: final base radius (the material initially
at the impact-face rim (3.2, 0, 0)) and final length (the material initially at (0, 0, 32.4)).

Kratos set-up (all written here from Python; nothing is copied from Kratos' inputs):

* body: a mapped hexahedral mesh of the quarter cylinder (the unit square mapped onto the
  quarter disk by the "concentric" square-to-disk map, so the rim point (R, 0, 0) and the
  axis are mesh nodes; straight-edged hexahedra, ``nr`` cells along each square side,
  ``nz`` layers), element ``MPMUpdatedLagrangian3D8N``; ``--ppe`` material points per body
  hexahedron (Gauss points: 8 = 2x2x2 by default), each carrying its Gauss volume x rho;
* background grid: structured ``Element3D8N`` hexahedra of spacing h on
  [0, X] x [0, X] x [0, Z] (X >= 9.6 mm, Z >= L + h), body element size ~ h, so about two
  material points per grid cell and direction;
* boundary conditions on grid nodes (the MPM explicit scheme zeroes the fixed momentum
  component): u_z fixed on z = 0 (the frictionless wall, exact for a plane on the grid
  boundary), u_x on x = 0 and u_y on y = 0 (symmetry);
* material: ``JohnsonCookThermalPlastic3DLaw`` with A = 400 MPa, B = 100 MPa, n = 1, C = 0
  (no rate effect) and TAYLOR_QUINNEY_COEFFICIENT = 0 (thermal softening off), i.e.
  sigma_y = 400 + 100 eps_p: J2 return mapping on a hypoelastic update driven by the
  velocity-gradient strain increments (the law is explicit-only);
* solver: ``mpm_explicit_solver`` (central difference, USF), fixed time step
  ``--cfl`` x h / c_p with c_p = sqrt((lambda + 2 mu)/rho) = 4.59e6 mm/s, and
  ``"compressible": false``. Why: with the default ``true`` the explicit element passes the
  total det F to the law, whose Cauchy wrapper (HyperElastic3DLaw) divides the incrementally
  updated stress by it *every step*, so the stress grows like J^-n with the step count n (a
  direct call of the law, 3 % volumetric compression in 10 / 100 / 1000 equal increments:
  -4382 / -11771 / -3.0e9 MPa instead of -3900 MPa) and the Taylor result drifts with dt
  (grid 0.8 mm, cfl 0.3 -> 0.15: radius over all azimuths 7.11 -> 7.64 mm). With ``false`` det F stays 1 and the
  material point volumes stay at their initial values, i.e. the law's stress acts as a
  Kirchhoff stress on the reference volume (internal force tau V0 grad N), which is the
  consistent reading of a rate-form law; the result is then dt-independent (all azimuths,
  grid 1.6 mm, cfl 0.6 / 0.3 / 0.15 / 0.075: radius 6.59 / 6.69 / 6.71 / 6.71 mm; grid 0.8 mm,
  cfl 0.3 / 0.15: 6.884 / 6.894 mm). ``--compressible`` restores Kratos' default;
* initial velocity: ``assign_initial_velocity_to_material_point_process`` on all points.

Measured quantities: (a) the material points nearest to the two probe points (reported as
their final position shifted by their initial offset from the probe, in the radial resp.
axial direction only), and (b) for the radius, an affine least-squares extrapolation
r_final(r0, z0) over the material points in the outer/bottom corner (initial r0 >= R - h,
z0 <= h), evaluated at (r0, z0) = (R, 0), i.e. at the rim as pfemx measures it. Kratos' foot
is not axisymmetric (it spreads least along the grid axes and most along the diagonal), so
(b) is done for the points within 15 deg of the symmetry planes (phi = min(theta, 90 - theta),
the probe (3.2, 0, 0) has phi = 0: the reported radius), for all points, and for phi >= 30 deg. The length is
(a) (the top end is only elastically strained at the end). Also: the initial kinetic energy
from the material points' masses and velocities (must be 59.9e3 N mm for the quarter), the
final kinetic energy, the number of material points left on the grid.

Timing: each run is one fresh Kratos process, timed from this driver (interpreter, imports,
reading the .mdpa files written before the clock starts, material point generation, the
time loop); serial (``OMP_NUM_THREADS=1``).

    .venv/bin/python bench/peers/kratos_taylor.py --grid 0.8,0.5

Writes ``kratos_taylor.csv`` and ``kratos_taylor.md`` into ``--out`` (default bench/peers/);
the Kratos inputs and a per-run JSON go to ``--work`` (default results/peers/kratos_taylor/).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
L, R = 32.4, 3.2  # mm
E, NU, RHO = 1.17e5, 0.35, 8.93e-9  # MPa, -, N s^2/mm^4
SIGMA_Y, H_ISO = 400.0, 100.0  # MPa
V0 = 227.0e3  # mm/s
T_END = 8.0e-5  # s
BAND_RADIUS, BAND_LENGTH = (6.99, 7.24), (21.2, 21.7)  # mm
REF_RADIUS, REF_LENGTH = 7.115, 21.45  # mm, band middles
KE_QUARTER = 0.25 * 0.5 * RHO * math.pi * R**2 * L * V0**2  # N mm (59.96e3)
LAM = E * NU / ((1 + NU) * (1 - 2 * NU))
MU = E / (2 * (1 + NU))
C_P = math.sqrt((LAM + 2 * MU) / RHO)  # mm/s

# --------------------------------------------------------------------------- meshes


def quarter_disk_nodes(n: int, radius: float) -> np.ndarray:
    """(n+1)^2 points of the quarter disk: node (i, j) of the unit square's n x n grid mapped
    by rho = max(u, v), theta = pi/4 v/u (u >= v) or pi/2 - pi/4 u/v (v > u). The square's
    edges u = 0 / v = 0 go to the symmetry lines, the edges u = 1 / v = 1 to the arc."""
    u, v = np.meshgrid(np.arange(n + 1) / n, np.arange(n + 1) / n, indexing="ij")
    rho = np.maximum(u, v)
    with np.errstate(invalid="ignore", divide="ignore"):
        theta = np.where(u >= v, 0.25 * np.pi * v / np.where(u > 0, u, 1.0),
                         0.5 * np.pi - 0.25 * np.pi * u / np.where(v > 0, v, 1.0))
    theta[0, 0] = 0.0
    return np.stack([radius * rho * np.cos(theta), radius * rho * np.sin(theta)], axis=-1)  # (n+1, n+1, 2)


def body_mesh(nr: int, nz: int) -> tuple[np.ndarray, np.ndarray]:
    """Nodes (N, 3) and hexahedra (M, 8) of the quarter bar, Kratos' Hexahedra3D8 order
    (bottom face counter-clockwise seen from +z, then the top face)."""
    xy = quarter_disk_nodes(nr, R)
    zs = np.linspace(0.0, L, nz + 1)
    nxy = (nr + 1) ** 2
    nodes = np.concatenate([np.column_stack([xy.reshape(-1, 2), np.full(nxy, z)]) for z in zs])

    def nid(i, j, k):
        return k * nxy + i * (nr + 1) + j

    hexes = []
    for k in range(nz):
        for i in range(nr):
            for j in range(nr):
                q = [(i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)]
                hexes.append([nid(a, b, k) for a, b in q] + [nid(a, b, k + 1) for a, b in q])
    hexes = np.array(hexes)
    # orientation: (x1-x0) x (x3-x0) . (x4-x0) > 0; the concentric map keeps it for all cells
    # except possibly a mirror; flip each face's winding where needed.
    a, b, d, e = (nodes[hexes[:, c]] for c in (0, 1, 3, 4))
    neg = np.einsum("ij,ij->i", np.cross(b - a, d - a), e - a) < 0
    hexes[neg] = hexes[neg][:, [0, 3, 2, 1, 4, 7, 6, 5]]
    return nodes, hexes


def hex_volumes(nodes: np.ndarray, hexes: np.ndarray) -> np.ndarray:
    """Volumes of trilinear hexahedra by 2x2x2 Gauss quadrature (exact for them)."""
    g = 1.0 / math.sqrt(3.0)
    ref = np.array([[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1],
                    [-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]], float)
    x = nodes[hexes]  # (M, 8, 3)
    vol = np.zeros(len(hexes))
    for xi in (-g, g):
        for eta in (-g, g):
            for zeta in (-g, g):
                p = np.array([xi, eta, zeta])
                dN = np.empty((8, 3))
                for c in range(8):
                    f = 1 + ref[c] * p
                    dN[c] = ref[c] * np.array([f[1] * f[2], f[0] * f[2], f[0] * f[1]]) / 8.0
                J = np.einsum("mcd,ce->mde", x, dN)
                vol += np.linalg.det(J)
    return vol


def grid_mesh(h: float, full: bool = False) -> tuple[np.ndarray, np.ndarray, tuple[int, int, int]]:
    """Structured hexahedral background grid on [0, X]^2 x [0, Z], spacing h."""
    nx = math.ceil(9.6 / h - 1e-9)
    nzg = math.ceil((L + h) / h - 1e-9)
    xs = np.arange(nx + 1) * h
    if full:  # [-X, X]^2 for the whole bar
        xs = np.arange(-nx, nx + 1) * h
        nx = 2 * nx
    zs = np.arange(nzg + 1) * h
    X, Y, Z = np.meshgrid(xs, xs, zs, indexing="ij")
    nodes = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])

    def nid(i, j, k):
        return (i * (nx + 1) + j) * (nzg + 1) + k

    i, j, k = np.meshgrid(np.arange(nx), np.arange(nx), np.arange(nzg), indexing="ij")
    i, j, k = i.ravel(), j.ravel(), k.ravel()
    hexes = np.column_stack([nid(i, j, k), nid(i + 1, j, k), nid(i + 1, j + 1, k), nid(i, j + 1, k),
                             nid(i, j, k + 1), nid(i + 1, j, k + 1), nid(i + 1, j + 1, k + 1),
                             nid(i, j + 1, k + 1)])
    return nodes, hexes, (nx, nx, nzg)


def _block(name: str, rows: list[str]) -> list[str]:
    return [f"Begin {name}"] + rows + [f"End {name.split()[0]}", ""]


def _sub(name: str, nodes, elements=()) -> list[str]:
    out = [f"Begin SubModelPart {name}"]
    out += _block("SubModelPartNodes", [str(i + 1) for i in nodes])[:-1]
    out += _block("SubModelPartElements", [str(i + 1) for i in elements])[:-1]
    out += _block("SubModelPartConditions", [])[:-1]
    return out + ["End SubModelPart", ""]


def write_mdpa(path: Path, nodes: np.ndarray, hexes: np.ndarray, element: str, prop: int,
               subs: dict[str, tuple]) -> None:
    lines = ["Begin ModelPartData", "End ModelPartData", "", f"Begin Properties {prop}", "End Properties", ""]
    lines += _block("Nodes", [f"{i + 1} {p[0]:.16g} {p[1]:.16g} {p[2]:.16g}" for i, p in enumerate(nodes)])
    lines += _block(f"Elements {element}",
                    [f"{e + 1} {prop} " + " ".join(str(v + 1) for v in c) for e, c in enumerate(hexes)])
    for name, (sn, se) in subs.items():
        lines += _sub(name, sn, se)
    path.write_text("\n".join(lines))


def write_case(work: Path, h: float, ppe: int, cfl: float, body_h: float | None = None,
               scheme: str = "central_difference", stress_update: str = "usf",
               compressible: bool = False, full: bool = False) -> dict:
    """Grid, body, materials and project parameters of one resolution; returns the sizes."""
    work.mkdir(parents=True, exist_ok=True)
    hb = body_h or h
    nr = max(2, round(R / hb))
    nz = max(4, round(L / hb))
    bn, bh = body_mesh(nr, nz)
    if full:  # whole bar: four copies rotated by 90 deg (duplicate nodes on the cuts are harmless,
        # the body mesh only seeds the material points)
        rot = [np.array([[c, -s_, 0], [s_, c, 0], [0, 0, 1]]) for c, s_ in ((1, 0), (0, 1), (-1, 0), (0, -1))]
        bh = np.concatenate([bh + q * len(bn) for q in range(4)])
        bn = np.concatenate([bn @ r.T for r in rot])
    vol = hex_volumes(bn, bh)
    if np.any(vol <= 0):
        raise ValueError("non-positive body hexahedron")
    write_mdpa(work / "taylor_Body.mdpa", bn, bh, "MPMUpdatedLagrangian3D8N", 1,
               {"Parts_bar": (range(len(bn)), range(len(bh)))})
    gn, gh, shape = grid_mesh(h, full)
    tol = 1e-9
    write_mdpa(work / "taylor_Grid.mdpa", gn, gh, "Element3D8N", 0,
               {"Parts_grid": (range(len(gn)), range(len(gh))),
                "wall": (np.flatnonzero(np.abs(gn[:, 2]) < tol), ()),
                "sym_x": (np.flatnonzero(np.abs(gn[:, 0]) < tol), ()),
                "sym_y": (np.flatnonzero(np.abs(gn[:, 1]) < tol), ())})
    materials = {"properties": [{
        "model_part_name": "Initial_MPM_Material.Parts_bar", "properties_id": 1,
        "Material": {
            "constitutive_law": {"name": "JohnsonCookThermalPlastic3DLaw"},
            "Variables": {
                "MATERIAL_POINTS_PER_ELEMENT": ppe, "DENSITY": RHO, "YOUNG_MODULUS": E,
                "POISSON_RATIO": NU, "THICKNESS": 1.0,
                # sigma_y = (A + B eps_p^n) (1 + C ln(rate/ref)) (1 - T*^m): A, B = H, n = 1, C = 0
                "JC_PARAMETER_A": SIGMA_Y, "JC_PARAMETER_B": H_ISO, "JC_PARAMETER_n": 1.0,
                "JC_PARAMETER_C": 0.0, "REFERENCE_STRAIN_RATE": 1.0,
                # Taylor-Quinney 0: no plastic heating, thermal factor 1 (law skips thermal terms)
                "TAYLOR_QUINNEY_COEFFICIENT": 0.0, "JC_PARAMETER_m": 1.0,
                "REFERENCE_TEMPERATURE": 293.0, "MELD_TEMPERATURE": 1356.0, "TEMPERATURE": 293.0,
                "SPECIFIC_HEAT": 3.85e8},  # mm^2/(s^2 K); unused with TQ = 0
            "Tables": {}}}]}
    (work / "taylor_materials.json").write_text(json.dumps(materials, indent=2))
    dt_max = cfl * h / C_P
    nsteps = math.ceil(T_END / dt_max)
    dt = T_END / nsteps
    vec = "assign_vector_variable_process"

    def fix(part, comp):
        c = [False, False, False]
        c[comp] = True
        val = [None, None, None]
        val[comp] = 0.0
        return {"python_module": vec, "kratos_module": "KratosMultiphysics",
                "Parameters": {"model_part_name": f"Background_Grid.{part}", "variable_name": "DISPLACEMENT",
                               "constrained": c, "value": val, "interval": [0.0, "End"]}}

    params = {
        "problem_data": {"problem_name": "taylor", "parallel_type": "OpenMP", "echo_level": 0,
                         "start_time": 0.0, "end_time": T_END - 0.5 * dt},
        "solver_settings": {
            "solver_type": "Dynamic", "time_integration_method": "explicit",
            "scheme_type": scheme, "stress_update": stress_update,
            "model_part_name": "MPM_Material", "domain_size": 3, "echo_level": 0,
            "analysis_type": "linear", "compressible": compressible, "pressure_dofs": False,
            "model_import_settings": {"input_type": "mdpa", "input_filename": str(work / "taylor_Body")},
            "grid_model_import_settings": {"input_type": "mdpa", "input_filename": str(work / "taylor_Grid")},
            "material_import_settings": {"materials_filename": str(work / "taylor_materials.json")},
            "time_stepping": {"time_step": dt},
        },
        "processes": {
            "constraints_process_list": [fix("wall", 2)] + ([] if full else [fix("sym_x", 0), fix("sym_y", 1)]),
            "loads_process_list": [],
            "list_other_processes": [{
                "python_module": "assign_initial_velocity_to_material_point_process",
                "kratos_module": "KratosMultiphysics.MPMApplication",
                "Parameters": {"model_part_name": "Initial_MPM_Material.Parts_bar",
                               "modulus": V0, "direction": [0.0, 0.0, -1.0]}}],
        },
        "output_processes": {},
    }
    (work / "ProjectParameters.json").write_text(json.dumps(params, indent=2))
    return {"h": h, "body_nr": nr, "body_nz": nz, "body_hex": len(bh), "body_volume": float(vol.sum()),
            "ppe": ppe, "grid_cells": len(gh), "grid_shape": shape, "grid_nodes": len(gn),
            "dt": dt, "nsteps": nsteps, "cfl": cfl}


# --------------------------------------------------------------------------- worker (Kratos venv)


def kratos_worker(work: str, history_every: int) -> dict:
    t0 = time.perf_counter()
    import KratosMultiphysics as KM
    import KratosMultiphysics.MPMApplication as MPM
    from KratosMultiphysics.MPMApplication.mpm_analysis import MpmAnalysis

    KM.Logger.GetDefaultOutput().SetSeverity(KM.Logger.Severity.WARNING)
    t_import = time.perf_counter() - t0
    params = KM.Parameters(Path(work, "ProjectParameters.json").read_text())

    def snapshot(mp):
        pi = mp.ProcessInfo
        ids, x, v, m = [], [], [], []
        for el in mp.Elements:
            ids.append(el.Id)
            x.append(el.CalculateOnIntegrationPoints(MPM.MP_COORD, pi)[0])
            v.append(el.CalculateOnIntegrationPoints(MPM.MP_VELOCITY, pi)[0])
            m.append(el.CalculateOnIntegrationPoints(MPM.MP_MASS, pi)[0])
        return np.array(ids), np.array(x), np.array(v), np.array(m)

    history = []

    class Taylor(MpmAnalysis):
        def FinalizeSolutionStep(self):
            super().FinalizeSolutionStep()
            step = self._GetSolver().GetComputingModelPart().ProcessInfo[KM.STEP]
            if history_every and step % history_every == 0:
                mp = self._GetSolver().GetComputingModelPart()
                _, x, v, m = snapshot(mp)
                history.append({"t": self.time, "ke": float(0.5 * (m * (v**2).sum(1)).sum()),
                                "zmax": float(x[:, 2].max()),
                                "rmax": float(np.hypot(x[:, 0], x[:, 1]).max()), "n_mp": len(m)})

    model = KM.Model()
    analysis = Taylor(model, params)
    t1 = time.perf_counter()
    analysis.Initialize()
    mp = model["MPM_Material"]
    ids0, x0, v0, m0 = snapshot(mp)
    t2 = time.perf_counter()
    analysis.RunSolutionLoop()
    t3 = time.perf_counter()
    analysis.Finalize()
    ids1, x1, v1, m1 = snapshot(mp)
    eps = [el.CalculateOnIntegrationPoints(MPM.MP_EQUIVALENT_PLASTIC_STRAIN, mp.ProcessInfo)[0]
           for el in mp.Elements]
    np.savez(Path(work, "material_points.npz"), ids0=ids0, x0=x0, v0=v0, m0=m0,
             ids1=ids1, x1=x1, v1=v1, m1=m1, eps=np.array(eps))
    return {"import_s": t_import, "init_s": t2 - t1, "loop_s": t3 - t2, "t_final": analysis.time,
            "n_mp0": len(ids0), "n_mp1": len(ids1), "mass0": float(m0.sum()),
            "ke0": float(0.5 * (m0 * (v0**2).sum(1)).sum()), "ke1": float(0.5 * (m1 * (v1**2).sum(1)).sum()),
            "eps_max": float(np.max(eps)), "history": history}


# --------------------------------------------------------------------------- post-processing


def measure(npz: Path, h_body: float) -> dict:
    d = np.load(npz)
    pos0 = {int(i): p for i, p in zip(d["ids0"], d["x0"], strict=True)}
    ids1, x1 = d["ids1"], d["x1"]
    X0 = np.array([pos0[int(i)] for i in ids1])
    r0, r1 = np.hypot(X0[:, 0], X0[:, 1]), np.hypot(x1[:, 0], x1[:, 1])
    # (a) nearest material points to the probes, shifted by their initial offset
    k_rim = int(np.argmin(np.linalg.norm(X0 - np.array([R, 0.0, 0.0]), axis=1)))
    k_top = int(np.argmin(np.linalg.norm(X0 - np.array([0.0, 0.0, L]), axis=1)))
    rim_a = r1[k_rim] + (R - r0[k_rim])
    len_a = x1[k_top, 2] + (L - X0[k_top, 2])
    # (b) affine extrapolation of the final radius over the outer-bottom corner to (R, 0), in
    # three azimuthal bins of phi = min(theta, 90 deg - theta) (the foot is not axisymmetric:
    # it spreads least along the grid axes, most along the diagonal): near the symmetry planes
    # (phi <= 15 deg, the probe (3.2, 0, 0) is at phi = 0), all, near the diagonal (phi >= 30 deg)
    th = np.degrees(np.arctan2(X0[:, 1], X0[:, 0]))
    phi = np.minimum(th % 90.0, 90.0 - th % 90.0)
    corner = (r0 >= R - h_body) & (X0[:, 2] <= h_body)

    def extrapolate(sel):
        A = np.column_stack([np.ones(sel.sum()), r0[sel], X0[:, 2][sel]])
        coef, *_ = np.linalg.lstsq(A, r1[sel], rcond=None)
        return float(coef @ np.array([1.0, R, 0.0]))

    rim_b = extrapolate(corner & (phi <= 15.0))
    rim_all = extrapolate(corner)
    rim_diag = extrapolate(corner & (phi >= 30.0))
    foot = x1[:, 2] <= h_body
    return {"radius_mp": float(r1[k_rim]), "radius_mp_shifted": float(rim_a), "radius": rim_b,
            "radius_all_azimuths": rim_all, "radius_diagonal": rim_diag,
            "rim_mp_initial": [float(r0[k_rim]), float(X0[k_rim, 2]), float(th[k_rim])],
            "corner_points": int(corner.sum()), "corner_points_probe": int((corner & (phi <= 15.0)).sum()),
            "radius_max_foot": float(r1[foot].max()) if foot.any() else float("nan"),
            "length_mp": float(x1[k_top, 2]), "length": float(len_a),
            "top_mp_initial_z": float(X0[k_top, 2]), "zmax": float(x1[:, 2].max())}


# --------------------------------------------------------------------------- driver


def run_case(h: float, args, work_root: Path) -> dict:
    work = work_root / f"h{h:g}"
    info = write_case(work, h, args.ppe, args.cfl, args.body_h, args.scheme, args.stress_update,
                      args.compressible, args.full)
    print(f"h = {h:g} mm: body {info['body_hex']} hexes ({info['body_hex'] * args.ppe} material points), "
          f"grid {info['grid_cells']} cells, dt {info['dt']:.3e} s x {info['nsteps']} steps", flush=True)
    env = dict(os.environ, OMP_NUM_THREADS=str(args.kratos_threads))
    cmd = [args.kratos_python, str(Path(__file__).resolve()), "--worker", str(work),
           "--history-every", str(args.history_every)]
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=work, check=False)  # returncode read below
    wall = time.perf_counter() - t0
    (work / "kratos_stdout.txt").write_text(p.stdout)
    (work / "kratos_stderr.txt").write_text(p.stderr)
    if p.returncode != 0:
        raise RuntimeError(f"Kratos failed (h = {h}):\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}")
    out = json.loads([ln for ln in p.stdout.splitlines() if ln.startswith("{")][-1])
    res = measure(work / "material_points.npz", args.body_h or h)
    (work / "result.json").write_text(json.dumps({"info": info, "kratos": out, "measure": res}, indent=2))
    row = {"grid_h_mm": h, "body_hex": info["body_hex"], "material_points": out["n_mp0"],
           "material_points_end": out["n_mp1"], "grid_cells": info["grid_cells"], "dt_s": info["dt"],
           "steps": info["nsteps"], "t_final_s": out["t_final"], "ke0_Nmm": out["ke0"],
           "ke0_error": out["ke0"] / (KE_QUARTER * (4 if args.full else 1)) - 1.0, "ke_end_Nmm": out["ke1"],
           "ke0_vs_mesh": out["ke0"] / (0.5 * RHO * info["body_volume"] * V0**2) - 1.0,
           "radius_mm": res["radius"], "radius_all_azimuths_mm": res["radius_all_azimuths"],
           "radius_diagonal_mm": res["radius_diagonal"], "radius_mp_shifted_mm": res["radius_mp_shifted"],
           "radius_mp_mm": res["radius_mp"], "radius_max_foot_mm": res["radius_max_foot"],
           "length_mm": res["length"], "length_mp_mm": res["length_mp"],
           "radius_error": res["radius"] / REF_RADIUS - 1.0, "length_error": res["length"] / REF_LENGTH - 1.0,
           "eps_max": out["eps_max"], "process_s": wall, "loop_s": out["loop_s"], "init_s": out["init_s"],
           "import_s": out["import_s"], "ppe": args.ppe, "cfl": args.cfl}
    print(f"  radius {row['radius_mm']:.3f} mm (all azimuths {row['radius_all_azimuths_mm']:.3f}, diagonal "
          f"{row['radius_diagonal_mm']:.3f}, nearest point shifted {row['radius_mp_shifted_mm']:.3f}, "
          f"max foot point {row['radius_max_foot_mm']:.3f}), length {row['length_mm']:.3f} mm, "
          f"KE0 {row['ke0_Nmm']:.1f} N mm ({100 * row['ke0_error']:+.2f} %), KE end {row['ke_end_Nmm']:.1f}, "
          f"points {row['material_points']} -> {row['material_points_end']}, process {wall:.1f} s "
          f"(loop {out['loop_s']:.1f} s)", flush=True)
    return row


def markdown(rows: list[dict]) -> str:
    out = [("| grid h [mm] | material points | grid cells | steps | base radius at the probe [mm] | error | "
            "length [mm] | error | process [s] |"),
           "|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        out.append(f"| {r['grid_h_mm']:g} | {r['material_points']:,} | {r['grid_cells']:,} | {r['steps']:,} | "
                   f"{r['radius_mm']:.3f} | {100 * r['radius_error']:+.1f} % | "
                   f"{r['length_mm']:.3f} | {100 * r['length_error']:+.1f} % | {r['process_s']:.1f} |"
                   .replace(",", " "))
    out += ["", ("Errors against the band middles 7.115 mm (radius, band 6.99–7.24) and 21.45 mm "
                 "(length, band 21.2–21.7). Base radius at the probe: affine least-squares extrapolation "
                 "r(r₀, z₀) of the final radius of the material points in the outer-bottom corner "
                 "(r₀ ≥ R − h, z₀ ≤ h) within 15° of the symmetry planes, evaluated at the rim (3.2, 0); "
                 "length: final z of the material point nearest (0, 0, 32.4) plus its initial offset."), "",
            ("| grid h [mm] | radius, all azimuths | radius, near the diagonal (φ ≥ 30°) | "
             "nearest point to the probe: r (+ offset) | length, nearest point | KE₀ [N mm] | "
             "KE₀ / ½ρV_mesh v₀² − 1 | KE end [N mm] | max ε_p | points lost | dt [s] | loop [s] |"),
            "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        out.append(f"| {r['grid_h_mm']:g} | {r['radius_all_azimuths_mm']:.3f} | {r['radius_diagonal_mm']:.3f} | "
                   f"{r['radius_mp_mm']:.3f} ({r['radius_mp_shifted_mm']:.3f}) | {r['length_mp_mm']:.3f} | "
                   f"{r['ke0_Nmm']:.1f} | {r['ke0_vs_mesh']:.1e} | {r['ke_end_Nmm']:.0f} | {r['eps_max']:.2f} | "
                   f"{r['material_points'] - r['material_points_end']} | {r['dt_s']:.3g} | {r['loop_s']:.1f} |")
    return "\n".join(out) + "\n"


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--grid", default="0.8,0.5", help="background grid spacings [mm], comma separated")
    p.add_argument("--ppe", type=int, default=8, help="material points per body hexahedron (1, 8, 27)")
    p.add_argument("--body-h", type=float, default=None, help="body element size [mm] (default: grid h)")
    p.add_argument("--cfl", type=float, default=0.3, help="dt = cfl * h / c_p")
    p.add_argument("--scheme", default="central_difference", choices=["central_difference", "forward_euler"])
    p.add_argument("--stress-update", default="usf", choices=["usf", "usl", "musl"],
                   help="with forward_euler only (central_difference is USF)")
    p.add_argument("--compressible", action="store_true",
                   help="Kratos' compressible explicit kinematics (volume update + stress / det F each step)")
    p.add_argument("--full", action="store_true",
                   help="whole bar on a [-X, X]^2 grid, no symmetry planes (diagnostic of the foot's anisotropy)")
    p.add_argument("--out", default=str(HERE))
    p.add_argument("--work", default=str(ROOT / "results" / "peers" / "kratos_taylor"))
    p.add_argument("--kratos-python", default=str(ROOT / ".venv-kratos" / "bin" / "python"))
    p.add_argument("--kratos-threads", type=int, default=1)
    p.add_argument("--history-every", type=int, default=0, help="record KE, z_max every N steps (0: off)")
    p.add_argument("--no-write", action="store_true", help="do not write the CSV/markdown")
    p.add_argument("--worker", help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.worker:
        print(json.dumps(kratos_worker(a.worker, a.history_every)))
        return
    if not Path(a.kratos_python).exists():
        sys.exit(f"--kratos-python: {a.kratos_python} not found; install Kratos as bench/peers/README.md says")
    print(f"quarter bar: KE0 = {KE_QUARTER:.1f} N mm, c_p = {C_P:.4g} mm/s", flush=True)
    rows = [run_case(float(h), a, Path(a.work).resolve()) for h in a.grid.split(",")]
    if a.no_write:
        return
    out = Path(a.out)
    with open(out / "kratos_taylor.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    md = markdown(rows)
    (out / "kratos_taylor.md").write_text(md)
    print("\n" + md)


if __name__ == "__main__":
    main()
