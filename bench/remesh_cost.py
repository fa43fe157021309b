"""What one PFEM regeneration costs, step by step, next to a bare tessellation and a Newton solve.

For clouds of n particles (``--sizes``, default 10⁴ … 3·10⁵) in the unit cube [mm] — a jittered
grid whose boundary particles stay on the faces, tessellated once by constrained Delaunay with
the structured triangulation of the six faces (the "old" mesh) — carrying the state of a u–p
model (nodal u, Δu_prev, v, a [3 each], p [1] and the region flags; cell history bᵉ [9], J, ēᵖ,
plastic work), one :func:`pfemx.remesh.remesh` call is timed in total and per step:

    topology     boundary particles and faces of the old mesh
    refine       flagged elements (h_max = 1.5 × mean edge, plastic work > threshold on a band
                 of ≈ 5 % of the elements) and the midpoints of their longest edges
    interpolate  nodal values of the inserted particles (old shape functions)
    remove       local size, the k-d tree search for particles closer than 0.3 h, and the
                 compaction of the cloud (Cloud.take)
    delaunay     constrained Delaunay of the new cloud (gmsh HXT + exterior removal, checks)
    smooth       Laplacian smoothing where ēᵖ ≥ 0.5 (a quarter of the cube), re-interpolation
                 of the moved particles and re-tessellation
    quality      radius-ratio control: drop interior particles of slivers, repair or peel
                 boundary slivers, re-tessellate (a few rounds)
    transfer     cell history by the scene's rule (transfer_cells; default "sampled")
    report       volumes and qualities for the RemeshReport

The steps are timed inside the one call (the helper functions of the pipeline and its stages
are wrapped while it runs; a step spans from its first helper to the next step's), so their sum
is the total. Next
to it, in the same run and on the same (old) cloud: a bare ``gmsh.algorithm.tetrahedralize``
(HXT, ``Mesh.Algorithm3D`` = 10, one thread like pfemx's own calls: ``--hxt-threads``) without
and with the boundary triangles as constraint; and the
DOLFINx side of a regeneration on the new cloud — mesh distribution (``distribute_cloud``), the
model rebuild (``_Model`` of a quasi-static u–p J2-plastic uniaxial scene carrying the state;
forms from the JIT cache, warmed up on a small cloud first), gathering the cloud back
(``gather_cloud``) and ONE Newton solve (a step of 0.2 % stretch past yield) up to
``--newton-max`` particles ("—" above; serial MUMPS: ≈ 90 s at 3·10⁴ particles, ≈ 18 min and
15 GB at 10⁵). ``--linear gamg`` is offered (the Solver schema has it) but GMRES+GAMG does not
converge on the u–p saddle point here (marked ✗).

    python bench/remesh_cost.py                                   # 1e4 … 3e5, Newton to 5e4
    python bench/remesh_cost.py --newton-max 1.5e5                # Newton at 1e5 too (+18 min)
    python bench/remesh_cost.py --sizes 1e4,1e5,1e6 --newton-max 0
    python bench/remesh_cost.py --linear gamg
    python bench/remesh_cost.py --sizes 1e5 --newton-max 0 --whole-cloud-passes   # the old sliver passes

Writes ``remesh_cost.csv``, ``remesh_cost.png`` (time vs particles, log–log) and ``remesh_cost.md``
in ``--out`` after every size (a long run can be stopped) and prints the markdown tables (the
ratios remesh / tetrahedralize and remesh / Newton are of the same run) and the scaling
exponents (slope of log t over log n).
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import gc
import time
from pathlib import Path

import numpy as np

from pfemx._dolfinx import MPI
from pfemx.geometry import Body
from pfemx.remesh import Cloud, RemeshCriteria, RemeshError, delaunay, pipeline, remesh, stages, tetrahedralize
from pfemx.remesh.adapter import distribute_cloud, gather_cloud
from pfemx.remesh.quality import edges
from pfemx.scene import scene_from_dict
from pfemx.simulation import PHASES, _Model

STEPS = ("topology", "refine", "interpolate", "remove", "delaunay", "smooth", "quality", "transfer", "report")
#: the helpers of the pipeline and its stages that are timed; the first call of a marker opens a step
WRAPPED = ("boundary_particles", "boundary_faces", "edge_lengths", "insertion_points", "local_size", "too_close",
           "interpolate_nodal", "tetrahedralize", "laplacian_smoothing", "radius_ratio", "sliver_repair_points",
           "peel_boundary_slivers", "closest_cells", "transfer_cells", "volumes")
REGIONS = {"x0": (0, 0.0), "x1": (0, 1.0), "y0": (1, 0.0), "z0": (2, 0.0)}
WORK_THRESHOLD, EP_HOT = 1.0, 0.6


# ------------------------------------------------------------------------------------- the cloud
def box_faces(m: int) -> np.ndarray:
    """The boundary triangles of the (m+1)³ grid of the cube: two per boundary square."""
    idx = np.arange((m + 1) ** 3).reshape(m + 1, m + 1, m + 1)
    out = []
    for s in (idx[0], idx[-1], idx[:, 0], idx[:, -1], idx[:, :, 0], idx[:, :, -1]):
        a, b, c, d = s[:-1, :-1], s[1:, :-1], s[1:, 1:], s[:-1, 1:]
        out += [np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)]
    return np.concatenate(out)


def make_cloud(n: int, rng, jitter: float) -> tuple[Cloud, np.ndarray, float]:
    """The old mesh of ≈ n particles with its state; also the boundary triangles and the time of
    its constrained Delaunay (pfemx.remesh.tetrahedralize)."""
    m = max(2, round(n ** (1 / 3)) - 1)
    g = np.linspace(0.0, 1.0, m + 1)
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    interior = np.all((x > 1e-9) & (x < 1 - 1e-9), axis=1)
    x[interior] += rng.uniform(-jitter, jitter, (int(interior.sum()), 3)) / m
    faces = box_faces(m)
    t0 = time.perf_counter()
    cells = tetrahedralize(x, faces)
    t_setup = time.perf_counter() - t0
    nx, nc = len(x), len(cells)
    u_lin = np.column_stack([x[:, 0], -0.3 * x[:, 1], -0.3 * x[:, 2]])
    nodal = {"u": 1e-3 * u_lin, "du_prev": 1e-4 * u_lin,
             "v": np.column_stack([np.sin(np.pi * x[:, 0]), np.cos(np.pi * x[:, 1]), x[:, 2] ** 2]),
             "a": np.column_stack([x[:, 1] * x[:, 2], np.sin(x[:, 0] + x[:, 2]), np.exp(-x[:, 0])]),
             "s": np.zeros(nx)}
    on_b = np.any((x < 1e-9) | (x > 1 - 1e-9), axis=1)
    for name, (axis, value) in REGIONS.items():
        nodal[f"region:{name}"] = (np.abs(x[:, axis] - value) < 1e-9).astype(float)
    nodal["region:surface"] = on_b.astype(float)
    c = x[cells].mean(axis=1)
    cell_data = {"b": np.tile(np.eye(3).ravel(), (nc, 1)), "J": np.ones(nc),
                 "ep": np.where(c[:, 0] < 0.25, EP_HOT, 0.0),           # smoothing zone: x < 1/4
                 "work": np.where(np.abs(c[:, 0] - 0.6) < 0.025, 2.0 * WORK_THRESHOLD, 0.01)}  # band: 5 %
    return Cloud(x, cells, nodal, cell_data), faces, t_setup


def criteria_for(cloud: Cloud, local_passes: bool = True) -> RemeshCriteria:
    """What a scene's [remesh] with h_factor 1.5 and plastic_work = threshold gives (simulation._criteria)."""
    e = edges(cloud.cells)
    h_mean = float(np.linalg.norm(cloud.x[e[:, 1]] - cloud.x[e[:, 0]], axis=1).mean())
    return RemeshCriteria(h_max=1.5 * h_mean, refine_field="work", refine_threshold=WORK_THRESHOLD,
                          remove_fraction=0.3, smooth_field="ep", smooth_threshold=0.5, min_quality=0.05,
                          local_passes=local_passes)


# ------------------------------------------------------------------------------- timed remesh()
@contextlib.contextmanager
def traced():
    """Wrap the helpers of the pipeline and its stages (and the gmsh call inside tetrahedralize) to
    log (name, t0, t1)."""
    log, saved = [], {}

    def wrap(module, name, label):
        f = getattr(module, name)
        saved[(module, name)] = f

        def timed(*args, **kw):
            t0 = time.perf_counter()
            try:
                return f(*args, **kw)
            finally:
                log.append((label, t0, time.perf_counter()))
        setattr(module, name, timed)

    for module in (pipeline, stages):
        for name in WRAPPED:
            if hasattr(module, name):
                wrap(module, name, name)
    wrap(delaunay, "_gmsh_tetrahedralize", "gmsh")
    try:
        yield log
    finally:
        for (module, name), f in saved.items():
            setattr(module, name, f)


def step_times(log: list, t_start: float, t_end: float) -> dict:
    """Per-step wall times from the call log of one remesh() (steps bounded by marker calls)."""
    ev = sorted((e for e in log if e[0] != "gmsh"), key=lambda e: e[1])

    def first(name, edge="start", after=-np.inf):
        for label, t0, t1 in ev:
            if label == name and t0 >= after:
                return t0 if edge == "start" else t1
        return None

    # transfer: the pipeline's transfer_cells call (any rule); older pipelines called closest_cells
    tc = first("transfer_cells")
    if tc is not None:
        after_tc = first("transfer_cells", "end")
    else:
        tc = first("closest_cells")
        after_tc = next((t0 for _, t0, _ in ev if tc is not None and t0 > tc), None)
    marks = [t_start, first("boundary_faces", "end"), first("interpolate_nodal"), first("local_size"),
             first("tetrahedralize"), first("tetrahedralize", "end"), first("radius_ratio"), tc, after_tc, t_end]
    b = [t_start]  # a step whose marker is missing (pipeline changed) gets zero time
    for v in marks[1:]:
        b.append(max(b[-1], v if v is not None else b[-1]))
    out = {f"{s}_s": b[i + 1] - b[i] for i, s in enumerate(STEPS)}

    def inside(label, lo, hi, src=log):
        return sum(t1 - t0 for lab, t0, t1 in src if lab == label and lo <= t0 < hi)

    out["tet_calls"] = sum(1 for e in log if e[0] == "tetrahedralize")
    out["tet_total_s"] = inside("tetrahedralize", t_start, t_end)
    out["gmsh_total_s"] = inside("gmsh", t_start, t_end)
    out["smooth_move_s"] = inside("laplacian_smoothing", b[5], b[6])
    out["smooth_interp_s"] = inside("interpolate_nodal", b[5], b[6])
    out["smooth_tet_s"] = inside("tetrahedralize", b[5], b[6])
    out["quality_tet_s"] = inside("tetrahedralize", b[6], b[7])
    out["quality_repair_s"] = inside("sliver_repair_points", b[6], b[7])
    out["quality_peel_s"] = inside("peel_boundary_slivers", b[6], b[7])
    out["boundary_faces_total_s"] = inside("boundary_faces", t_start, t_end) + \
        inside("boundary_particles", t_start, t_end)
    return out


def bare_hxt(x: np.ndarray, faces: np.ndarray, threads: int) -> dict:
    """gmsh.algorithm.tetrahedralize on numpy arrays, gmsh initialized outside the timing."""
    import gmsh

    gmsh.initialize(interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.option.setNumber("General.Verbosity", 1)
        gmsh.option.setNumber("Mesh.Algorithm3D", 10)
        gmsh.option.setNumber("General.NumThreads", threads)  # pfemx's own calls use one thread
        flat = np.ascontiguousarray(x, dtype=float).ravel()
        tri = (np.asarray(faces, dtype=np.uint64) + 1).ravel()
        with delaunay._silenced_c_output():
            t0 = time.perf_counter()
            tets, _ = gmsh.algorithm.tetrahedralize(flat)
            t1 = time.perf_counter()
            ctets, steiner = gmsh.algorithm.tetrahedralize(flat, tri)
            t2 = time.perf_counter()
    finally:
        gmsh.finalize()
    return {"hxt_s": t1 - t0, "hxt_tets": len(tets) // 4, "hxt_constrained_s": t2 - t1,
            "hxt_constrained_tets": len(ctets) // 4, "hxt_steiner": len(steiner) // 3}


# ---------------------------------------------------------------------------------- DOLFINx side
def uniaxial_scene(linear: str):
    """Quasi-static u–p, neo-Hookean J2 plasticity; x = 1 pulled by 3 µm in the step (dt = 1e-6)."""
    return scene_from_dict({
        "title": "remesh_cost",
        "geometry": {"type": "box", "lower": [0, 0, 0], "upper": [1, 1, 1], "divisions": [2, 2, 2]},
        "regions": {**{k: {"plane": {"axis": "xyz"[a], "value": v}} for k, (a, v) in REGIONS.items()},
                    "surface": {"all": True}},
        "material": {"law": "neo_hookean", "E": 2.0e5, "nu": 0.3},
        "plasticity": {"hardening": "linear", "sigma_y": 300.0, "H": 1000.0},
        "formulation": {"type": "u-p"},
        "bc": [{"region": r, "type": "symmetry"} for r in ("x0", "y0", "z0")]
        + [{"region": "x1", "type": "displacement", "ux": "3.0e3*t"}],
        "time": {"end": 1e-5, "dt": 1e-6},
        "solver": {"linear": linear},
        "output": {"fields": False},
    })


def dolfinx_side(comm, scene, cloud: Cloud | None, newton: bool) -> dict:
    """distribute_cloud, model rebuild with the state, gather_cloud and (optionally) one Newton solve."""
    def timed(f):
        comm.Barrier()
        t0 = time.perf_counter()
        v = f()
        return v, comm.allreduce(time.perf_counter() - t0, op=MPI.MAX)

    local, t_dist = timed(lambda: distribute_cloud(comm, cloud))
    timers = dict.fromkeys(PHASES + ("thermal", "remesh"), 0.0)

    def build():
        regions = {name: local.nodal[f"region:{name}"] > 0.5 for name in scene.regions}
        return _Model(scene, Body(local.mesh, node_ids=local.ids, node_regions=regions), timers, state=local)

    model, t_model = timed(build)
    out = {"distribute_s": t_dist, "rebuild_s": t_model, "dofs": model.n_dofs}
    _, out["gather_s"] = timed(lambda: gather_cloud(model.mech.mesh, model.mech.node_ids, *model.state()))
    if newton:
        before = dict(timers)
        dt = scene.time.dt

        def solve():
            model.begin_step(dt, dt)
            model.predict(dt, None)
            return model.solver.solve()

        res, out["newton_s"] = timed(solve)
        out.update(newton_its=res.iterations, newton_converged=bool(res.converged),
                   **{f"newton_{p}_s": comm.allreduce(timers[p] - before[p], op=MPI.MAX)
                      for p in ("assembly", "solve", "constitutive")})
    model.destroy()
    return out


# ---------------------------------------------------------------------------------------- a size
def measure(comm, scene, n: int, rng, jitter: float, newton_max: float, hxt_threads: int = 1,
            local_passes: bool = True) -> dict:
    row: dict = {"n_target": n}
    new = None
    if comm.rank == 0:
        cloud, faces, row["setup_tet_s"] = make_cloud(n, rng, jitter)
        row.update(particles=cloud.n_particles, cells=cloud.n_cells, boundary_faces=len(faces))
        row.update(bare_hxt(cloud.x, faces, hxt_threads))
        crit = criteria_for(cloud, local_passes)
        try:
            with traced() as log:
                t0 = time.perf_counter()
                new, rep = remesh(cloud, crit)
                t1 = time.perf_counter()
            row.update(remesh_s=t1 - t0, **step_times(log, t0, t1), inserted=rep.inserted, removed=rep.removed,
                       smoothed=rep.smoothed, particles_after=rep.particles_after, cells_after=rep.cells_after,
                       min_quality=rep.min_quality, slivers=rep.slivers, peeled=getattr(rep, "peeled", ""),
                       sliver_passes=rep.sliver_passes, local_passes=rep.local_passes,
                       volume_error=abs(rep.volume_after - rep.volume_before) / rep.volume_before)
        except RemeshError as err:  # keep the old mesh, as simulation.regenerate does
            row.update(remesh_s=float("nan"), error=str(err))
            new = cloud
        del cloud
    row = comm.bcast(row, root=0)
    newton = row.get("particles_after", row["particles"]) <= newton_max
    row.update(dolfinx_side(comm, scene, new, newton))
    del new
    gc.collect()
    if "newton_s" in row:
        row["remesh_per_newton"] = row["remesh_s"] / row["newton_s"]
    row["remesh_per_hxt"] = row["remesh_s"] / row["hxt_s"]
    row["remesh_per_hxt_constrained"] = row["remesh_s"] / row["hxt_constrained_s"]
    row["ranks"] = comm.size
    return row


# ------------------------------------------------------------------------------------ reporting
def slope(rows: list[dict], key: str) -> float:
    pts = [(r["particles"], r[key]) for r in rows if np.isfinite(r.get(key, np.nan)) and r.get(key, 0) > 0]
    if len(pts) < 2:
        return float("nan")
    n, t = np.log(np.array(pts)).T
    return float(np.polyfit(n, t, 1)[0])


SERIES = [(f"{s}_s", s, "-") for s in STEPS] + [
    ("remesh_s", "remesh() total", "k-"), ("hxt_s", "bare HXT", "k--"),
    ("hxt_constrained_s", "bare HXT, constrained", "k:"), ("distribute_s", "distribute_cloud", "-."),
    ("rebuild_s", "model rebuild", "-."), ("newton_s", "one Newton solve", "r-")]


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 5.5), dpi=120)
    tab20 = plt.get_cmap("tab20").colors
    ax.set_prop_cycle(color=tab20[::2] + tab20[1::2])  # ten distinct colours first
    for key, label, style in SERIES:
        pts = [(r["particles"], r[key]) for r in rows if key in r and np.isfinite(r[key]) and r[key] > 0]
        if pts:
            n, t = zip(*pts, strict=True)
            lw = 2.0 if key in ("remesh_s", "hxt_s", "newton_s") else 1.0
            ax.loglog(n, t, style, marker="o", ms=3, lw=lw, label=f"{label} (n^{slope(rows, key):.2f})")
    ax.set_xlabel("particles of the old cloud")
    ax.set_ylabel("wall time [s]")
    ax.set_title(f"PFEM regeneration cost, unit cube ({rows[0]['ranks']} rank(s))")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def tables(rows: list[dict]) -> str:
    def f(v, fmt="{:.3g}"):
        return "—" if v is None or (isinstance(v, float) and not np.isfinite(v)) else fmt.format(v)

    out = ["| particles | cells | inserted / removed / smoothed | " + " | ".join(STEPS) + " | remesh() [s] |",
           "|---:|---:|---:|" + "---:|" * len(STEPS) + "---:|"]
    for r in rows:
        out.append(f"| {r['particles']} | {r['cells']} | {r.get('inserted', '—')} / {r.get('removed', '—')} / "
                   f"{r.get('smoothed', '—')} | " + " | ".join(f(r.get(f"{s}_s")) for s in STEPS)
                   + f" | {f(r['remesh_s'])} |")
    out += ["", ("| particles | remesh() [s] | HXT inside remesh() [s] (calls) | bare HXT [s] | HXT constr. [s] | "
                 "remesh / HXT | distribute [s] | rebuild [s] | dofs | Newton [s] (its) | remesh / Newton |"),
            "|---:|" + "---:|" * 10]
    for r in rows:
        nw = "—"
        if "newton_s" in r:  # ✗: SNES did not converge (e.g. GAMG on the u–p saddle point)
            nw = f"{f(r['newton_s'])} ({r['newton_its']}{'' if r['newton_converged'] else ', ✗'})"
        out.append(f"| {r['particles']} | {f(r['remesh_s'])} | "
                   f"{f(r.get('gmsh_total_s'))} ({r.get('tet_calls', '—')}) | "
                   f"{f(r['hxt_s'])} | {f(r['hxt_constrained_s'])} | "
                   f"{f(r['remesh_per_hxt'], '{:.1f}')} | {f(r['distribute_s'])} | {f(r['rebuild_s'])} | "
                   f"{r['dofs']} | {nw} | {f(r.get('remesh_per_newton'), '{:.2f}')} |")
    out += ["", "scaling exponents (t ∝ n^k): " + ", ".join(
        f"{label} {slope(rows, key):.2f}" for key, label, _ in SERIES if any(key in r for r in rows))]
    return "\n".join(out)


def save(rows: list[dict], out: Path, note: str) -> None:
    """CSV, PNG and markdown table of the sizes done so far (a long run can be stopped)."""
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with open(out / "remesh_cost.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys, restval="")
        w.writeheader()
        w.writerows(rows)
    plot(rows, out / "remesh_cost.png")
    (out / "remesh_cost.md").write_text(tables(rows) + f"\n\n{note}\n")


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="results/remesh_cost")
    p.add_argument("--sizes", default="1e4,3e4,1e5,3e5", help="particle counts (rounded to (m+1)³ grids)")
    p.add_argument("--newton-max", type=float, default=5e4, help="largest cloud (after remesh) with a Newton solve")
    p.add_argument("--linear", default="mumps", choices=("mumps", "gamg"), help="linear solver of the Newton step")
    p.add_argument("--jitter", type=float, default=0.25, help="interior jitter, fraction of the grid spacing")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--whole-cloud-passes", action="store_true",
                   help="re-tessellate the whole cloud in every sliver pass (RemeshCriteria.local_passes = False)")
    p.add_argument("--hxt-threads", type=int, default=1,
                   help="General.NumThreads of the bare HXT calls (pfemx.remesh.delaunay uses 1; 0: all cores)")
    a = p.parse_args()
    comm = MPI.COMM_WORLD
    sizes = [int(float(v)) for v in a.sizes.split(",")]
    scene = uniaxial_scene(a.linear)
    rng = np.random.default_rng(a.seed)
    measure(comm, scene, 1000, rng, a.jitter, np.inf)  # warm-up: JIT-compile every form, load gmsh
    rows = []
    out = Path(a.out)
    if comm.rank == 0:
        out.mkdir(parents=True, exist_ok=True)
    for n in sizes:
        t0 = time.perf_counter()
        rows.append(measure(comm, scene, n, rng, a.jitter, a.newton_max, a.hxt_threads, not a.whole_cloud_passes))
        if comm.rank == 0:
            r = rows[-1]
            print(f"n = {r['particles']}: remesh {r['remesh_s']:.2f} s, HXT {r['hxt_s']:.2f} s, "
                  f"Newton {r.get('newton_s', float('nan')):.2f} s; {time.perf_counter() - t0:.1f} s in all",
                  flush=True)
            save(rows, out, f"{comm.size} rank(s), linear solver {a.linear}")  # after every size
    if comm.rank == 0:
        print()
        print((out / "remesh_cost.md").read_text())
        print(f"CSV, PNG and table in {out}/")


if __name__ == "__main__":
    main()
