"""The size field on the coarse plane-strain cut (demos/cutting_ti6al4v/cut2d.toml, depth d = 0.1 mm):
resolution where the chip forms for fewer particles than a uniform mesh.

Measure (slab, front face z = 0, current configuration): the elements across the uncut chip
thickness at the edge are d / the median length of the front-face edges whose midpoints lie
within d/2 of the tip cylinder; the grading is the ratio of the mean edge lengths around the two
ends of a front-face edge. The uniform mesh with three elements across has the front-face step
d/3 (divisions [30, 12, 1]). Lengths in mm, time in s.
"""

import tomllib
from pathlib import Path

import numpy as np
import pytest

import pfemx
from pfemx.io.checkpoint import read_checkpoint
from pfemx.remesh.quality import boundary_faces
from pfemx.remesh.sizing import edge_distance
from pfemx.scene import scene_from_dict

CUT = Path(__file__).resolve().parents[1] / "demos" / "cutting_ti6al4v" / "cut2d.toml"
DEPTH = 0.1  # mm, the scene's depth of cut
#: the size field of the test: h = 6 µm at the edge, 8 µm where a step's plastic work exceeds
#: 20 MPa (the shear zones), graded by 1.5; lengths in the profile plane, faces refined
SIZE = {"size_edge": 0.006, "size_zone": 0.008, "size_work": 20.0, "size_profile": True, "refine_boundary": True,
        "min_quality": 0.02}


def cut(out: Path, steps: int, remesh: dict | None = None, divisions=None):
    """The coarse cut over ``steps`` steps of 1.5 µs with ``remesh`` keys added; (cloud, tool at the end)."""
    raw = tomllib.loads(CUT.read_text())
    raw["time"]["end"] = steps * raw["time"]["dt"]
    raw["output"] = {"fields": False}
    raw["remesh"].update(remesh or {})
    if divisions is not None:
        raw["geometry"]["divisions"] = divisions
    sc = scene_from_dict(raw)
    res = pfemx.run(sc, out, progress=False)
    assert res.completed, res.summary.get("message")
    cloud, state = read_checkpoint(out)
    tool = pfemx.tools.CuttingTool(**{k: getattr(sc.tools[0], k) for k in ("radius", "rake_angle", "flank_angle",
                                                                             "cutting_direction", "feed_direction")},
                                   tip=tuple(np.asarray(sc.tools[0].tip) + np.asarray(sc.tools[0].velocity)
                                             * state["control"]["t"]))
    return cloud, tool


def measures(cloud, tool) -> dict:
    """Elements across d at the edge, the largest and 99th-percentile grading, particles (module docstring)."""
    x = cloud.x
    f = boundary_faces(cloud.cells)
    front = f[np.all(np.abs(x[f, 2]) < 1e-9, axis=1)]
    e = np.unique(np.sort(front[:, [[0, 1], [1, 2], [2, 0]]].reshape(-1, 2), axis=1), axis=0)
    L = np.linalg.norm(x[e[:, 1]] - x[e[:, 0]], axis=1)
    near = edge_distance(0.5 * (x[e[:, 0]] + x[e[:, 1]]), (tool,)) < 0.5 * DEPTH
    count = np.maximum(np.bincount(e.ravel(), minlength=len(x)), 1)
    h = np.bincount(e.ravel(), np.repeat(L, 2), minlength=len(x)) / count
    ratio = np.maximum(h[e[:, 0]] / h[e[:, 1]], h[e[:, 1]] / h[e[:, 0]])
    return {"across": DEPTH / np.median(L[near]), "grading_max": ratio.max(), "grading_p99": np.percentile(ratio, 99),
            "particles": len(x)}


def test_size_field_resolves_the_edge_of_the_coarse_cut(tmp_path):
    # four steps (20 µm of travel; the last step's mesh is that of the third regeneration): the
    # faces around the edge are refined well beyond the coarse mesh's two elements across d, and
    # the mesh keeps the field's grading bound 1.5 up to the interpolation of a step
    cloud, tool = cut(tmp_path / "graded", 4, SIZE)
    m = measures(cloud, tool)
    coarse = DEPTH / 0.05  # the scene's front-face step h = 0.05 mm: 2 across
    assert m["across"] > 3.0 * coarse
    assert m["grading_p99"] < 1.5 * 1.1


@pytest.mark.slow
def test_graded_cut_against_the_uniform_mesh_at_three_across(tmp_path):
    # six steps each: the graded mesh has at least twice the uniform one's elements across d at
    # the edge, and fewer particles (both grow by the regenerations' sliver repairs in the slab,
    # so the uniform mesh is run, not counted)
    graded = measures(*cut(tmp_path / "graded", 6, SIZE))
    uniform = measures(*cut(tmp_path / "uniform", 6, divisions=[30, 12, 1]))
    assert uniform["across"] == pytest.approx(3.0, rel=0.15)  # the measure reads the mesh it was made for
    assert graded["across"] > 2.0 * uniform["across"]
    assert graded["particles"] < uniform["particles"]
