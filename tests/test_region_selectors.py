"""Region selectors beyond plane and box: ``cylinder``, ``sphere``, the outward-``normal`` filter and
the ``all_of`` / ``any_of`` / ``none_of`` combinations (docs/scenes.md, regions), checked on small
meshes against exact counts and areas; their errors; ``pfemx check`` counting what each region
selects and refusing an empty one; and a thick cylinder under bore pressure against Lamé.
Lengths in mm, pressures in MPa."""

from __future__ import annotations

import ast
import copy
import math
import re
from pathlib import Path

import numpy as np
import pytest
from scenes import BLOCK, RING_A, RING_B, RING_GEO, RING_L, scene, toml

import pfemx
from pfemx.cli import main
from pfemx.scene import SceneError

ROOT = Path(__file__).resolve().parents[1]

#: a quarter of a thick cylinder (inner radius A, outer B, length L along z) in x, y >= 0, made by gmsh
A, B, L, HOLLOW_GEO = RING_A, RING_B, RING_L, RING_GEO


def _scene(regions: dict, geometry: dict | None = None) -> pfemx.Scene:
    d = copy.deepcopy(BLOCK)
    d["regions"] = regions
    if geometry is not None:
        d["geometry"] = geometry
    return scene(d)


def _refused(regions: dict) -> SceneError:
    with pytest.raises(SceneError) as e:
        _scene(regions)
    return e.value


def _selected(s):
    """{name: (local facets, area [mm²])} of the scene's regions on its initial mesh (serial)."""
    import ufl

    from pfemx._dolfinx import MPI, fem, mesh
    from pfemx.geometry import create_body
    from pfemx.regions import locate_regions

    body = create_body(MPI.COMM_WORLD, s.geometry, s.base_dir)
    m = body.mesh
    out = {}
    for name, f in locate_regions(body, s.regions).items():
        mt = mesh.meshtags(m, 2, f, np.ones(len(f), dtype=np.int32))
        area = fem.assemble_scalar(fem.form(fem.Constant(m, 1.0) * ufl.Measure("ds", m, subdomain_data=mt)(1)))
        out[name] = (f, area)
    return out, body


# ---------------------------------------------------------------------------------------- schema
@pytest.mark.unit
def test_the_regions_table_lists_the_keys_the_schema_reads():
    text = (ROOT / "docs" / "scenes.md").read_text().split("\n### regions\n")[1].split("\n### ")[0]
    documented = set()
    for line in text.splitlines():
        if line.startswith("| `"):
            documented |= {k for k in re.findall(r"`([^`]+)`", line.split("|")[1])}
    err = _refused({"r": {"all": True, "zz": 1}})
    accepted = set(ast.literal_eval(re.search(r"expected one of (\[.*\])", str(err)).group(1)))
    assert {k for k in documented if "." not in k} == accepted
    for table, regions in (("cylinder", {"cylinder": {"zz": 1}}), ("sphere", {"sphere": {"zz": 1}}),
                           ("normal", {"normal": {"zz": 1}}), ("plane", {"plane": {"zz": 1}})):
        err = _refused({"r": regions})
        keys = set(ast.literal_eval(re.search(r"expected one of (\[.*\])", str(err)).group(1)))
        assert {k.split(".")[1] for k in documented if k.startswith(f"{table}.")} == keys, table
    assert _scene({"r": {"normal": {"direction": [0, 0, 1]}}}).regions["r"].angle == 10.0  # the documented default


@pytest.mark.unit
def test_the_examples_of_the_regions_section_are_read():
    import tomllib

    text = (ROOT / "docs" / "scenes.md").read_text().split("\n### regions\n")[1].split("\n### ")[0]
    blocks = re.findall(r"```toml\n(.*?)```", text, flags=re.DOTALL)
    assert len(blocks) == 4
    for block in blocks:
        regions = tomllib.loads(block)["regions"]
        assert set(_scene(regions).regions) == set(regions)


@pytest.mark.unit
def test_new_selectors_are_read():
    s = _scene({"z0": {"plane": {"axis": "z", "value": 0.0}},
                "bore": {"cylinder": {"axis": "z", "point": [1, 2, 3], "radius": 0.5}, "tol": 1e-6,
                         "none_of": ["z0"]},
                "ball": {"sphere": {"centre": [0, 0, 0], "radius": 2}},
                "up": {"normal": {"direction": [0, 0, 2], "angle": 30}},
                "both": {"any_of": ["z0", "up"]}})
    r = s.regions
    assert (r["bore"].kind, r["bore"].axis, r["bore"].point, r["bore"].radius, r["bore"].none_of) == \
        ("cylinder", "z", (1.0, 2.0, 3.0), 0.5, ("z0",))
    assert (r["ball"].kind, r["ball"].centre, r["ball"].radius) == ("sphere", (0.0, 0.0, 0.0), 2.0)
    assert (r["up"].kind, r["up"].normal, r["up"].angle) == ("normal", (0.0, 0.0, 1.0), 30.0)
    assert (r["both"].kind, r["both"].any_of) == ("combination", ("z0", "up"))


BAD = [
    ({"s": {"sphere": {"center": [0, 0, 0], "radius": 1}}}, "regions.s.sphere.center", "write 'centre'"),
    ({"s": {"sphere": {"centre": [0, 0, 0]}}}, "regions.s.sphere.radius", "is required but missing"),
    ({"s": {"sphere": {"centre": [0, 0, 0], "radius": -1}}}, "regions.s.sphere.radius", "must be > 0"),
    ({"c": {"cylinder": {"axis": "w", "point": [0, 0, 0], "radius": 1}}}, "regions.c.cylinder.axis",
     r"expected one of \['x', 'y', 'z'\], got 'w'"),
    ({"c": {"cylinder": {"axis": "z", "radius": 1}}}, "regions.c.cylinder.point", "is required but missing"),
    ({"c": {"cylinder": {"axis": "z", "point": [0, 0], "radius": 1}}}, "regions.c.cylinder.point",
     "expected a list of 3 numbers"),
    ({"n": {"normal": {"direction": [0, 0, 0]}}}, "regions.n.normal.direction", "must not be the zero vector"),
    ({"n": {"normal": {"direction": [0, 0, 1], "angle": 180}}}, "regions.n.normal.angle", "below 180 degrees"),
    ({"n": {"normal": {"angle": 5}}}, "regions.n.normal.direction", "is required but missing"),
    ({"a": {"all_of": "b"}}, "regions.a.all_of", "expected a non-empty list of region names"),
    ({"a": {"any_of": []}}, "regions.a.any_of", "expected a non-empty list of region names"),
    ({"a": {"none_of": ["nope"]}}, "regions.a.none_of", r"unknown region 'nope'; defined regions: \['a'\]"),
    ({"a": {"all_of": ["a"]}}, "regions.a.all_of", r"region 'a' refers back to 'a' \(a -> a\)"),
    ({"a": {"all_of": ["b"]}, "b": {"any_of": ["c"]}, "c": {"none_of": ["a"]}}, "regions.c.none_of",
     r"region 'a' refers back to 'c' \(a -> b -> c -> a\): combinations must not form a cycle"),
    ({"p": {"point": [0, 0, 0]}, "a": {"all_of": ["p"]}}, "regions.a.all_of", "region 'p' is a point"),
    ({"p": {"point": [0, 0, 0], "normal": {"direction": [1, 0, 0]}}}, "regions.p.normal", "takes no filter"),
    ({"a": {"cylinder": {"axis": "z", "point": [0, 0, 0], "radius": 1}, "sphere": {"centre": [0, 0, 0],
                                                                                     "radius": 1}}},
     "regions.a", r"give exactly one selector .*got \['cylinder', 'sphere'\]"),
    ({"a": {"tol": 1e-3}}, "regions.a", r"got none \(or only the filters normal, all_of, any_of, none_of\)"),
]


@pytest.mark.unit
@pytest.mark.parametrize(("regions", "key", "message"), BAD, ids=[b[1] + f"-{i}" for i, b in enumerate(BAD)])
def test_bad_region_is_one_line_naming_the_key(regions, key, message):
    err = _refused(regions)
    assert err.key == key and re.search(message, str(err)) and "\n" not in str(err), str(err)


@pytest.mark.unit
def test_a_filtered_all_region_is_not_the_whole_boundary_for_the_dirichlet_overlap():
    d = copy.deepcopy(BLOCK)
    d["regions"]["up"] = {"all": True, "normal": {"direction": [0, 0, 1]}}
    d["bc"] = [{"region": "x0", "type": "displacement", "ux": 0.0},
               {"region": "up", "type": "displacement", "ux": "0.1*t"}]
    scene(d)  # x0 and the top face share only an edge: not refused as surely overlapping
    d["regions"]["up"] = {"all": True}
    with pytest.raises(SceneError, match="is the whole boundary"):
        scene(d)


# ---------------------------------------------------------------------------------------- selection
def test_normal_filter_and_combinations_on_a_box():
    """A 2x3x4 box of 2x2x2 divisions: each face 8 facets (2 triangles per square)."""
    geometry = {"type": "box", "lower": [0, 0, 0], "upper": [2, 3, 4], "divisions": [2, 2, 2]}
    s = _scene({"top": {"normal": {"direction": [0, 0, 1]}},
                "top_tilted": {"normal": {"direction": [0, 0.3, 1], "angle": 20}},  # 16.7° off +z
                "bottom": {"plane": {"axis": "z", "value": 0.0}},
                "x0": {"plane": {"axis": "x", "value": 0.0}},
                "ends": {"any_of": ["top", "bottom"]},
                "side": {"none_of": ["top", "bottom"]},
                "x0_strip": {"box": {"lower": [0, 0, 0], "upper": [0, 3, 2]}},
                "x0_upper": {"all_of": ["x0"], "none_of": ["x0_strip"]},
                "x0_lower": {"all_of": ["x0", "x0_strip"]},
                "skin": {"all": True}}, geometry)
    sel, _ = _selected(s)
    area = {n: a for n, (_, a) in sel.items()}
    count = {n: len(f) for n, (f, _) in sel.items()}
    assert count["top"] == count["top_tilted"] == count["bottom"] == 8
    assert area["top"] == pytest.approx(6.0, rel=1e-12)
    assert np.array_equal(sel["top"][0], sel["top_tilted"][0])
    assert count["ends"] == 16 and area["ends"] == pytest.approx(12.0, rel=1e-12)
    assert count["side"] == 32 and area["side"] == pytest.approx(2 * (2 * 4 + 3 * 4), rel=1e-12)
    assert count["skin"] == 48
    assert count["x0_upper"] == 4 and area["x0_upper"] == pytest.approx(6.0, rel=1e-12)  # z in [2, 4] of x = 0
    assert count["x0_lower"] == 4 and area["x0_lower"] == pytest.approx(6.0, rel=1e-12)
    assert np.array_equal(np.union1d(sel["x0_lower"][0], sel["x0_upper"][0]), sel["x0"][0])


def test_an_empty_combination_is_refused_on_its_name():
    from pfemx.regions import locate_regions

    s = _scene({"x0": {"plane": {"axis": "x", "value": 0.0}}, "z0": {"plane": {"axis": "z", "value": 0.0}},
                "edge": {"all_of": ["x0", "z0"]}})
    from pfemx._dolfinx import MPI
    from pfemx.geometry import create_body

    with pytest.raises(SceneError, match=r"^scene key 'regions.edge': selects no boundary facet of the mesh "
                                         r"\(all_of\)"):
        locate_regions(create_body(MPI.COMM_WORLD, s.geometry), s.regions)


def test_cylinder_selects_the_lateral_surface_of_a_cylinder_mesh():
    R, H = 2.0, 5.0
    geometry = {"type": "cylinder", "radius": R, "length": H, "axis": "z", "size": 0.5}
    s = _scene({"side": {"cylinder": {"axis": "z", "point": [0, 0, -7.0], "radius": R}},  # any point of the axis
                "side_tol": {"cylinder": {"axis": "z", "point": [0, 0, 0], "radius": R}, "tol": 1e-6},
                "top": {"plane": {"axis": "z", "value": H}}, "bottom": {"plane": {"axis": "z", "value": 0.0}},
                "ends": {"any_of": ["top", "bottom"]},
                "skin": {"all": True},
                "no_side": {"none_of": ["side"]},
                "off_axis": {"cylinder": {"axis": "x", "point": [0, 0, 0], "radius": R}, "tol": 1e-6}}, geometry)
    with pytest.raises(SceneError, match="regions.off_axis"):  # an x axis touches the body along lines only
        _selected(s)
    del s.regions["off_axis"]
    sel, _ = _selected(s)
    area = {n: a for n, (_, a) in sel.items()}
    # gmsh puts the surface vertices on the circle: the faceted side is a polygon prism within a
    # fraction of a percent of the smooth 2πRH, and the side and the ends share no facet
    assert np.array_equal(sel["side"][0], sel["side_tol"][0])
    assert area["side"] == pytest.approx(2 * math.pi * R * H, rel=5e-3) and area["side"] < 2 * math.pi * R * H
    assert area["ends"] == pytest.approx(2 * math.pi * R**2, rel=1e-2)
    assert len(sel["side"][0]) + len(sel["ends"][0]) == len(sel["skin"][0])
    assert np.array_equal(sel["no_side"][0], sel["ends"][0])


def test_sphere_selects_the_outer_surface_of_a_sphere_octant(tmp_path):
    """A sphere octant of radius 3 (gmsh): the curved surface has the area πR²/2, each flat face πR²/4."""
    R = 3.0
    (tmp_path / "octant.geo").write_text(f'SetFactory("OpenCASCADE");\nSphere(1) = {{0, 0, 0, {R}, 0, Pi/2, Pi/2}};\n')
    geometry = {"type": "gmsh", "file": str(tmp_path / "octant.geo"), "size": 0.4}
    s = _scene({"outer": {"sphere": {"centre": [0, 0, 0], "radius": R}, "tol": 1e-6},
                "skin": {"all": True},
                "flat": {"none_of": ["outer"]},
                "cap": {"normal": {"direction": [0, 0, 1], "angle": 30}, "all_of": ["outer"]},
                "z0": {"normal": {"direction": [0, 0, -1], "angle": 1}}}, geometry)
    sel, _ = _selected(s)
    area = {n: a for n, (_, a) in sel.items()}
    assert area["outer"] == pytest.approx(math.pi * R**2 / 2, rel=1e-2)
    assert area["flat"] == pytest.approx(3 * math.pi * R**2 / 4, rel=1e-2)
    assert area["z0"] == pytest.approx(math.pi * R**2 / 4, rel=1e-2)
    # the cap within 30° of the pole: the spherical cap of height R(1 - cos 30°), 2πR·h over 4 octants
    assert area["cap"] == pytest.approx(2 * math.pi * R * R * (1 - math.cos(math.radians(30))) / 4, rel=0.1)
    assert len(sel["outer"][0]) + len(sel["flat"][0]) == len(sel["skin"][0])


def test_outward_normals_point_out_of_the_box():
    from pfemx._dolfinx import MPI, mesh
    from pfemx.geometry import create_body
    from pfemx.regions import outward_normals

    s = _scene({"skin": {"all": True}})
    m = create_body(MPI.COMM_WORLD, s.geometry).mesh
    m.topology.create_connectivity(2, 3)
    f = mesh.exterior_facet_indices(m.topology)
    n = outward_normals(m, f)
    x = m.geometry.x[mesh.entities_to_geometry(m, 2, f)].mean(axis=1)
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0)
    assert np.all(np.einsum("ij,ij->i", n, x - 0.5) > 0)  # the centre of the unit cube is inside
    assert np.allclose(np.abs(n).max(axis=1), 1.0)  # axis-aligned faces


# ---------------------------------------------------------------------------------------- pfemx check
def test_check_counts_each_region_and_refuses_an_empty_one(tmp_path, capsys):
    d = copy.deepcopy(BLOCK)  # unit cube of 2x2x2 divisions: a face has 8 facets and 9 particles
    d["regions"] = {"x0": {"plane": {"axis": "x", "value": 0.0}},
                    "up": {"normal": {"direction": [0, 0, 1]}},
                    "side": {"none_of": ["up", "z0"]}, "z0": {"plane": {"axis": "z", "value": 0.0}},
                    "corner": {"point": [1.0, 1.0, 1.0], "tol": 1e-6}}
    f = tmp_path / "cube.toml"
    f.write_text(toml(d))
    assert main(["check", str(f)]) == 0
    out = capsys.readouterr().out.splitlines()
    lines = {ln.split()[1]: ln for ln in out if ln.startswith("region ")}
    assert re.fullmatch(r"region x0 +8 boundary facets, 9 particles", lines["x0"])
    assert re.fullmatch(r"region up +8 boundary facets, 9 particles", lines["up"])
    assert re.fullmatch(r"region side +32 boundary facets, 24 particles", lines["side"])  # 4 faces: 3 rows of 8
    assert re.fullmatch(r"region corner +1 particle \(point\)", lines["corner"])
    d["regions"]["ring"] = {"cylinder": {"axis": "z", "point": [0.5, 0.5, 0.0], "radius": 0.3}}
    f.write_text(toml(d))
    assert main(["check", str(f)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"pfemx: scene key 'regions.ring' ({f}, line "), err
    assert "selects no boundary facet of the mesh (cylinder selector)" in err
    assert main(["check", "--no-mesh", str(f)]) == 0  # the reader alone does not see it


@pytest.mark.mpi
def test_check_counts_are_the_same_on_two_ranks(tmp_path, capsys):
    """Each rank selects among its own facets; the counts are summed over the ranks (owned ones only)."""
    from launch import run_mpi

    d = copy.deepcopy(BLOCK)
    d["geometry"] = {"type": "cylinder", "radius": 2.0, "length": 5.0, "size": 0.6}
    d["regions"] = {"side": {"cylinder": {"axis": "z", "point": [0, 0, 0], "radius": 2.0}},
                    "top": {"normal": {"direction": [0, 0, 1]}}, "bottom": {"plane": {"axis": "z", "value": 0.0}},
                    "ends": {"any_of": ["top", "bottom"]}, "rest": {"none_of": ["side"]}, "skin": {"all": True}}
    f = tmp_path / "c.toml"
    f.write_text(toml(d))
    assert main(["check", str(f)]) == 0
    serial = {ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("region ")}
    p = run_mpi(2, ["-m", "pfemx.cli", "check", str(f)])
    assert {ln for ln in p.stdout.splitlines() if ln.startswith("region ")} == serial and len(serial) == 6


@pytest.mark.parametrize("demo", sorted(str(p.relative_to(ROOT)) for p in (ROOT / "demos").glob("*/*.toml")))
def test_check_passes_on_the_demos(demo, capsys):
    assert main(["check", str(ROOT / demo)]) == 0
    s = pfemx.load_scene(ROOT / demo)
    assert sum(ln.startswith("region ") for ln in capsys.readouterr().out.splitlines()) == len(s.regions)


# ---------------------------------------------------------------------------------------- a run
def test_thick_cylinder_under_bore_pressure_matches_lame(tmp_path):
    """A quarter of a thick cylinder in plane strain (both ends on symmetry planes z), pressure p on
    the bore selected by ``cylinder`` without the end planes: the radial displacement of the bore,
    u(A) = (1+ν) p A² / (E (B² − A²)) · ((1 − 2ν) A + B²/A) (Lamé), within the P1 discretization."""
    (tmp_path / "ring.geo").write_text(HOLLOW_GEO)
    E, nu, p = 1000.0, 0.3, 1.0
    d = copy.deepcopy(BLOCK)
    d["geometry"] = {"type": "gmsh", "file": "ring.geo", "size": 1.0}
    d["regions"] = {"x0": {"plane": {"axis": "x", "value": 0.0}}, "y0": {"plane": {"axis": "y", "value": 0.0}},
                    "z0": {"plane": {"axis": "z", "value": 0.0}}, "z1": {"plane": {"axis": "z", "value": L}},
                    "bore": {"cylinder": {"axis": "z", "point": [0, 0, 0], "radius": A}, "tol": 1e-6,
                             "none_of": ["z0", "z1"]}}
    d["material"] = {"law": "linear_elastic", "E": E, "nu": nu}
    d["formulation"] = {"type": "u", "kinematics": "linear"}
    d["bc"] = [{"region": "x0", "type": "symmetry"}, {"region": "y0", "type": "symmetry"},
               {"region": "z0", "type": "symmetry"}, {"region": "z1", "type": "symmetry"},
               {"region": "bore", "type": "pressure", "value": f"{p}*t"}]
    d["time"] = {"end": 1.0, "dt": 1.0}
    d["output"] = {"fields": False, "probes": {"bore": [A, 0.0, L / 2], "outer": [0.0, B, L / 2]}}
    f = tmp_path / "ring.toml"
    f.write_text(toml(d))
    r = pfemx.run(pfemx.load_scene(f), tmp_path / "out", progress=False)
    assert r.completed

    def lame(radius):
        return (1 + nu) * p * A**2 / (E * (B**2 - A**2)) * ((1 - 2 * nu) * radius + B**2 / radius)

    assert r.history["bore_ux"][-1] == pytest.approx(lame(A), rel=0.03)
    assert r.history["outer_uy"][-1] == pytest.approx(lame(B), rel=0.03)
