"""Checkpoints: everything a run needs to continue, written atomically into ``DIR/checkpoint/``.

A checkpoint holds the particle cloud of the whole body as rank 0 gathers it for a regeneration
(positions, tetrahedra, persistent ids, every effect's nodal and cell arrays:
u, Δuₙ, p/φ, v, a, θ, bᵉ, J, ēᵖ, plastic work, tool tractions) in ``cloud.npz``, and in
``state.json`` the rest: step control, run counters, the effects' scalars (tool times and heat,
accumulated plastic work), the history rows so far and the field series' entries.

Writing is atomic: the new checkpoint is written into ``checkpoint.tmp/`` and renamed into
place; the previous one is kept as ``checkpoint.old/`` until the rename is done, so a run
killed at any moment leaves one complete checkpoint (:func:`read_checkpoint` takes the old one
when the new one is missing).
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np

from ..remesh.cloud import Cloud

__all__ = ["CHECKPOINT", "checkpoint_path", "read_checkpoint", "write_checkpoint"]

CHECKPOINT = "checkpoint"
FORMAT = 1


def _json_default(v):
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.floating):
        return float(v)
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (set, tuple)):
        return list(v)
    raise TypeError(f"{type(v).__name__} is not JSON serializable")


def checkpoint_path(out: Path) -> Path | None:
    """The folder of the last complete checkpoint in ``out``, or None."""
    out = Path(out)
    for name in (CHECKPOINT, CHECKPOINT + ".old"):
        d = out / name
        if (d / "state.json").is_file() and (d / "cloud.npz").is_file():
            return d
    return None


def write_checkpoint(out: Path, cloud: Cloud, state: dict) -> Path:
    """Write ``cloud`` and ``state`` (JSON-able) as the checkpoint of ``out``; call on one rank."""
    out = Path(out)
    tmp, final, old = out / (CHECKPOINT + ".tmp"), out / CHECKPOINT, out / (CHECKPOINT + ".old")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    arrays = {"x": cloud.x, "cells": cloud.cells, "ids": cloud.ids, "fixed": cloud.fixed}
    arrays |= {f"nodal/{k}": v for k, v in cloud.nodal.items()}
    arrays |= {f"cell/{k}": v for k, v in cloud.cell_data.items()}
    with open(tmp / "cloud.npz", "wb") as fh:
        np.savez(fh, **arrays)
        fh.flush()
        os.fsync(fh.fileno())
    with open(tmp / "state.json", "w") as fh:
        json.dump({"format": FORMAT} | state, fh, default=_json_default)
        fh.flush()
        os.fsync(fh.fileno())
    if final.exists():
        shutil.rmtree(old, ignore_errors=True)
        os.replace(final, old)
    os.replace(tmp, final)
    shutil.rmtree(old, ignore_errors=True)
    return final


def read_checkpoint(out: Path) -> tuple[Cloud, dict]:
    """The cloud and state of the last complete checkpoint of ``out`` (FileNotFoundError if none)."""
    d = checkpoint_path(out)
    if d is None:
        raise FileNotFoundError(f"no checkpoint in {out} (a run writes one with output.checkpoint)")
    state = json.loads((d / "state.json").read_text())
    if state.get("format") != FORMAT:
        raise ValueError(f"{d}: checkpoint format {state.get('format')}, this pfemx reads {FORMAT}")
    with np.load(d / "cloud.npz") as z:
        nodal = {k.split("/", 1)[1]: z[k] for k in z.files if k.startswith("nodal/")}
        cells = {k.split("/", 1)[1]: z[k] for k in z.files if k.startswith("cell/")}
        cloud = Cloud(z["x"], z["cells"], nodal, cells, ids=z["ids"], fixed=z["fixed"])
    return cloud, state
