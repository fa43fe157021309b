"""Mesh convergence of the plane-strain orthogonal cut (demos/cutting_ti6al4v/cut_plane.toml, or the slab cut2d.toml).

The coarse cut of ``cut_plane.toml`` (``--case plane``, P1 triangles; ``--case 2d``: the same cut
as the one-element slab of ``cut2d.toml``) (Ti6Al4V, depth d = 0.1 mm, tip radius 0.05 mm, 200 m/min,
a regeneration every step, the thermoelastic source on) rebuilt by ``run_cutting.cut_scene`` at
element sizes h: divisions round(L/h) × round(H/h) (× 1, the slab one element wide, W = h),
travel per step h/10 (Δt = h/(10 v)) and Newton step bound 0.1 h. The workpiece is 1.2 mm long
and the tool travels 0.6 mm (6 d), so that at least 5 d of steady cutting follow the transient.

For each h: the cutting and feed forces per unit width [N/mm] and the largest temperature
[K] over their steady windows (:mod:`pfemx.stats`: MSER-detected start, batch-means 95 %
interval of the mean, which accounts for the step-to-step correlation), and the chip thickness
and tool–chip contact length [mm] of the field snapshots in the forces' window (mean ± 95 %
interval of the snapshots, each a few steps apart). Then the convergence checks of the
two finest levels (|Δ| within the combined intervals and within 3 % Fc, 8 % Ff, 5 % chip
thickness and max θ) and whether the successive differences shrink.

    .venv/bin/python bench/cut_convergence.py --out results/cut_convergence
    .venv/bin/python bench/cut_convergence.py --h 0.05,0.035 --out /tmp/conv   # a quick look

A run already in ``--out`` with the same scene is read back, not run again. Serial, one run
after the other. Plane strain (the default, ``--case plane``): about 0.5, 1, 3, 4 and 8 min on
a 2-core machine for h = 0.0707, 0.05, 0.0354, 0.025, 0.0177 mm (the default levels). The slab
(``--case 2d --h 0.05,0.035,0.025``): about 2, 4 and 12 min; at h 0.0175 mm it took over 80 min
and failed at 0.53 mm of travel (repeated cutbacks, PETSc's cubic line-search fit).
Writes ``convergence.csv``, ``convergence.md`` (the table of docs/results.md) and
``convergence.png`` (the four quantities against h with their intervals).
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "demos" / "cutting_ti6al4v"))

import run_cutting as rc

from pfemx.io import snapshot_times
from pfemx.stats import batch_means, steady_stats

LEVELS = (0.0707, 0.05, 0.0354, 0.025, 0.0177)  # mm, h/√2 per level
TRAVEL, LENGTH = 0.6, 1.2  # mm
#: the issue's agreement of the two finest levels: relative difference allowed per quantity
TARGETS = {"Fc": 0.03, "Ff": 0.08, "chip": 0.05, "theta": 0.05}
LABELS = {"Fc": "Fc [N/mm]", "Ff": "Ff [N/mm]", "chip": "chip thickness [mm]", "contact": "contact length [mm]",
          "theta": "max θ [K]"}


def level(h: float, out: Path, case: str = "plane") -> dict:
    """Run (or read back) the cut ``case`` at element size h [mm]; its steady-state measures."""
    res = rc.run_case(case, out / f"h{h}" / case, reuse=True, h=h, travel=TRAVEL, length=LENGTH)
    if res["status"] != "completed":
        raise RuntimeError(f"h {h}: the run {res['status']}: {res['message']}")
    x = res["travel"]
    fc, ff = steady_stats(x, res["Fc"]), steady_stats(x, res["Ff"])
    limit = fc.at_limit or ff.at_limit  # a window at MSER's latest start: no steady level found
    # one window for every quantity: the later of the two detected starts
    start = max(fc.t0, ff.t0)
    fc, ff = steady_stats(x, res["Fc"], start=start), steady_stats(x, res["Ff"], start=start)
    theta = steady_stats(x, res["theta_max"], start=start)
    times = np.asarray(snapshot_times(res["out"]))
    snaps = [i for i, t in enumerate(times) if rc.V_CUT * t > start]
    chips = [rc.chip_measures(res, i) for i in snaps]
    chip = batch_means(np.array([c["chip_thickness"] for c in chips]), n_batches=len(chips))
    contact = batch_means(np.array([c["contact_length"] for c in chips]), n_batches=len(chips))
    return {"h": h, "case": case, "limit": limit, "cells0": res["cells0"], "cells": int(res["cells"][-1]),
            "steps": res["steps"], "cutbacks": res["cutbacks"], "newton": res["newton"], "wall": res["wall_s"],
            "window": (start, float(x[-1])), "snapshots": len(chips),
            "Fc": fc, "Ff": ff, "theta": theta, "chip": chip, "contact": contact}


def checks(rows: list[dict]) -> list[str]:
    """The issue's criteria on the levels (coarse to fine), as lines of text (met / missed by how much)."""
    out = []
    if len(rows) < 2:
        return out
    a, b = rows[-2], rows[-1]
    for k, tol in TARGETS.items():
        d = b[k].mean - a[k].mean
        rel = abs(d) / abs(b[k].mean)
        both = b[k].ci + a[k].ci
        out.append(f"{k}: h {a['h']} → {b['h']}: Δ = {d:+.4g} ({100 * rel:.1f} %, target {100 * tol:.0f} %: "
                   f"{'met' if rel <= tol else 'missed'}); intervals {both:.3g}: "
                   f"{'within' if abs(d) <= both else 'outside'}")
    if len(rows) >= 3:
        for k in TARGETS:
            diffs = [abs(rows[i + 1][k].mean - rows[i][k].mean) for i in range(len(rows) - 1)]
            shrink = all(diffs[i + 1] < diffs[i] for i in range(len(diffs) - 1))
            out.append(f"{k}: successive |Δ| {', '.join(f'{d:.3g}' for d in diffs)}: "
                       f"{'shrink' if shrink else 'do not shrink'}")
    return out


def table(rows: list[dict]) -> str:
    head = ("| h [mm] | cells (start → end) | steps / cutbacks | Newton | steady window [mm] | Fc [N/mm] | Ff [N/mm] "
            "| chip thickness [mm] | contact length [mm] | max θ [K] | wall [s] |\n"
            "|---:|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|\n")

    def pm(s, f):
        return f"{s.mean:{f}} ± {s.ci:{f}}"
    return head + "".join(
        f"| {r['h']} | {r['cells0']} → {r['cells']} | {r['steps']} / {r['cutbacks']} | {r['newton']} "
        f"| {r['window'][0]:.2f}–{r['window'][1]:.2f}{' (at MSER’s limit)' if r['limit'] else ''} "
        f"| {pm(r['Fc'], '.1f')} | {pm(r['Ff'], '.1f')} "
        f"| {pm(r['chip'], '.4f')} | {pm(r['contact'], '.4f')} | {pm(r['theta'], '.0f')} | {r['wall']:.0f} |\n"
        for r in rows)


def figure(rows: list[dict], path: Path, case: str = "plane") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    h = np.array([r["h"] for r in rows])
    fig, axes = plt.subplots(1, 4, figsize=(14, 3.4))
    for ax, k in zip(axes, ("Fc", "Ff", "chip", "theta"), strict=True):
        m = np.array([r[k].mean for r in rows])
        e = np.array([r[k].ci for r in rows])
        ax.errorbar(h, m, yerr=e, marker="o", capsize=4)
        ax.set_xscale("log")
        ax.minorticks_off()
        ax.set_xticks(h, [f"{v:g}" for v in h], fontsize=8)
        ax.invert_xaxis()
        ax.set_xlabel("h [mm]")
        ax.set_title(LABELS[k])
        ax.grid(alpha=0.3)
    what = "plane-strain cut (cut_plane.toml)" if case == "plane" else "2D-slab cut (cut2d.toml)"
    fig.suptitle(f"{what}, steady means ± 95 % intervals, 0.6 mm of travel")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--h", default=",".join(map(str, LEVELS)), help="element sizes [mm], comma-separated")
    p.add_argument("--case", default="plane", choices=("plane", "2d"),
                   help="plane: plane strain on triangles (cut_plane.toml); 2d: the one-element slab (cut2d.toml)")
    p.add_argument("--out", default="results/cut_convergence")
    a = p.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = [level(float(h), out, a.case) for h in sorted({float(v) for v in a.h.split(",")}, reverse=True)]
    with open(out / "convergence.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["h_mm", "cells0", "cells", "steps", "cutbacks", "newton", "wall_s", "window0_mm", "window1_mm"]
                   + [f"{k}_{s}" for k in ("Fc", "Ff", "chip", "contact", "theta") for s in ("mean", "ci", "std")])
        for r in rows:
            w.writerow([r["h"], r["cells0"], r["cells"], r["steps"], r["cutbacks"], r["newton"], f"{r['wall']:.1f}",
                        *r["window"]] + [v for k in ("Fc", "Ff", "chip", "contact", "theta")
                                         for v in (r[k].mean, r[k].ci, r[k].std)])
    text = table(rows) + "\n" + "\n".join(f"- {c}" for c in checks(rows)) + "\n"
    (out / "convergence.md").write_text(text)
    figure(rows, out / "convergence.png", a.case)
    print(text)
    return 0 if all(math.isfinite(r["Fc"].mean) for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
