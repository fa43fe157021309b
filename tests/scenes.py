"""Small scenes shared by the tests (built as dicts, validated like files).

Each base scene is written once, here; a test derives its variant by editing a deep copy. The
tests of the text reader (key lines, text edits) and of the command line take the TOML text of a
dict from :func:`toml`, so that their scenes are written once too.
"""

from __future__ import annotations

import copy
from pathlib import Path

from pfemx.scene import scene_from_dict
from pfemx.study import to_toml

BLOCK = {
    "title": "block",
    "geometry": {"type": "box", "lower": [0, 0, 0], "upper": [1, 1, 1], "divisions": [2, 2, 2]},
    "regions": {
        "x0": {"plane": {"axis": "x", "value": 0.0}}, "x1": {"plane": {"axis": "x", "value": 1.0}},
        "y0": {"plane": {"axis": "y", "value": 0.0}}, "z0": {"plane": {"axis": "z", "value": 0.0}},
        "surface": {"all": True},
    },
    "material": {"law": "neo_hookean", "E": 1000.0, "nu": 0.3},
    "formulation": {"type": "u-p"},
    "time": {"end": 1.0, "dt": 0.25},
    "output": {"fields": False},
}


def uniaxial(formulation: str, stretch: float = 2.0, *, dt: float = 0.25, nu: float = 0.3, **time) -> dict:
    """Unit cube on three symmetry planes, face x = 1 pulled to ``stretch``; reactions on x = 1."""
    d = copy.deepcopy(BLOCK)
    d["material"]["nu"] = nu
    d["formulation"]["type"] = formulation
    d["bc"] = [{"region": r, "type": "symmetry"} for r in ("x0", "y0", "z0")]
    d["bc"].append({"region": "x1", "type": "displacement", "ux": f"{stretch - 1.0}*t"})
    d["time"] = {"end": 1.0, "dt": dt, **time}
    d["output"]["reactions"] = ["x1"]
    d["output"]["probes"] = {"corner": [1.0, 1.0, 1.0]}
    return d


def scene(d: dict):
    """Validate a scene dict."""
    return scene_from_dict(copy.deepcopy(d))


def toml(d: dict) -> str:
    """The TOML text of a scene dict (``tomllib.loads(toml(d)) == d``)."""
    return to_toml(d)


def cube(divisions=(1, 1, 1), **sections) -> dict:
    """The unit cube of :data:`BLOCK` cut into ``divisions`` boxes, with only its geometry, material,
    formulation and time sections (no title, regions or output); ``sections`` add or replace whole
    top-level sections."""
    d = {k: copy.deepcopy(BLOCK[k]) for k in ("geometry", "material", "formulation", "time")}
    d["geometry"]["divisions"] = list(divisions)
    d.update(copy.deepcopy(sections))
    return d


#: a rigid cutting tool above the unit cube (tip at z = 1), moving along +x; see docs/contact.md
CUTTER = {"name": "cutter", "radius": 0.05, "rake_angle": 8.0, "flank_angle": 6.0, "tip": [0.0, 0.0, 1.0],
          "cutting_direction": [1.0, 0.0, 0.0], "feed_direction": [0.0, 0.0, 1.0], "velocity": [1000.0, 0.0, 0.0]}


#: a 10 × 1 × 1 mm bar of 10 hexahedra (u–p), clamped by symmetry at x = 0 and stretched at x = 10, as TOML
BAR_TOML = """\
title = "bar"

[geometry]
type = "box"
lower = [0.0, 0.0, 0.0]
upper = [10.0, 1.0, 1.0]
divisions = [10, 1, 1]

[regions]
left = { plane = { axis = "x", value = 0.0 } }
right = { plane = { axis = "x", value = 10.0 } }
tip = { point = [10.0, 1.0, 1.0] }
skin = { all = true }

[material]
law = "neo_hookean"
E = 100.0
nu = 0.3

[formulation]
type = "u-p"

[[bc]]
region = "left"
type = "symmetry"

[[bc]]
region = "right"
type = "displacement"
ux = "1.0*t"

[time]
end = 1.0
dt = 0.25
"""


#: a quarter of a thick cylinder (inner radius A, outer B, length L along z, mm) in x, y >= 0, made by gmsh
RING_A, RING_B, RING_L = 5.0, 10.0, 4.0
RING_GEO = f"""SetFactory("OpenCASCADE");
Cylinder(1) = {{0, 0, 0, 0, 0, {RING_L}, {RING_B}, Pi/2}};
Cylinder(2) = {{0, 0, 0, 0, 0, {RING_L}, {RING_A}, Pi/2}};
BooleanDifference(3) = {{ Volume{{1}}; Delete; }}{{ Volume{{2}}; Delete; }};
"""


def ring(size: float = 1.0, E: float = 1000.0, nu: float = 0.3) -> dict:
    """The quarter ring of :data:`RING_GEO` in plane strain, linear elastic, small strain: symmetry
    planes x = 0, y = 0 and both ends z = 0, z = L; region ``bore`` (the inner surface without the end
    planes) carries no condition yet. Its geometry is the file ``ring.geo`` (:func:`write_ring`)."""
    d = copy.deepcopy(BLOCK)
    d["geometry"] = {"type": "gmsh", "file": "ring.geo", "size": size}
    d["regions"] = {"x0": {"plane": {"axis": "x", "value": 0.0}}, "y0": {"plane": {"axis": "y", "value": 0.0}},
                    "z0": {"plane": {"axis": "z", "value": 0.0}}, "z1": {"plane": {"axis": "z", "value": RING_L}},
                    "bore": {"cylinder": {"axis": "z", "point": [0, 0, 0], "radius": RING_A}, "tol": 1e-6,
                             "none_of": ["z0", "z1"]}}
    d["material"] = {"law": "linear_elastic", "E": E, "nu": nu}
    d["formulation"] = {"type": "u", "kinematics": "linear"}
    d["bc"] = [{"region": r, "type": "symmetry"} for r in ("x0", "y0", "z0", "z1")]
    return d


def write_ring(folder, d: dict, name: str = "ring.toml") -> Path:
    """Write ``ring.geo`` and the scene ``d`` as TOML into ``folder``; the scene file's path."""
    folder = Path(folder)
    (folder / "ring.geo").write_text(RING_GEO)
    (folder / name).write_text(toml(d))
    return folder / name
