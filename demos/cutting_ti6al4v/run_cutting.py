# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: light
# ---

# # Orthogonal cutting of Ti6Al4V by PFEM (seed §4.3)
#
# **Objective.** A rigid tool with a rounded tip (rake angle 0°, flank angle 7°) cuts a chip of
# depth d from a Ti6Al4V block at 200 m/min. The chip forms as pure visco-plastic flow around
# the tip (no separation criterion): the particles are re-tessellated after every step and the
# α-shape of the cloud (seed §2.1) follows the chip's free surface. Outputs: cutting and feed
# force against tool travel (seed Fig. 17), temperature and plastic strain rate on the central
# section, chip thickness, tool–chip contact length, maximum temperature (seed: 1539.5 K), mesh
# and particle counts, wall time.
#
# **Model** (`cut2d.toml` is the base scene): workpiece x ∈ [0, L], y ∈ [0, H] (free top
# surface y = H), z ∈ [0, W]; base y = 0 clamped, back wall x = 0 and the lateral walls z = 0,
# z = W with zero normal displacement (seed §4.3). `--case 2d` is a plane-strain slab one
# element thick; `--case 3d` has several elements across W. Johnson–Cook Ti6Al4V of seed
# Table 2; isothermal split with plastic dissipation (χ = 0.9); mixed u–p with PPP;
# quasi-static (the inertia of a 0.1 mm chip at 3.3 m/s is negligible against the cutting
# force); frictionless tool (seed; `--friction` switches Coulomb friction on).
#
# Run: `python demos/cutting_ti6al4v/run_cutting.py --out results/cutting [--case 2d,3d]`.
# The README's main demo is `--case 3d --travel 0.3` on the coarse defaults.

# +
import argparse
import dataclasses
import time
import tomllib
from pathlib import Path

import numpy as np

import pfemx
from pfemx.io import read_last_snapshot
from pfemx.scene import scene_from_dict

HERE = Path(__file__).resolve().parent
V_CUT = 200e3 / 60  # mm/s (200 m/min)
ALPHA_TI6AL4V = 1e-5  # 1/K, thermal expansion, seed Table 2
# the coarse demo (README's `make demo`) and the seed's §4.3 geometry (`--seed`); lengths in mm
COARSE = {"h": 0.05, "depth": 0.1, "radius": 0.05, "travel": 0.3, "length": 1.0, "height": 0.4, "width": None}
SEED_GEOMETRY = {"h": 0.1, "depth": 0.6, "radius": 0.4, "travel": 2.2, "length": 3.7, "height": 1.8, "width": 1.0}
SEED = {"max_temperature_K": 1539.5, "tets_3d": 23814, "particles_3d": 4622, "triangles_2d": 3163,
        "particles_2d": 1696, "travel_mm": 2.2}  # seed §4.3 (3D: workpiece 3.7 x 1.8 x 1 mm, d 0.6 mm)


def cut_scene(case: str = "2d", h: float = 0.05, depth: float = 0.1, radius: float = 0.05,
              travel: float = 0.3, step: float = 0.005, length: float = 1.0, height: float = 0.4,
              width: float | None = None, friction: float = 0.0, formulation: str = "u-p",
              thermal: bool = True, continuation: tuple = (), thermoelastic: str | None = None):
    """The cutting scene: element size ``h``, depth of cut, tip radius, tool travel and travel per
    step [mm]; ``width`` the workpiece width along the edge (2d: one element, h)."""
    raw = tomllib.loads((HERE / "cut2d.toml").read_text())
    W = h if case == "2d" else (width if width is not None else 3 * h)
    nz = 1 if case == "2d" else max(2, round(W / h))
    g = raw["geometry"]
    g["upper"] = [length, height, W]
    g["divisions"] = [round(length / h), round(height / h), nz]
    raw["regions"]["rear"] = {"plane": {"axis": "z", "value": W}}
    if case == "3d":  # the slab's plane-strain condition u_z = 0 at every particle goes
        del raw["regions"]["slab"]
        raw["bc"] = [bc for bc in raw["bc"] if bc["region"] != "slab"]
    if case == "3d":
        # a cubic lattice is co-spherical: its Delaunay (the α-shape after the first step) is
        # degenerate and full of slivers. Move the particles by up to 0.15 h in a pseudo-random
        # pattern that vanishes normal to every face, so faces stay planar and regions exact.
        hx = [f"sin({a}*x/{h} + {b}*y/{h} + {c}*z/{h})" for a, b, c in
              ((12.9898, 78.233, 37.719), (39.3468, 11.135, 83.155), (73.156, 52.235, 9.151))]
        g["transform"] = [f"x + {0.15 * h}*sin(pi*x/{length})*{hx[0]}",
                          f"y + {0.15 * h}*sin(pi*y/{height})*{hx[1]}",
                          f"z + {0.15 * h}*sin(pi*z/{W})*{hx[2]}"]
    tool = raw["contact"]["tool"][0]
    tool["radius"] = radius
    # tip centre: the lowest point of the tool at y = H − d, the rake face 1 µm in front of x = L
    tool["tip"] = [length + radius + 1e-3, height - depth + radius, 0.5 * W]
    tool["velocity"] = [-V_CUT, 0.0, 0.0]
    if friction:
        tool["friction"] = friction
    raw["formulation"]["type"] = formulation
    if not thermal:  # isothermal: no thermal softening, so the chip cannot segment
        del raw["thermal"]
    elif thermoelastic:  # the thermoelastic source with seed Table 2's α, on the element or mixed volume
        raw["thermal"].update(expansion=ALPHA_TI6AL4V, thermoelastic_volume=thermoelastic)
    raw["solver"]["max_step"] = 0.1 * h  # mm per Newton update
    if continuation:  # retry a failed step with the tool's penalty scaled by these factors first
        raw["solver"]["penalty_continuation"] = list(continuation)
    dt = step / V_CUT
    raw["time"].update(end=travel / V_CUT, dt=dt, dt_max=dt)
    raw["title"] = f"Ti6Al4V orthogonal cut ({case}, h {h} mm, d {depth} mm, R {radius} mm)" + \
        (f", thermoelastic source on the {thermoelastic} volume" if thermoelastic else "")
    return scene_from_dict(raw, source=str(HERE / "cut2d.toml"), base_dir=str(HERE))


def run_case(case: str, out: Path | None = None, progress: bool = False, reuse: bool = False, **kw) -> dict:
    """One cut; returns the force histories against travel and the measures of the final state.
    ``reuse``: a completed run already in ``out`` with the same case, h, depth, tip radius, end
    time and initial mesh (summary.json) is read back instead of run again; the solver options
    are not compared (a run made with ``--penalty-continuation`` says so in the table)."""
    import json

    from mpi4py import MPI

    from pfemx.io.history import read_history

    scene = cut_scene(case, **kw)
    done = out / "summary.json" if out is not None else None
    if reuse and done is not None and done.exists():
        s = json.loads(done.read_text())
        d = scene.geometry.divisions
        same = (s["status"] == "completed" and s["title"] == scene.title and s["end_time"] == scene.time.end
                and s["cells"] == 6 * d[0] * d[1] * d[2])
        if same:
            return _measures(case, scene, s, read_history(out / "history.csv"), s["wall_time"], out, kw)
    t0 = time.perf_counter()
    r = pfemx.run(scene, out, progress=progress, overwrite=True)  # a script re-run replaces its own results
    wall = MPI.COMM_WORLD.allreduce(time.perf_counter() - t0, op=MPI.MAX)
    return _measures(case, scene, r.summary, r.history, wall, out, kw)


def _measures(case, scene, summary: dict, h: dict, wall: float, out, kw) -> dict:
    """The run's force histories [N/mm] against travel [mm] and its counts."""
    tool = scene.tools[0]
    W = scene.geometry.upper[2]
    return {"case": case, "scene": scene, "status": summary["status"], "message": summary["message"],
            "travel": V_CUT * h["time"], "Fc": h["Fc_tool"] / W, "Ff": h["Ff_tool"] / W,  # N per mm of width
            "theta_max": h["theta_max"], "particles": h["particles"], "cells": h["cells"],
            "inserted": h["inserted"], "removed": h["removed"], "J_min": h["J_min"],
            "penetration": h["penetration_max"], "h_min": summary["h_min"], "steps": summary["steps"],
            "cutbacks": summary["cutbacks"], "wall_s": wall, "history": h, "depth": kw.get("depth", 0.1),
            "cells0": summary["cells"], "particles0": summary["particles"],
            "radius": tool.radius, "width": W, "out": out,
            "continued": summary.get("penalty_continuations"), "summary": summary}
# -


# ## Measures of the chip (from the last field snapshot)

# +
def chip_measures(res: dict) -> dict:
    """Chip thickness t_c (normal to the 0° rake face: from the rake face to the chip's back
    surface, mean over the chip above y = H + d/2), contact length (from the tool's lowest point
    up the rake face to the highest particle touching it), chip height above the uncut surface."""
    from pfemx.effects.tools import cutting_tool

    scene, d = res["scene"], res["depth"]
    x, _, _, _ = read_last_snapshot(res["out"])
    H = scene.geometry.upper[1]
    t_end = res["history"]["time"][-1]
    now = dataclasses.replace(cutting_tool(scene.tools[0]), tip=scene.tools[0].tip_at(t_end))
    gap = now.closest_point(x).gap
    rake_x = now.tip[0] - now.radius
    chip = x[:, 1] > H + 0.5 * d
    thickness = float(np.mean(rake_x - x[chip, 0].min())) if np.any(chip) else 0.0
    touching = gap < 0.02 * res["h_min"]
    contact = float(x[touching, 1].max() - (now.tip[1] - now.radius)) if np.any(touching) else 0.0
    return {"chip_thickness": thickness, "contact_length": contact,
            "chip_height": float(x[:, 1].max() - H)}


def steady(res: dict, key: str):
    """Steady-state statistics of a force [N/mm] over the travel [mm] (:mod:`pfemx.stats`): the
    window detected by MSER (the transient of chip formation is left out), the mean weighted by
    the travel of each step, and a 95 % interval of the mean by batch means, which accounts for
    the step-to-step correlation of a PFEM force (particles enter and leave contact)."""
    from pfemx.stats import steady_stats

    return steady_stats(res["travel"], res[key])
# -


# ## Figures and table

# +
def write_outputs(results: list[dict], out: Path) -> str:
    """Force PNG (seed Fig. 17), section PNGs, comparison table (markdown)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(6.5, 4), dpi=120)
    for r in results:
        for key, style, name in (("Fc", "-", "cutting"), ("Ff", "--", "feed")):
            line, = ax.plot(r["travel"], r[key], style, lw=1, label=f"{name} force, {r['case']}")
            s = steady(r, key)  # the steady window and its mean ± 95 % interval
            ax.fill_between([s.t0, s.t1], s.low, s.high, color=line.get_color(), alpha=0.25, lw=0)
            ax.hlines(s.mean, s.t0, s.t1, colors=line.get_color(), lw=2)
    ax.set_xlabel("tool travel [mm]")
    ax.set_ylabel("force per unit width [N/mm]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Ti6Al4V, 200 m/min, rake 0° (bands: steady mean ± 95 % interval)", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "cutting_forces.png")
    plt.close(fig)
    for r in results:
        section_png(r, out / f"cutting_section_{r['case']}.png")
    lines = [("| case | mesh (start → end) | d [mm] | R [mm] | travel [mm] | Fc [N/mm] | Ff [N/mm] | "
              "steady window [mm] | chip thickness [mm] | contact length [mm] | max θ [K] | steps / cutbacks | "
              "wall [s] |"),
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    lines.append(f"| seed 3D (d 0.6 mm, R 0.4 mm printed, 3.7 × 1.8 × 1 mm) | → {SEED['tets_3d']} tets / "
                 f"{SEED['particles_3d']} particles at 2.2 mm | 0.6 | 0.4 | 2.2 | — | — | — | — | — | "
                 f"{SEED['max_temperature_K']} | — | — |")
    lines.append(f"| seed 2D | → {SEED['triangles_2d']} triangles / {SEED['particles_2d']} particles | 0.6 | 0.4 "
                 "| 2.2 | — | — | — | — | — | 1539.5 | — | — |")
    for r in results:
        m = chip_measures(r)
        fc, ff = steady(r, "Fc"), steady(r, "Ff")
        label = r["case"] + (f" (penalty continuation in {r['continued']} steps)" if r.get("continued") is not None
                             else "")
        lines.append(f"| pfemx {label} | {int(r['cells0'])} → {int(r['cells'][-1])} tets, "
                     f"{int(r['particles0'])} → {int(r['particles'][-1])} particles | {r['depth']:g} | "
                     f"{r['radius']:g} | {r['travel'][-1]:.3f} | {fc.mean:.1f} ± {fc.ci:.1f} | "
                     f"{ff.mean:.1f} ± {ff.ci:.1f} | "
                     f"{fc.t0:.3f}–{fc.t1:.3f} | {m['chip_thickness']:.3f} | "
                     f"{m['contact_length']:.3f} | {r['theta_max'].max():.0f} | {r['steps']} / {r['cutbacks']} | "
                     f"{r['wall_s']:.0f} |")
    table = "\n".join(lines)
    (out / "cutting_table.md").write_text(table + "\n")
    return table


def section_png(res: dict, png: Path) -> None:
    """Temperature (particles) and plastic strain rate (cells) on the section z = W/2 (2d: the
    face z = 0): tets cut by the section plane, coloured by their values."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x, tets, pdata, cdata = read_last_snapshot(res["out"])
    z0 = 0.0 if res["case"] == "2d" else 0.5 * res["width"]
    zt = x[tets, 2]
    cut = (zt.min(axis=1) <= z0 + 1e-9) & (zt.max(axis=1) >= z0 - 1e-9)
    c = x[tets[cut]].mean(axis=1)
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 3.8), dpi=120)
    s1 = a.scatter(c[:, 0], c[:, 1], c=pdata["theta"][tets[cut]].mean(axis=1), s=8, cmap="inferno")
    fig.colorbar(s1, ax=a, label="θ [K]")
    rate = cdata.get("ep_rate", np.zeros(len(tets)))[cut]
    s2 = b.scatter(c[:, 0], c[:, 1], c=np.log10(np.maximum(rate, 1.0)), s=8, cmap="viridis")
    fig.colorbar(s2, ax=b, label="log10 ε̇ᵖ [1/s]")
    for ax, title in ((a, "temperature"), (b, "plastic strain rate")):
        ax.set_aspect("equal")
        ax.set_xlabel("x [mm]")
        ax.set_ylabel("y [mm]")
        ax.set_title(f"{title}, {res['case']}, travel {res['travel'][-1]:.2f} mm")
    fig.tight_layout()
    fig.savefig(png)
    plt.close(fig)
# -


if __name__ == "__main__":
    from mpi4py import MPI

    p = argparse.ArgumentParser(description="PFEM orthogonal cutting of Ti6Al4V (seed §4.3)")
    p.add_argument("--out", default="results/cutting")
    p.add_argument("--case", default="2d", help="comma-separated: 2d, 3d")
    p.add_argument("--seed", action="store_true",
                   help="the seed's geometry: 3.7 x 1.8 x 1 mm, d 0.6 mm, R 0.4 mm, 2.2 mm of travel (h 0.1 mm)")
    p.add_argument("--h", default=None, help="initial element size [mm], or one per case (e.g. 0.1,0.12)")
    p.add_argument("--depth", type=float, default=None, help="depth of cut [mm]")
    p.add_argument("--radius", type=float, default=None, help="tool tip radius [mm]")
    p.add_argument("--travel", type=float, default=None, help="tool travel [mm]")
    p.add_argument("--step", type=float, default=None, help="tool travel per step [mm] (default h/10)")
    p.add_argument("--length", type=float, default=None, help="workpiece length [mm]")
    p.add_argument("--height", type=float, default=None, help="workpiece height [mm]")
    p.add_argument("--width", type=float, default=None, help="3d: workpiece width [mm] (default 3 h; --seed: 1)")
    p.add_argument("--friction", type=float, default=0.0, help="Coulomb coefficient at the tool")
    p.add_argument("--penalty-continuation", default="",
                   help="factors < 1, e.g. 0.01,0.1: a failed step is retried with the penalty scaled by them first")
    p.add_argument("--no-figures", action="store_true", help="runs only (history.csv, fields.pvd)")
    p.add_argument("--reuse", action="store_true", help="read back completed runs of the same scenes in --out")
    p.add_argument("--thermoelastic", choices=("element", "mixed"), default=None,
                   help="turn on the thermoelastic source (α = 1e-5 1/K, seed Table 2) with the volume change "
                        "of each element or of the mixed formulation (thermal.thermoelastic_volume)")
    a = p.parse_args()
    out = Path(a.out)
    preset = SEED_GEOMETRY if a.seed else COARSE
    cases = a.case.split(",")
    hs = [float(v) for v in (a.h or str(preset["h"])).split(",")]
    if len(hs) not in (1, len(cases)):
        p.error(f"--h: give one size or one per case ({len(cases)}), got {a.h}")
    results = []
    for c, h in zip(cases, hs * len(cases) if len(hs) == 1 else hs, strict=True):
        kw = {k: getattr(a, k) if getattr(a, k) is not None else preset.get(k)
              for k in ("depth", "radius", "travel", "length", "height", "width")}
        kw.update(h=h, step=a.step if a.step is not None else 0.1 * h, friction=a.friction,
                  continuation=tuple(float(f) for f in a.penalty_continuation.split(",") if f),
                  thermoelastic=a.thermoelastic)
        results.append(run_case(c, out / c, progress=MPI.COMM_WORLD.rank == 0, reuse=a.reuse, **kw))
    if MPI.COMM_WORLD.rank == 0 and not a.no_figures:
        print(write_outputs(results, out))
        for r in results:
            assert r["status"] == "completed", r["message"]
        print(f"results in {out}/ (cutting_forces.png, cutting_section_*.png, cutting_table.md, */fields.pvd)")
