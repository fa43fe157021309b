"""Geometries other than the box: gmsh cylinder, a .geo with physical groups, a .msh file.

Box-shaped bodies are checked with a homogeneous state, exact on any tetrahedral mesh:
uniaxial stretch between frictionless (symmetry) planes, so the axial reaction equals the
exact Cauchy stress times the current cross-section, σ₁₁ λₜ² A₀.
"""

import copy

import numpy as np
import pytest
from scenes import BLOCK, scene

import pfemx
from pfemx.materials.hyperelastic import uniaxial_stress_neo_hookean

# tier (tests/conftest.py): every test here runs a scene or assembles forms
pytestmark = pytest.mark.integration

E, NU = 1000.0, 0.3
MU, KAPPA = E / (2 * (1 + NU)), E / (3 * (1 - 2 * NU))

GEO = """
SetFactory("OpenCASCADE");
Box(1) = {0, 0, 0, 2, 1, 1};
Physical Volume("body") = {1};
Physical Surface("left") = {1};
Physical Surface("right") = {2};
Physical Surface("front") = {3};
Physical Surface("bottom") = {5};
Mesh.MeshSizeMax = 0.5;
"""


def _stretch(geometry, regions, axis_len, area0, stretch=1.5, out=None):
    d = copy.deepcopy(BLOCK)
    d["geometry"] = geometry
    d["regions"] = regions
    d["formulation"] = {"type": "u-p"}
    d["bc"] = [{"region": "left", "type": "symmetry", "normal": "x"},
               {"region": "front", "type": "symmetry", "normal": "y"},
               {"region": "bottom", "type": "symmetry", "normal": "z"},
               {"region": "right", "type": "displacement", "ux": f"{(stretch - 1) * axis_len}*t"}]
    d["time"] = {"end": 1.0, "dt": 0.5}
    d["solver"] = {"rtol": 1e-12}
    d["output"] = {"reactions": ["right"], "fields": False}
    r = pfemx.run(scene(d), out, progress=False)
    assert r.completed
    lt, sigma = uniaxial_stress_neo_hookean(stretch, MU, KAPPA)
    assert r.history["R_right_x"][-1] == pytest.approx(sigma * lt**2 * area0, rel=1e-8)
    assert r.history["volume"][-1] == pytest.approx(stretch * lt**2 * r.summary["initial_volume"], rel=1e-10)
    return r


def test_gmsh_geo_with_physical_groups(tmp_path):
    (tmp_path / "bar.geo").write_text(GEO)
    regions = {n: {"physical": n} for n in ("left", "right", "front", "bottom")}
    geometry = {"type": "gmsh", "file": str(tmp_path / "bar.geo")}
    r = _stretch(geometry, regions, 2.0, 1.0)
    assert r.summary["cells"] > 50
    assert r.summary["initial_volume"] == pytest.approx(2.0, rel=1e-12)


def test_gmsh_msh_file(tmp_path):
    import gmsh

    gmsh.initialize()
    gmsh.option.setNumber("General.Terminal", 0)
    (tmp_path / "bar.geo").write_text(GEO)
    gmsh.open(str(tmp_path / "bar.geo"))
    gmsh.model.mesh.generate(3)
    gmsh.write(str(tmp_path / "bar.msh"))
    gmsh.finalize()
    regions = {n: {"physical": n} for n in ("left", "right", "front", "bottom")}
    _stretch({"type": "gmsh", "file": str(tmp_path / "bar.msh")}, regions, 2.0, 1.0)


def test_unknown_physical_group_is_named(tmp_path):
    (tmp_path / "bar.geo").write_text(GEO)
    d = copy.deepcopy(BLOCK)
    d["geometry"] = {"type": "gmsh", "file": str(tmp_path / "bar.geo")}
    d["regions"] = {"top": {"physical": "top"}}
    d["bc"] = [{"region": "top", "type": "symmetry", "normal": "z"}]
    with pytest.raises(pfemx.SceneError,
                       match=r"regions\.top\.physical.*'top'.*\['bottom', 'front', 'left', 'right'\]"):
        pfemx.run(scene(d), progress=False)


def test_cylinder_quarter_planes():
    # the cylinder lies along z: stretch along z between symmetry planes z = 0 and the pulled end
    d = copy.deepcopy(BLOCK)
    d["geometry"] = {"type": "cylinder", "radius": 1.0, "length": 3.0, "axis": "z", "size": 0.5}
    d["regions"] = {"base": {"plane": {"axis": "z", "value": 0.0}, "tol": 1e-9},
                    "end": {"plane": {"axis": "z", "value": 3.0}, "tol": 1e-9}}
    d["bc"] = [{"region": "base", "type": "symmetry"},
               {"region": "end", "type": "displacement", "uz": "1.5*t"}]
    d["time"] = {"end": 1.0, "dt": 0.5}
    d["solver"] = {"rtol": 1e-12}
    d["output"] = {"reactions": ["end", "base"], "fields": False}
    # a cylinder on one symmetry plane keeps rigid modes in x, y and about z: hold three rim
    # particles of the base in the direction a homogeneous contraction leaves them (gmsh puts
    # 16 particles on the rim at this size, at multiples of 22.5°)
    d["regions"] |= {"east": {"point": [1.0, 0.0, 0.0], "tol": 1e-9},
                     "west": {"point": [-1.0, 0.0, 0.0], "tol": 1e-9},
                     "north": {"point": [0.0, 1.0, 0.0], "tol": 1e-9}}
    d["bc"] += [{"region": "east", "type": "displacement", "uy": 0.0},
                {"region": "west", "type": "displacement", "uy": 0.0},
                {"region": "north", "type": "displacement", "ux": 0.0}]
    r = pfemx.run(scene(d), progress=False)
    assert r.completed
    V0 = r.summary["initial_volume"]
    assert V0 == pytest.approx(np.pi * 3.0, rel=0.05)  # polygonal section of the circle
    lt, sigma = uniaxial_stress_neo_hookean(1.5, MU, KAPPA)
    # the faceted lateral surface is not a prism (facet normals tilt out of the section plane),
    # so the state is only nearly homogeneous: volume change and force to the facet error,
    # equilibrium of the two ends exactly
    assert r.history["volume"][-1] == pytest.approx(1.5 * lt**2 * V0, rel=1e-4)
    assert r.history["R_base_z"][-1] == pytest.approx(-r.history["R_end_z"][-1], rel=1e-9)
    assert r.history["R_end_z"][-1] / (sigma * lt**2) == pytest.approx(np.pi, rel=0.05)
