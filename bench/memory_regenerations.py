"""Memory over a long remeshed run: resident set size (RSS) across 1 000 PFEM regenerations.

The scene is the Taylor impact (``demos/taylor/taylor.toml``: u–p, J2, Newmark, the frictionless
wall) coarsened to ``--size`` (default 2.0 mm: 138 particles, 294 tets) and regenerated after
every step (``remesh.every = 1``), ``output.fields = false``; ``time.end`` gives
``--regenerations`` + 1 steps of the demo's Δt (the last step has no regeneration). The bar hits
the wall at ``--velocity`` (50 m/s by default; at the demo's 227 m/s the coarse bar spends its
regenerations in sliver fallbacks and cutbacks and 1 000 of them take ≈ 40 min here). It is one
ordinary :func:`pfemx.run` into a temporary folder (history and the final checkpoint are
written, then removed), not a loop over :func:`pfemx.simulation.regenerate`: the step control,
the model kept until a step converges on the new mesh, the history rows and the writers all
take part.

:func:`pfemx.simulation.regenerate` is wrapped (the run looks it up at each call) to count the
regenerations that built a new model (those whose tessellation failed keep the mesh and are
counted apart). After every ``--sample-every``-th one, on every rank, after ``gc.collect()``, it
records:

    rss_mb              VmRSS of /proc/self/status [MB]
    petsc_live          petsc4py objects reachable from Python and not destroyed (handle ≠ 0),
                        with the three most common types (petsc_types)
    petsc_garbage       PETSc objects in petsc4py's garbage list of COMM_WORLD and of the current
    petsc_garbage_mesh  mesh's communicator (freed by the Python GC on a parallel communicator and
                        waiting for PETSc.garbage_cleanup; always 0 in serial)
    meshes, forms       DOLFINx meshes and compiled forms alive (an old model kept alive shows here;
                        2 meshes and 15 forms right after a regeneration: the new model and the old
                        one, kept until a step converges on the new mesh)
    rows_kb             what the run's history rows hold: they grow with the steps by design

The growth is (RSS at the last regeneration − RSS at ``--warmup`` regenerations) / RSS at the
warm-up. Writes ``memory.csv`` (one line per sample and rank; the line of regeneration −1 is after
the run) and ``memory.png`` into ``--out`` (default ``bench/memory_regenerations/``) and prints
one summary line (the largest growth over the ranks)::

    python bench/memory_regenerations.py                                           # ≈ 7 min
    mpiexec -n 2 python bench/memory_regenerations.py --regenerations 300 --warmup 50 --out results/memory_np2
    python bench/memory_regenerations.py --velocity 227 --regenerations 200         # the demo's impact
"""

from __future__ import annotations

import argparse
import collections
import csv
import gc
import shutil
import sys
import tempfile
import time
from pathlib import Path

import pfemx
import pfemx.simulation as sim
from pfemx._dolfinx import MPI, PETSc, fem
from pfemx._dolfinx import mesh as dmesh

ROOT = Path(__file__).resolve().parents[1]
VELOCITY = 50.0


def rss_mb() -> float:
    """Resident set size of this process [MB] (VmRSS in /proc/self/status)."""
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def census() -> dict:
    """Live petsc4py objects (not destroyed), DOLFINx meshes and forms, reachable from Python."""
    petsc = collections.Counter()
    meshes = forms = 0
    for o in gc.get_objects():
        if isinstance(o, PETSc.Object):
            if o.handle:
                petsc[type(o).__name__] += 1
        elif isinstance(o, dmesh.Mesh):
            meshes += 1
        elif isinstance(o, fem.Form):
            forms += 1
    return {"petsc_live": sum(petsc.values()),
            "petsc_types": " ".join(f"{k}:{v}" for k, v in petsc.most_common(3)),
            "meshes": meshes, "forms": forms}


def rows_kb(rows: list[dict]) -> float:
    """Bytes held by the history rows [kB]: the dicts, their keys' slots, floats and arrays."""
    n = 0
    for r in rows:
        n += sys.getsizeof(r)
        for v in r.values():
            n += v.nbytes + 112 if hasattr(v, "nbytes") else sys.getsizeof(v)
    return n / 1024.0


def garbage_count(comm) -> int:
    """Objects in petsc4py's garbage list of ``comm`` on this rank (parallel communicators only):
    the "Total entries" that ``PETSc.garbage_view`` prints (collective), read back from fd 1."""
    if comm.size == 1:
        return 0
    import os
    import re

    sys.stdout.flush()
    with tempfile.TemporaryFile(mode="w+") as tmp:
        saved = os.dup(1)
        try:
            os.dup2(tmp.fileno(), 1)
            PETSc.garbage_view(comm)
        finally:
            os.dup2(saved, 1)
            os.close(saved)
        tmp.seek(0)
        found = re.findall(r"Rank (\d+):: Total entries: (\d+)", tmp.read())
    return sum(int(n) for r, n in found if int(r) == comm.rank)


class Sampler:
    """Counts regenerations (wrapping pfemx.simulation.regenerate) and samples every ``every``."""

    def __init__(self, comm, every: int, total: int):
        """Wrap at once; :meth:`restore` unwraps."""
        self.comm, self.every, self.total = comm, every, total
        self.n, self.failed, self.samples, self.run = 0, 0, [], None
        self.t0 = time.perf_counter()
        self._orig = sim.regenerate
        self._orig_init = sim._Run.__init__
        sampler = self

        def regenerate(model, *args, **kw):
            out = sampler._orig(model, *args, **kw)
            if out[0] is model:  # the tessellation failed: the mesh is kept, nothing was rebuilt
                sampler.failed += 1
                return out
            sampler.n += 1
            if sampler.n % sampler.every == 0:
                sampler.sample()
            return out

        def init(run, *args, **kw):  # keep the _Run to read its history rows
            sampler._orig_init(run, *args, **kw)
            sampler.run = run

        sim.regenerate = regenerate
        sim._Run.__init__ = init
        self.sample()  # regeneration 0: after the first model, before any step (called from main)

    def restore(self):
        """Put back what was wrapped."""
        sim.regenerate = self._orig
        sim._Run.__init__ = self._orig_init

    def sample(self, after: bool = False):
        """Record one line of the CSV for this rank (``after``: the run has ended, regeneration −1)."""
        gc.collect()
        row = {"regeneration": -1 if after else self.n, "rank": self.comm.rank, "wall_s": time.perf_counter() - self.t0,
               "rss_mb": rss_mb(), "petsc_garbage": garbage_count(self.comm),
               "petsc_garbage_mesh": garbage_count(self.run.model.comm) if self.run is not None else 0, **census(),
               "rows_kb": rows_kb(self.run.rows) if self.run is not None else 0.0,
               "particles": self.run.model.n_particles if self.run is not None else 0}
        self.samples.append(row)
        if self.comm.rank == 0 and self.n % 100 == 0 and self.n and not after:
            print(f"  regeneration {self.n:5d}/{self.total}  RSS {row['rss_mb']:.1f} MB  PETSc objects "
                  f"{row['petsc_live']} (garbage {row['petsc_garbage']}, {row['petsc_garbage_mesh']})  meshes "
                  f"{row['meshes']}  forms {row['forms']}  particles {row['particles']}  {row['wall_s']:.0f} s",
                  flush=True)


def plot(rows: list[dict], path: Path, warmup: int, title: str) -> None:
    """RSS over the regenerations, one line per rank, with the +5 % line of the warm-up RSS."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.5), dpi=120)
    for rank in sorted({r["rank"] for r in rows}):
        pts = [(r["regeneration"], r["rss_mb"]) for r in rows if r["rank"] == rank]
        n, m = zip(*pts, strict=True)
        ax.plot(n, m, "-", lw=1.2, label=f"RSS, rank {rank}")
        base = next((v for k, v in pts if k >= warmup), None)
        if base is not None:
            ax.axhline(1.05 * base, color="r", lw=0.8, ls=":", label="+5 % of the warm-up RSS" if rank == 0 else None)
    ax.axvline(warmup, color="k", lw=0.8, ls="--", label="end of warm-up")
    ax.set_xlabel("regenerations")
    ax.set_ylabel("resident set size [MB]")
    ax.set_title(title, fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main():
    """Run the scene, write the CSV and the PNG, print the summary."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default=str(ROOT / "bench" / "memory_regenerations"), help="memory.csv and memory.png")
    p.add_argument("--scene", default=str(ROOT / "demos/taylor/taylor.toml"))
    p.add_argument("--size", type=float, default=2.0, help="geometry.size [mm]")
    p.add_argument("--regenerations", type=int, default=1000)
    p.add_argument("--warmup", type=int, default=100, help="regenerations before the reference RSS")
    p.add_argument("--sample-every", type=int, default=10)
    p.add_argument("--velocity", type=float, default=VELOCITY, help="impact velocity [m/s] (the demo: 227)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="further scene changes")
    a = p.parse_args()
    comm = MPI.COMM_WORLD
    out = Path(a.out)
    base = pfemx.load_scene(a.scene)
    dt = base.time.dt
    from pfemx.cli import _overrides

    scene = base.replace(**{"geometry.size": a.size, "remesh.every": 1, "output.fields": False,
                            "time.end": (a.regenerations + 1) * dt,
                            "dynamics.initial_velocity": [0.0, 0.0, -1e3 * a.velocity]} | _overrides(a.set))
    if comm.rank == 0:
        out.mkdir(parents=True, exist_ok=True)
    run_dir = Path(comm.bcast(tempfile.mkdtemp(prefix="pfemx_memory_") if comm.rank == 0 else None, root=0))
    sampler = Sampler(comm, a.sample_every, a.regenerations)
    t0 = time.perf_counter()
    try:
        res = pfemx.run(scene, run_dir / "run", comm=comm, progress=False)
    finally:
        sampler.restore()
        comm.Barrier()
        if comm.rank == 0:
            shutil.rmtree(run_dir, ignore_errors=True)
    wall = time.perf_counter() - t0
    sampler.sample(after=True)  # the last model destroyed (the sampler still holds the _Run)
    parts = comm.gather(sampler.samples, root=0)
    if comm.rank != 0:
        return
    rows = [r for part in parts for r in part]
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with open(out / "memory.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    during = [r for r in rows if r["regeneration"] >= 0]
    last_n = max(r["regeneration"] for r in during)
    growth, lines = [], []
    for rank in range(comm.size):
        mine = [r for r in during if r["rank"] == rank]
        ref = next(r for r in mine if r["regeneration"] >= min(a.warmup, last_n))
        end = next(r for r in mine if r["regeneration"] == last_n)
        g = (end["rss_mb"] - ref["rss_mb"]) / ref["rss_mb"]
        growth.append(g)
        lines.append(f"rank {rank}: RSS {ref['rss_mb']:.1f} MB at regeneration {ref['regeneration']}, "
                     f"{end['rss_mb']:.1f} MB at {end['regeneration']} ({100 * g:+.2f} %); PETSc objects "
                     f"{ref['petsc_live']} -> {end['petsc_live']}, garbage {end['petsc_garbage']}, meshes "
                     f"{ref['meshes']} -> {end['meshes']}, forms {ref['forms']} -> {end['forms']}, history rows "
                     f"{end['rows_kb'] / 1024:.2f} MB")
    s = res.summary
    title = (f"Taylor bar, size {a.size} mm, remesh every step, {comm.size} rank(s): {sampler.n} regenerations, "
             f"{s['steps']} steps, {s['status']}, {a.velocity:g} m/s")
    plot(during, out / "memory.png", a.warmup, title)
    print("\n".join(lines))
    print(f"memory_regenerations: {sampler.n} regenerations ({sampler.failed} more kept the mesh; {s['steps']} steps, "
          f"{s['cutbacks']} cutbacks, {s['status']}, "
          f"{s['particles']} -> {s['final_particles']} particles), {comm.size} rank(s), {wall:.0f} s: RSS growth "
          f"{100 * max(growth):+.2f} % after {a.warmup} regenerations (limit 5 %): "
          f"{'ok' if max(growth) <= 0.05 else 'TOO MUCH'}; CSV and PNG in {out}/", flush=True)


if __name__ == "__main__":
    main()
