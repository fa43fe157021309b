"""Every bad input a one-line error (issue 16): formulas that cannot be evaluated or leave the
finite numbers, conflicting Dirichlet conditions, files that are no TOML text, degenerate or
too large geometry — all refused when the scene is loaded, as a SceneError naming the key.

Pure Python: only ``pfemx.scene`` and ``pfemx.cli`` are imported (no DOLFINx).
"""

from __future__ import annotations

import math
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
from scenes import BAR_TOML

from pfemx.cli import main
from pfemx.scene import SceneError, load_scene, scene_from_dict, scene_from_text
from pfemx.scene.schema import (
    BASE_BYTES,
    ITERATIVE_BYTES,
    LU_BYTES,
    MEMORY_ENV,
    estimate_size,
    physical_memory,
)

# tier (tests/conftest.py): no DOLFINx model is built, no scene is run
pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parents[1]

BASE = BAR_TOML


def sub(old: str, new: str, text: str = BASE) -> str:
    assert text.count(old) == 1, f"{old!r} occurs {text.count(old)} times"
    return text.replace(old, new)


def with_bc(block: str, text: str = BASE) -> str:
    """The scene with one more [[bc]] table just before [time]."""
    return sub("[time]\n", "[[bc]]\n" + block + "\n[time]\n", text)


def refused(text: str, key: str, message: str) -> SceneError:
    """Loading ``text`` raises one SceneError on ``key`` whose message matches ``message``, on one line."""
    with pytest.raises(SceneError) as info:
        scene_from_text(text, source="bad.toml")
    err = info.value
    assert err.key == key, str(err)
    assert re.search(message, str(err)), str(err)
    assert "\n" not in str(err)
    return err


def raw(text: str = BASE) -> dict:
    return tomllib.loads(text)


# ------------------------------------------------------------------------------ 1. formulas at load
def test_power_tower_does_not_hang_and_is_refused():
    """'9**9**9' built a 370-million-digit integer when evaluated (the run hung): now every literal is a
    float64, the power overflows to inf at once and the load refuses it. In a subprocess with a
    timeout, so that the old code fails the test rather than hanging the suite."""
    code = ("from pfemx.scene import scene_from_text, SceneError\n"
            "from pfemx.scene.expressions import parse_scalar_function\n"
            "print(parse_scalar_function('9**9**9', allow_space=False, key='k')(0.0))\n"
            f"text = {sub('ux = \"1.0*t\"', 'ux = \"9**9**9\"')!r}\n"
            "try:\n    scene_from_text(text, source='bad.toml')\nexcept SceneError as err:\n    print(err)\n")
    try:
        p = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=30,
                           check=False)
    except subprocess.TimeoutExpired:
        pytest.fail("evaluating or loading ux = '9**9**9' did not finish in 30 s")
    assert p.returncode == 0, p.stderr
    value, message = p.stdout.splitlines()
    assert value == "inf"
    assert message == ("scene key 'bc[1].ux' (bad.toml, line 30): the formula '9**9**9' is not finite at "
                                "t = 0 s (a division by zero, the log or square root of a negative, or an overflow)")


@pytest.mark.parametrize(("formula", "message"), [
    ("sqrt(t, t, t)", r"sqrt\(\) takes 1 argument, got 3"),
    ("where(t)", r"where\(\) takes 3 arguments, got 1"),
    ("heaviside(t)", r"heaviside\(\) takes 2 arguments, got 1"),
    ("max(t, 1, 2)", r"max\(\) takes 2 arguments, got 3"),
    ("sin()", r"sin\(\) takes 1 argument, got 0"),
], ids=["sqrt-3", "where-1", "heaviside-1", "max-3", "sin-0"])
def test_function_arity_is_checked_at_load(formula, message):
    """np.where(t) returns a tuple and np.sqrt(t, t, t) raises: mid-run tracebacks before."""
    refused(sub('ux = "1.0*t"', f'ux = "{formula}"'), "bc[1].ux", rf"formula '{re.escape(formula)}': {message}$")


def test_division_by_zero_in_time_names_key_and_time():
    err = refused(sub('ux = "1.0*t"', 'ux = "1/(t-0.5)"'), "bc[1].ux", "")
    assert str(err) == ("scene key 'bc[1].ux' (bad.toml, line 30): the formula '1/(t-0.5)' is not finite at "
                        "t = 0.5 s (a division by zero, the log or square root of a negative, or an overflow)")


def test_a_function_of_time_only_names_no_point():
    text = with_bc('region = "right"\ntype = "pressure"\nvalue = "log(t - 0.25)"\n')
    err = refused(text, "bc[2].value", r"the formula 'log\(t - 0\.25\)' is not finite at t = 0 s \(a division")
    assert "(x, y, z)" not in str(err)


def test_sampled_over_the_run_interval_only(unshifted):
    """Sampled at 65 times in [time.start, time.end], ends included, and on the step grid start + k dt / 2
    (t = 2 with dt = 0.25 is a step; not one of the 65 in [0, 3]): a pole after the end is harmless.
    The step grid is the one written (pytest --dt-ulps moves it off t = 2, and the run too)."""
    text = sub('ux = "1.0*t"', 'ux = "1/(t-2)"')
    scene_from_text(text, source="ok.toml")  # t in [0, 1]
    refused(sub("end = 1.0", "end = 3.0", text), "bc[1].ux", r"not finite at t = 2 s")
    refused(sub("end = 1.0", "start = -1.0\nend = 1.0", sub('ux = "1.0*t"', 'ux = "sqrt(t)"')), "bc[1].ux",
            r"not finite at t = -1 s")


def test_space_dependent_formula_sampled_at_the_box_corners_and_centre():
    refused(sub('ux = "1.0*t"', 'ux = "t/(x - 10)"'), "bc[1].ux",
            r"'t/\(x - 10\)' is not finite at t = 0 s, \(x, y, z\) = \(10, 0, 0\) mm")
    refused(sub('ux = "1.0*t"', 'ux = "log(y - 0.5)"'), "bc[1].ux", r"\(x, y, z\) = \(0, 0, 0\) mm")
    scene_from_text(sub('ux = "1.0*t"', 'ux = "t*sqrt(x)*log(1 + y)"'), source="ok.toml")  # x, y >= 0 on the body


def test_a_conditional_on_points_is_refused_with_the_fix():
    refused(sub('ux = "1.0*t"', 'ux = "t if x > 5 else 0"'), "bc[1].ux",
            r"cannot be evaluated at t = 0 s: .*where\(cond, a, b\)")
    scene_from_text(sub('ux = "1.0*t"', 'ux = "where(x > 5, t, 0)"'), source="ok.toml")


def test_overflow_and_non_finite_literals():
    refused(sub('ux = "1.0*t"', 'ux = "1e308*10*t + 1"'), "bc[1].ux", r"is not finite at t = 0 s")
    refused(sub('ux = "1.0*t"', 'ux = "exp(1000*t)"'), "bc[1].ux", r"is not finite at t = 0\.71875 s")
    refused(sub('ux = "1.0*t"', "ux = inf"), "bc[1].ux", r"expected a finite number, got inf")
    refused(sub('ux = "1.0*t"', "ux = { t = [0.0, 1.0], value = [0.0, nan] }"), "bc[1].ux",
            r"expected finite table entries, got nan")


def test_integer_looking_results_still_work():
    """Literals are float64 now: powers, remainders and integer constants give the same floats as before."""
    s = scene_from_text(sub('ux = "1.0*t"', 'ux = "2**3 + 7 % 4 + t**2"'), source="ok.toml")
    fn = s.bcs[1].components[0]
    assert fn(3.0, np.zeros((3, 2))).tolist() == [20.0, 20.0]
    d = raw()
    d["bc"][1]["ux"] = 3
    v = scene_from_dict(d).bcs[1].components[0](0.5)
    assert v == 3.0 and isinstance(v, float)
    d["bc"][1]["ux"] = "where(t < 0.5, 2*t, 1)"
    assert scene_from_dict(d).bcs[1].components[0](0.25, np.zeros((3, 1))).tolist() == [0.5]


def test_integer_beyond_the_float_range_is_a_scene_error():
    """A TOML integer has no size limit: math.isfinite(10**400) raised OverflowError (a traceback)."""
    refused(sub("E = 100.0", "E = 1" + "0" * 400), "material.E",
            r"expected a finite number, got an integer of 401 digits")
    refused(sub("divisions = [10, 1, 1]", "divisions = [1" + "0" * 400 + ", 1, 1]"), "geometry.divisions",
            r"expected a list of 3 numbers, got \[an integer of 401 digits, 1, 1\]")
    refused(sub('ux = "1.0*t"', "ux = 1" + "0" * 400), "bc[1].ux", r"within the floating-point range")


def test_transform_is_sampled_on_the_generated_points_and_conditions_on_the_transformed():
    text = sub('divisions = [10, 1, 1]', 'divisions = [10, 1, 1]\ntransform = ["x/(y - 1)", "y", "z"]')
    refused(text, "geometry.transform", r"'x/\(y - 1\)' is not finite at t = 0 s, \(x, y, z\) = \(0, 1, 0\) mm")
    shifted = sub('divisions = [10, 1, 1]', 'divisions = [10, 1, 1]\ntransform = ["x + 5", "y", "z"]')
    pole = sub('ux = "1.0*t"', 'ux = "t/(x - 15)"', shifted)
    refused(pole, "bc[1].ux", r"\(x, y, z\) = \(15, 0, 0\) mm")  # the body is x in [5, 15]
    scene_from_text(sub('ux = "1.0*t"', 'ux = "t/(x - 15)"'), source="ok.toml")  # untransformed: x <= 10


def test_thermal_and_initial_velocity_formulas():
    d = raw()
    d["material"]["density"] = 1e-9
    d["thermal"] = {"conductivity": 1.0, "capacity": 1.0, "bc": [{"region": "left", "type": "temperature",
                                                                   "value": "293.15 + 1/(t - 1)"}]}
    with pytest.raises(SceneError, match=r"^scene key 'thermal\.bc\[0\]\.value': .* not finite at t = 1 s"):
        scene_from_dict(d)
    d = raw()
    d["material"]["density"] = 1e-9
    d["dynamics"] = {"initial_velocity": ["1/x", 0.0, 0.0]}
    with pytest.raises(SceneError, match=r"^scene key 'dynamics\.initial_velocity': .* at t = 0 s, "
                                         r"\(x, y, z\) = \(0, 0, 0\) mm"):
        scene_from_dict(d)


def test_gmsh_body_formulas_are_evaluated_but_not_judged_in_space():
    """The gmsh body is not read at load: '1/x' may be fine on it; what cannot be evaluated is refused."""
    d = raw()
    d["geometry"] = {"type": "gmsh", "file": "body.msh"}
    d["bc"][1]["ux"] = "t/x"
    assert scene_from_dict(d).estimate is None
    d["bc"][1]["ux"] = "t if x > 0 else 0"
    with pytest.raises(SceneError, match=r"cannot be evaluated"):
        scene_from_dict(d)
    d["bc"][1]["ux"] = "1/(t - 0.5)"  # in time it is still judged
    with pytest.raises(SceneError, match=r"not finite at t = 0\.5 s"):
        scene_from_dict(d)


def test_formula_length_is_bounded():
    refused(sub('ux = "1.0*t"', 'ux = "' + "+".join(["t"] * 1200) + '"'), "bc[1].ux", r"at most 2000 are accepted")


# ------------------------------------------------------------------------------ 2. conflicting Dirichlet conditions
def test_same_component_same_region_twice_is_refused():
    err = refused(with_bc('region = "right"\ntype = "displacement"\nux = "2*t"\n'), "bc[2].ux", "")
    assert str(err) == ("scene key 'bc[2].ux' (bad.toml, line 35): prescribes u_x on region 'right', which bc[1] "
                        "already prescribes (u_x = '1.0*t' there, u_x = '2*t' here): give each component of a "
                        "particle one value")


def test_symmetry_prescribes_the_normal_component():
    refused(with_bc('region = "left"\ntype = "displacement"\nux = "0.1*t"\n'), "bc[2].ux",
            r"prescribes u_x on region 'left', which bc\[0\] already prescribes \(symmetry \(u_x = 0\) there")
    refused(with_bc('region = "right"\ntype = "symmetry"\nnormal = "x"\n'), "bc[2].normal",
            r"which bc\[1\] already prescribes \(u_x = '1\.0\*t' there, symmetry \(u_x = 0\) here\)")
    refused(with_bc('region = "right"\ntype = "velocity"\nvx = 1.0\n'), "bc[2].vx",
            r"u_x = '1\.0\*t' there, v_x = 1\.0")


def test_same_selector_under_two_names_and_the_whole_boundary():
    text = sub("skin = { all = true }",
               "skin = { all = true }\nright2 = { plane = { axis = \"x\", value = 10.0 }, tol = 1e-3 }")
    refused(with_bc('region = "right2"\ntype = "displacement"\nux = 0.0\n', text), "bc[2].ux",
            r"on region 'right2', which selects the same as region 'right', where bc\[1\] already prescribes it")
    refused(with_bc('region = "skin"\ntype = "displacement"\nux = 0.0\nuy = 0.0\n'), "bc[2].ux",
            r"on region 'skin', which overlaps region 'right' \('skin' is the whole boundary\), where bc\[1\]")


def test_agreeing_or_undecidable_prescriptions_are_accepted():
    # equal values agree on the overlap: the whole boundary held at u_x = 0 with the symmetry plane u_x = 0
    text = sub('ux = "1.0*t"', "uy = 0.0")
    scene_from_text(with_bc('region = "skin"\ntype = "displacement"\nux = 0\n', text), source="ok.toml")
    scene_from_text(with_bc('region = "left"\ntype = "velocity"\nvx = 0.0\nvy = "0.5*t"\n'), source="ok.toml")
    # the same formula, written with other spacing
    scene_from_text(with_bc('region = "right"\ntype = "displacement"\nux = "1.0 * t"\n'), source="ok.toml")
    # other components of the same region, and a point region (it may lie inside the body)
    scene_from_text(with_bc('region = "left"\ntype = "displacement"\nuy = "0.1*t"\n'), source="ok.toml")
    scene_from_text(with_bc('region = "tip"\ntype = "displacement"\nux = "3*t"\n'), source="ok.toml")


@pytest.mark.skipif(not (ROOT / "demos" / "cutting_ti6al4v" / "cut2d.toml").is_file(), reason="demo not present")
def test_plane_strain_slab_demo_holds_u_z_everywhere_with_one_value():
    """cut2d: u_z = 0 on the base, on both faces (symmetry) and on the whole boundary: all agree."""
    load_scene(ROOT / "demos" / "cutting_ti6al4v" / "cut2d.toml")


# ------------------------------------------------------------------------------ 3. files that are no TOML text
def test_binary_file(tmp_path):
    f = tmp_path / "mesh.toml"
    f.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR")
    with pytest.raises(SceneError, match=r"^scene key '<file>' \(.*mesh\.toml\): '.*mesh\.toml' is a binary file"):
        load_scene(f)


def test_not_utf8(tmp_path):
    f = tmp_path / "latin.toml"
    f.write_bytes(BASE.replace('title = "bar"', 'title = "barre à café"').encode("latin-1"))
    with pytest.raises(SceneError, match=r"is not UTF-8 text \(byte 0xe0 at offset 15\)") as info:
        load_scene(f)
    assert (info.value.key, info.value.line) == ("<file>", 1)


def test_directory_and_missing_file(tmp_path):
    with pytest.raises(SceneError, match=r"is a directory, not a scene file"):
        load_scene(tmp_path)
    with pytest.raises(SceneError, match=r"no scene file at"):
        load_scene(tmp_path / "none.toml")


def test_byte_order_mark_is_accepted(tmp_path):
    f = tmp_path / "bom.toml"
    f.write_bytes(b"\xef\xbb\xbf" + BASE.encode())
    assert load_scene(f).title == "bar"


@pytest.mark.parametrize("kind", ["binary", "latin-1", "directory"])
def test_cli_prints_one_line_and_exits_2(tmp_path, capsys, kind):
    f = tmp_path / "s.toml"
    if kind == "directory":
        f.mkdir()
    else:
        f.write_bytes(b"\x00\x01\x02" if kind == "binary" else "title = \"é\"".encode("latin-1"))
    assert main(["check", str(f)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("pfemx: scene key '<file>'") and "s.toml" in err


# ------------------------------------------------------------------------------ 4. geometry: degenerate, too large
UNIT = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [0, 0, 1], [1, 0, 1], [0, 1, 1], [1, 1, 1]]


def mapped(corners) -> dict:
    d = raw()
    d["geometry"] = {"type": "mapped_box", "corners": corners, "divisions": [2, 2, 2]}
    d["regions"] = {"skin": {"all": True}}
    d["bc"] = []
    return d


def test_mapped_box_flat_or_folded_is_refused():
    scene_from_dict(mapped(UNIT))
    scene_from_dict(mapped([UNIT[i] for i in (1, 0, 3, 2, 5, 4, 7, 6)]))  # mirrored in x: a valid body
    flat = [[x, y, 0] for x, y, _ in UNIT]
    with pytest.raises(SceneError, match=r"^scene key 'geometry\.corners': the hexahedron is flat at corner 0"):
        scene_from_dict(mapped(flat))
    folded = [list(c) for c in UNIT]
    folded[7] = [-1.0, -1.0, -1.0]  # the last corner pulled through the opposite one
    with pytest.raises(SceneError, match=r"^scene key 'geometry\.corners': the hexahedron is folded at corner \d"):
        scene_from_dict(mapped(folded))


@pytest.mark.parametrize(("edit", "key", "message"), [
    (("upper = [10.0, 1.0, 1.0]", "upper = [10.0, 1.0, 0.0]"), "geometry.upper", "must exceed 'lower' in every axis"),
    (("divisions = [10, 1, 1]", "divisions = [10, 0, 1]"), "geometry.divisions", "entries must be > 0"),
], ids=["zero-extent", "zero-divisions"])
def test_degenerate_box_is_refused(edit, key, message):
    refused(sub(*edit), key, message)


@pytest.mark.parametrize(("entry", "key", "message"), [
    ({"radius": 0.0}, "geometry.radius", "must be > 0"),
    ({"length": -1.0}, "geometry.length", "must be > 0"),
    ({"size": 0.0}, "geometry.size", "must be > 0"),
    ({"sector": 0.0}, "geometry.sector", "must be > 0"),
], ids=["radius", "length", "size", "sector"])
def test_degenerate_cylinder_is_refused(entry, key, message):
    d = raw()
    d["geometry"] = {"type": "cylinder", "radius": 1.0, "length": 2.0, "size": 0.5, **entry}
    with pytest.raises(SceneError, match=rf"^scene key '{re.escape(key)}': {message}"):
        scene_from_dict(d)


def test_box_estimate_counts_cells_particles_and_dofs():
    d = raw(sub("divisions = [10, 1, 1]", "divisions = [4, 3, 2]"))
    est = scene_from_dict(d).estimate
    assert (est.cells, est.particles, est.dofs, est.exact) == (144, 60, 240, True)
    assert est.memory == pytest.approx(BASE_BYTES + LU_BYTES * 240 ** (4 / 3))
    for kind, per in (("u", 3), ("u-phi", 4)):
        d["formulation"]["type"] = kind
        assert scene_from_dict(d).estimate.dofs == 60 * per
    d["formulation"]["type"] = "u-p"
    d["solver"] = {"linear": "fieldsplit"}
    assert scene_from_dict(d).estimate.memory == pytest.approx(BASE_BYTES + ITERATIVE_BYTES["fieldsplit"] * 240)


def test_cylinder_estimate_is_near_gmsh():
    """The Taylor bar (R 3.2, L 32.4, 90°, size 0.4): gmsh 4.15 gives 20 512 tets and 4 863 particles."""
    d = raw()
    d["geometry"] = {"type": "cylinder", "radius": 3.2, "length": 32.4, "sector": 90.0, "size": 0.4}
    d["regions"] = {"skin": {"all": True}}
    d["bc"] = []
    est = scene_from_dict(d).estimate
    assert not est.exact
    assert est.cells == pytest.approx(20512, rel=0.05) and est.particles == pytest.approx(4863, rel=0.05)


def test_mesh_larger_than_the_memory_is_refused_naming_divisions(monkeypatch):
    """divisions [2000, 2000, 2000] passed `pfemx check` and died of MemoryError mid-run."""
    monkeypatch.delenv(MEMORY_ENV, raising=False)
    err = refused(sub("divisions = [10, 1, 1]", "divisions = [2000, 2000, 2000]"), "geometry.divisions",
                  r"the initial mesh would have 4\.8e\+10 tetrahedra, 8\.01e\+09 particles and 3\.2e\+10 dofs "
                  r"\(u-p\): a run needs about [\d.]+ PB .*more than the [\d.]+ [GT]B of this machine; "
                  r"use fewer divisions$")
    assert err.line == 7


def test_memory_rule_against_the_available_memory(monkeypatch):
    """The bound is the rule against PFEMX_MEMORY_GB (else the physical memory), also for a cylinder."""
    text = sub("divisions = [10, 1, 1]", "divisions = [20, 20, 20]")  # 37 044 u-p dofs: ~0.78 GB by the rule
    need = BASE_BYTES + LU_BYTES * 37044 ** (4 / 3)
    monkeypatch.setenv(MEMORY_ENV, str(1.01 * need / 1e9))
    assert physical_memory() == pytest.approx(1.01 * need)
    scene_from_text(text, source="ok.toml")
    monkeypatch.setenv(MEMORY_ENV, str(0.99 * need / 1e9))
    refused(text, "geometry.divisions", r"more than the [\d.]+ MB set by PFEMX_MEMORY_GB; use fewer divisions")
    scene_from_text(sub('[time]', '[solver]\nlinear = "fieldsplit"\n\n[time]', text), source="ok.toml")  # linear
    d = raw()
    d["geometry"] = {"type": "cylinder", "radius": 3.2, "length": 32.4, "size": 0.01}
    d["regions"] = {"skin": {"all": True}}
    d["bc"] = []
    with pytest.raises(SceneError, match=r"^scene key 'geometry\.size': the initial mesh would have about .*use a "
                                         r"larger size$"):
        scene_from_dict(d)
    monkeypatch.setenv(MEMORY_ENV, "lots")
    with pytest.raises(SceneError, match=rf"^scene key '{MEMORY_ENV}': expected a memory in GB > 0, got 'lots'"):
        scene_from_text(BASE, source="ok.toml")


def test_check_prints_the_estimate(tmp_path, capsys):
    # --no-mesh: the reader alone (the region counts on the built mesh: tests/test_region_selectors.py)
    f = tmp_path / "bar.toml"
    f.write_text(BASE)
    assert main(["check", "--no-mesh", str(f)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith(f"{f}: valid; effects: mechanics")
    assert re.fullmatch(r"size: 60 tetrahedra, 44 particles, 176 dofs \(u-p\); memory about 1\d\d MB "
                        r"\(serial, mumps\)( of [\d.]+ [GT]B available)?", lines[1]), lines[1]
    g = tmp_path / "g.toml"
    g.write_text(BASE.replace('type = "box"', 'type = "gmsh"\nfile = "body.msh"'))
    assert main(["check", "--no-mesh", str(g)]) == 0
    assert "size: not known before meshing (a gmsh file)" in capsys.readouterr().out


def test_the_estimate_of_the_notes_mesh(monkeypatch):
    """The u-p mesh of 196 608 tets / 143 748 dofs of the DOLFINx notes (32³ divisions) needs ~3.9 GB."""
    monkeypatch.setenv(MEMORY_ENV, "1000")  # loads on a small machine too
    d = raw(sub("divisions = [10, 1, 1]", "divisions = [32, 32, 32]"))
    est = estimate_size(scene_from_dict(d).geometry, scene_from_dict(d).formulation)
    assert (est.cells, est.dofs) == (196608, 143748)
    assert est.memory == pytest.approx(3.94e9, rel=0.01)
    assert math.isclose(est.memory, BASE_BYTES + LU_BYTES * 143748 ** (4 / 3))
