"""Cook's membrane (plane strain: one layer of tetrahedra with u_z = 0, or triangles in 2D).

Tapered panel (0,0)–(48,44)–(48,60)–(0,44) mm, clamped at x = 0, vertical shear traction
on x = 48 totalling 100 N per unit thickness; output the vertical displacement of the
corner (48, 60) [mm]. Reference values (copied from the project's reference list):

- E 240.565 MPa, ν 0.4999: converged ≈ 8.0 mm (B-bar Q1 sequence 6.96 / 7.77 / 7.90 / 7.95 /
  7.98 / 8.00 at 4/10/15/20/25/30 elements per side; standard Q1 locks at 2.2–2.9)
  — OGS regression after Elguedj et al. 2008.
- E 70 MPa, ν 1/3: 32.2–32.3 mm (CalculiX / Code_Aster / Elmer comparisons); 32.25 used.
"""

from __future__ import annotations

from ..scene import Scene, scene_from_dict

__all__ = ["COOK_REFERENCE", "cook_scene"]

#: tip displacement [mm] by (E, ν); sources in the module docstring
COOK_REFERENCE = {"incompressible": 8.0, "compressible": 32.25}
LOAD = 100.0  # N per unit thickness on the 16 mm edge


def cook_scene(n: int, formulation: str = "u-p", *, E: float = 240.565, nu: float = 0.4999,
               thickness: float = 1.0, kinematics: str = "linear", steps: int = 1,
               law: str | None = None, fields: bool = False, dimension: int = 3) -> Scene:
    """Cook's membrane on an ``n × n × 1`` mapped box (6 tetrahedra per hexahedron), or with
    ``dimension = 2`` on the same bilinear map of an ``n × n`` square (2 triangles per quadrilateral,
    ``formulation.plane = "strain"``: forces per unit thickness, ``thickness`` unused)."""
    if dimension == 2:
        return _cook_2d(n, formulation, E=E, nu=nu, kinematics=kinematics, steps=steps, law=law, fields=fields)
    t = thickness
    corners = [[0, 0, 0], [48, 44, 0], [0, 44, 0], [48, 60, 0],
               [0, 0, t], [48, 44, t], [0, 44, t], [48, 60, t]]
    law = law or ("linear_elastic" if kinematics == "linear" else "neo_hookean")
    traction = LOAD / (16.0 * t)  # MPa, per unit current area
    raw = {
        "title": f"cook {formulation} n={n}",
        "geometry": {"type": "mapped_box", "corners": corners, "divisions": [n, n, 1]},
        "regions": {"clamp": {"plane": {"axis": "x", "value": 0.0}, "tol": 1e-6},
                    "edge": {"plane": {"axis": "x", "value": 48.0}, "tol": 1e-6},
                    "faces": {"all": True}},
        "material": {"law": law, "E": E, "nu": nu},
        "formulation": {"type": formulation, "kinematics": kinematics},
        "bc": [{"region": "clamp", "type": "displacement", "ux": 0.0, "uy": 0.0},
               {"region": "faces", "type": "displacement", "uz": 0.0},
               {"region": "edge", "type": "traction", "value": [0.0, f"{traction}*t", 0.0]}],
        "time": {"end": 1.0, "dt": 1.0 / steps},
        "solver": {"rtol": 1e-8, "atol": 1e-9},
        "output": {"probes": {"tip": [48.0, 60.0, 0.0]}, "reactions": ["clamp"], "fields": fields},
    }
    return scene_from_dict(raw)


def _cook_2d(n: int, formulation: str, *, E: float, nu: float, kinematics: str, steps: int, law: str | None,
             fields: bool) -> Scene:
    """The 2D plane-strain Cook membrane: the unit square mapped to the panel,
    x' = 48 x, y' = 44 x + y (44 − 28 x) [mm] (the bilinear map of the 3D mapped box)."""
    law = law or ("linear_elastic" if kinematics == "linear" else "neo_hookean")
    traction = LOAD / 16.0  # MPa, per unit current length and unit thickness
    raw = {
        "title": f"cook 2D {formulation} n={n}",
        "geometry": {"type": "box", "dimension": 2, "lower": [0.0, 0.0], "upper": [1.0, 1.0], "divisions": [n, n],
                     "transform": ["48*x", "44*x + y*(44 - 28*x)"]},
        "regions": {"clamp": {"plane": {"axis": "x", "value": 0.0}, "tol": 1e-6},
                    "edge": {"plane": {"axis": "x", "value": 48.0}, "tol": 1e-6}},
        "material": {"law": law, "E": E, "nu": nu},
        "formulation": {"type": formulation, "kinematics": kinematics, "plane": "strain"},
        "bc": [{"region": "clamp", "type": "displacement", "ux": 0.0, "uy": 0.0},
               {"region": "edge", "type": "traction", "value": [0.0, f"{traction}*t"]}],
        "time": {"end": 1.0, "dt": 1.0 / steps},
        "solver": {"rtol": 1e-8, "atol": 1e-9},
        "output": {"probes": {"tip": [48.0, 60.0]}, "reactions": ["clamp"], "fields": fields},
    }
    return scene_from_dict(raw)
