"""Scene validation: bad scenes fail fast with the dotted key, the line and what was expected.

Pure Python: only ``pfemx.scene`` is imported (no DOLFINx). Each bad scene is the valid
``BASE`` text with one edit; the expected line is found in the edited text independently
of :func:`pfemx.scene.errors.locate_key`.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
from scenes import BAR_TOML

from pfemx.scene import Scene, SceneError, scene_from_dict, scene_from_text
from pfemx.scene.expressions import ScalarFunction, parse_scalar_function
from pfemx.scene.schema import DT_ULPS_ENV

# tier (tests/conftest.py): no DOLFINx model is built, no scene is run
pytestmark = pytest.mark.unit

BASE = BAR_TOML + """
[output]
reactions = ["left"]
"""

#: the example scene of docs/scenes.md (section 6), without most of its comments
EXAMPLE = """\
# Finite-strain uniaxial stretch of a 10 mm cube to twice its length.
title = "uniaxial stretch, neo-Hookean, u-p"

[geometry]
type = "box"
lower = [0.0, 0.0, 0.0]
upper = [10.0, 10.0, 10.0]
divisions = [4, 4, 4]

[regions]
x0 = { plane = { axis = "x", value = 0.0 } }
y0 = { plane = { axis = "y", value = 0.0 } }
z0 = { plane = { axis = "z", value = 0.0 } }
x1 = { plane = { axis = "x", value = 10.0 }, tol = 1e-6 }

[material]
law = "neo_hookean"
E = 10.0
nu = 0.45
density = 1.1e-9

[formulation]
type = "u-p"
kinematics = "finite"
stabilization = 1.0

[[bc]]
region = "x0"
type = "symmetry"

[[bc]]
region = "y0"
type = "symmetry"

[[bc]]
region = "z0"
type = "symmetry"

[[bc]]
region = "x1"
type = "displacement"
ux = "10.0*t"

[time]
end = 1.0
dt = 0.1
dt_min = 1e-4
dt_max = 0.25
max_cutbacks = 8
growth = 1.5
easy_iterations = 5

[solver]
rtol = 1e-8
atol = 1e-9
max_it = 25
linesearch = "bt"
linear = "mumps"
predictor = "previous"

[output]
interval = 1
fields = true
reactions = ["x1"]
probes = { corner = [10.0, 10.0, 10.0] }
"""

DOCS = Path(__file__).resolve().parents[1] / "docs" / "scenes.md"


# ------------------------------------------------------------------------------ helpers
def sub(old: str, new: str):
    """An edit replacing the one occurrence of ``old`` in the text."""

    def edit(text: str) -> str:
        assert text.count(old) == 1, f"{old!r} occurs {text.count(old)} times in the base scene"
        return text.replace(old, new)

    return edit


def before_time(block: str):
    """An edit inserting ``block`` (e.g. one more [[bc]]) just before the [time] section."""
    return sub("[time]\n", block + "\n[time]\n")


def append(block: str):
    """An edit appending ``block`` at the end of the text."""
    return lambda text: text + "\n" + block


def line_of(text: str, needle: str, occurrence: int = 1) -> int:
    """1-based number of the line holding the ``occurrence``-th ``needle``."""
    seen = 0
    for i, ln in enumerate(text.splitlines(), start=1):
        if needle in ln:
            seen += 1
            if seen == occurrence:
                return i
    raise AssertionError(f"{needle!r} (occurrence {occurrence}) not in the scene text")


def pattern(key: str, expected: str) -> str:
    """The message: the dotted key, file and (optional) line, then what was expected."""
    return rf"^scene key '{re.escape(key)}' \(bad\.toml(, line \d+)?\): .*{expected}"


def check_bad(text: str, key: str, expected: str, where):
    """Loading ``text`` raises SceneError naming ``key`` at the line ``where`` points to."""
    with pytest.raises(SceneError, match=pattern(key, expected)) as info:
        scene_from_text(text, source="bad.toml")
    err = info.value
    assert err.key == key
    assert err.source == "bad.toml"
    if where is None:
        assert err.line is None
    else:
        needle, n = where if isinstance(where, tuple) else (where, 1)
        assert err.line == line_of(text, needle, n), str(err)
    return err


# ------------------------------------------------------------------------------ bad scenes
# (id, edit of BASE, dotted key, regex of what was expected, line: needle | (needle, n) | None)
BAD = [
    ("missing-material",
     sub('[material]\nlaw = "neo_hookean"\nE = 100.0\nnu = 0.3\n', ""),
     "material", "section is required but missing", None),
    ("missing-time",
     sub("[time]\nend = 1.0\ndt = 0.25\n", ""),
     "time", "section is required but missing", None),
    ("unknown-section",
     append("[materials]\nE = 1.0\n"),
     "materials", r"unknown section; expected one of \['bc', 'contact', 'dynamics', 'formulation', 'geometry'",
     "[materials]"),
    ("unknown-top-level-key",
     sub('title = "bar"', 'titel = "bar"'),
     "titel", "unknown section", 'titel = "bar"'),
    ("misspelled-material-key",
     sub("E = 100.0", "Young = 100.0"),
     "material.Young", r"unknown key; expected one of \['E', 'density', 'law', 'nu'\]", "Young = 100.0"),
    ("missing-material-key",
     sub("E = 100.0\n", ""),
     "material.E", "is required but missing", "[material]"),
    ("E-as-string",
     sub("E = 100.0", 'E = "100"'),
     "material.E", "expected a number, got str '100'", 'E = "100"'),
    ("E-negative",
     sub("E = 100.0", "E = -5.0"),
     "material.E", r"must be > 0, got -5\.0", "E = -5.0"),
    ("E-zero",
     sub("E = 100.0", "E = 0"),
     "material.E", "must be > 0, got 0", "E = 0"),
    ("nu-0.5-neo-hookean",
     sub("nu = 0.3", "nu = 0.5"),
     "material.nu", r"must lie in \(-1, 0\.5\) for the compressible law 'neo_hookean'.*got 0\.5", "nu = 0.5"),
    ("nu-0.6-neo-hookean",
     sub("nu = 0.3", "nu = 0.6"),
     "material.nu", r"must lie in \(-1, 0\.5\) for the compressible law 'neo_hookean'.*got 0\.6", "nu = 0.6"),
    ("nu-minus-1",
     sub("nu = 0.3", "nu = -1.0"),
     "material.nu", r"must lie in \(-1, 0\.5\)", "nu = -1.0"),
    ("density-negative",
     sub("nu = 0.3", "nu = 0.3\ndensity = -1e-9"),
     "material.density", "must be > 0", "density = -1e-9"),
    ("unknown-law",
     sub('law = "neo_hookean"', 'law = "mooney"'),
     "material.law", r"expected one of \['neo_hookean', 'linear_elastic'\], got 'mooney'", 'law = "mooney"'),
    ("bc-unknown-region",
     sub('region = "right"', 'region = "rigth"'),
     "bc[1].region", r"unknown region 'rigth'; defined regions: \['left', 'right', 'skin', 'tip'\]",
     'region = "rigth"'),
    ("unknown-formulation-type",
     sub('type = "u-p"', 'type = "mixed"'),
     "formulation.type", r"expected one of \['u', 'u-p', 'u-phi'\], got 'mixed'", 'type = "mixed"'),
    ("unknown-kinematics",
     sub('type = "u-p"', 'type = "u-p"\nkinematics = "large"'),
     "formulation.kinematics", r"expected one of \['finite', 'linear'\], got 'large'", 'kinematics = "large"'),
    ("divisions-not-integers",
     sub("divisions = [10, 1, 1]", "divisions = [10, 1.5, 1]"),
     "geometry.divisions", r"expected whole numbers, got \[10, 1\.5, 1\]", "divisions = [10, 1.5, 1]"),
    ("divisions-zero",
     sub("divisions = [10, 1, 1]", "divisions = [10, 0, 1]"),
     "geometry.divisions", "entries must be > 0", "divisions = [10, 0, 1]"),
    ("divisions-wrong-length",
     sub("divisions = [10, 1, 1]", "divisions = [10, 1]"),
     "geometry.divisions", "expected a list of 3 numbers", "divisions = [10, 1]"),
    ("upper-equals-lower",
     sub("upper = [10.0, 1.0, 1.0]", "upper = [10.0, 0.0, 1.0]"),
     "geometry.upper", "must exceed 'lower' in every axis", "upper = [10.0, 0.0, 1.0]"),
    ("upper-below-lower",
     sub("upper = [10.0, 1.0, 1.0]", "upper = [-10.0, 1.0, 1.0]"),
     "geometry.upper", "must exceed 'lower' in every axis", "upper = [-10.0, 1.0, 1.0]"),
    ("unknown-geometry-type",
     sub('type = "box"', 'type = "sphere"'),
     "geometry.type", r"expected one of \['box', 'mapped_box', 'cylinder', 'gmsh'\]", 'type = "sphere"'),
    ("formula-unknown-name",
     sub('ux = "1.0*t"', 'ux = "1.0*time"'),
     "bc[1].ux", r"formula '1\.0\*time' uses unknown name 'time' \(allowed: t, x, y, z, pi, e\)",
     'ux = "1.0*time"'),
    ("formula-syntax-error",
     sub('ux = "1.0*t"', 'ux = "1.0*t +"'),
     "bc[1].ux", r"formula '1\.0\*t \+' does not parse", 'ux = "1.0*t +"'),
    ("formula-unknown-function",
     sub('ux = "1.0*t"', 'ux = "sinh(t)"'),
     "bc[1].ux", r"formula 'sinh\(t\)' calls an unknown function; known: \[", 'ux = "sinh(t)"'),
    ("formula-power-caret",
     sub('ux = "1.0*t"', 'ux = "t^2"'),
     "bc[1].ux", "uses BitXor, which is not allowed", 'ux = "t^2"'),
    ("table-times-not-increasing",
     sub('ux = "1.0*t"', "ux = { t = [0.0, 0.0], value = [0.0, 1.0] }"),
     "bc[1].ux", "table times must increase strictly", "ux = { t = [0.0, 0.0]"),
    ("table-wrong-keys",
     sub('ux = "1.0*t"', "ux = { time = [0.0, 1.0], value = [0.0, 1.0] }"),
     "bc[1].ux", "a table needs exactly the keys 't' and 'value'", "ux = { time ="),
    ("traction-wrong-length",
     before_time('[[bc]]\nregion = "right"\ntype = "traction"\nvalue = [0.0, 1.0]\n'),
     "bc[2].value", r"a traction needs \[tx, ty, tz\].*\[MPa\], got \[0\.0, 1\.0\]", "value = [0.0, 1.0]"),
    ("traction-formula-in-x",
     before_time('[[bc]]\nregion = "right"\ntype = "traction"\nvalue = [0.0, "x*t", 0.0]\n'),
     "bc[2].value", r"uses unknown name 'x' \(allowed: t, pi, e\)", 'value = [0.0, "x*t", 0.0]'),
    ("pressure-missing-value",
     before_time('[[bc]]\nregion = "right"\ntype = "pressure"\n'),
     "bc[2].value", "is required but missing", ("[[bc]]", 3)),
    ("pressure-on-point",
     before_time('[[bc]]\nregion = "tip"\ntype = "pressure"\nvalue = 1.0\n'),
     "bc[2].region", "a pressure acts on a surface; region 'tip' is a point", 'region = "tip"'),
    ("velocity-with-displacement-key",
     before_time('[[bc]]\nregion = "right"\ntype = "velocity"\nux = 1.0\n'),
     "bc[2].ux", r"not a key of a 'velocity' condition; expected \['vx', 'vy', 'vz'\]", ("ux = ", 2)),
    ("displacement-without-components",
     before_time('[[bc]]\nregion = "right"\ntype = "displacement"\n'),
     "bc[2]", r"a 'displacement' condition needs at least one of \['ux', 'uy', 'uz'\]", ("[[bc]]", 3)),
    ("unknown-bc-type",
     sub('type = "symmetry"', 'type = "fixed"'),
     "bc[0].type", r"expected one of \['displacement', 'velocity', 'symmetry', 'traction', 'pressure'\]",
     'type = "fixed"'),
    ("bc-missing-region",
     sub('region = "left"\n', ""),
     "bc[0].region", "is required but missing", ("[[bc]]", 1)),
    ("symmetry-non-plane-without-normal",
     before_time('[[bc]]\nregion = "skin"\ntype = "symmetry"\n'),
     "bc[2].normal", r"region 'skin' is not a plane: give normal = 'x', 'y' or 'z'", ("[[bc]]", 3)),
    ("symmetry-bad-normal",
     before_time('[[bc]]\nregion = "skin"\ntype = "symmetry"\nnormal = "r"\n'),
     "bc[2].normal", r"expected one of \['x', 'y', 'z'\], got 'r'", 'normal = "r"'),
    ("dt-above-dt_max",
     sub("dt = 0.25", "dt = 0.25\ndt_max = 0.1"),
     "time.dt", r"must satisfy dt_min <= dt <= dt_max, got .* <= 0\.25 <= 0\.1", "dt = 0.25"),
    ("dt_min-above-dt",
     sub("dt = 0.25", "dt = 0.25\ndt_min = 0.5"),
     "time.dt", r"must satisfy dt_min <= dt <= dt_max, got 0\.5 <= 0\.25", "dt = 0.25"),
    ("end-not-after-start",
     sub("end = 1.0", "start = 2.0\nend = 1.0"),
     "time.end", r"must be > time\.start \(2\.0\), got 1\.0", "end = 1.0"),
    ("dt-negative",
     sub("dt = 0.25", "dt = -0.25"),
     "time.dt", "must be > 0", "dt = -0.25"),
    ("growth-below-one",
     sub("dt = 0.25", "dt = 0.25\ngrowth = 0.5"),
     "time.growth", "must be >= 1, got 0.5", "growth = 0.5"),
    ("max_cutbacks-not-integer",
     sub("dt = 0.25", "dt = 0.25\nmax_cutbacks = 2.5"),
     "time.max_cutbacks", "expected a whole number, got 2.5", "max_cutbacks = 2.5"),
    ("linear-elastic-finite-default",
     sub('law = "neo_hookean"', 'law = "linear_elastic"'),
     "formulation.kinematics", "the law 'linear_elastic' is the small-strain limit: use kinematics = 'linear'",
     "[formulation]"),
    ("linear-elastic-finite-explicit",
     lambda t: sub('type = "u-p"', 'type = "u-p"\nkinematics = "finite"')(
         sub('law = "neo_hookean"', 'law = "linear_elastic"')(t)),
     "formulation.kinematics", "the law 'linear_elastic' is the small-strain limit", 'kinematics = "finite"'),
    ("stabilization-negative",
     sub('type = "u-p"', 'type = "u-p"\nstabilization = -1.0'),
     "formulation.stabilization", "must be >= 0", "stabilization = -1.0"),
    ("reactions-unknown-region",
     sub('reactions = ["left"]', 'reactions = ["left", "middle"]'),
     "output.reactions", r"unknown region 'middle'; defined regions: \['left', 'right', 'skin', 'tip'\]",
     'reactions = ["left", "middle"]'),
    ("output-fields-not-bool",
     sub('reactions = ["left"]', 'reactions = ["left"]\nfields = 1'),
     "output.fields", "expected true or false, got 1", "fields = 1"),
    ("probe-not-a-point",
     sub('reactions = ["left"]', 'reactions = ["left"]\nprobes = { tip = [1.0, 2.0] }'),
     "output.probes.tip", r"expected a list of 3 numbers, got \[1\.0, 2\.0\]", "probes = { tip ="),
    ("solver-unknown-linear",
     append('[solver]\nlinear = "superlu"\n'),
     "solver.linear", r"expected one of \['mumps', 'gamg', 'fieldsplit', 'custom'\], got 'superlu'",
     'linear = "superlu"'),
    ("solver-linesearch-order-range",
     append('[solver]\nlinesearch = "bt"\nlinesearch_order = 4\n'),
     "solver.linesearch_order", "expected 1, 2 or 3, got 4", "linesearch_order = 4"),
    ("solver-linesearch-order-without-backtracking",
     append('[solver]\nlinesearch_order = 1\n'),
     "solver.linesearch_order", "applies to linesearch = 'bt' or 'cp', not 'basic'", "linesearch_order = 1"),
    ("solver-reuse-factorization-range",
     append('[solver]\nreuse_factorization = 1.0\n'),
     "solver.reuse_factorization", r"expected a fraction in \[0, 1\) of the last residual",
     "reuse_factorization = 1.0"),
    ("solver-reuse-factorization-without-lu",
     append('[solver]\nlinear = "gamg"\nreuse_factorization = 0.5\n'),
     "solver.reuse_factorization", "applies to linear = 'mumps'", "reuse_factorization = 0.5"),
    ("solver-lu-precision-choice",
     append('[solver]\nlu_precision = "half"\n'),
     "solver.lu_precision", "'double', 'single'", 'lu_precision = "half"'),
    ("solver-lu-precision-without-lu",
     append('[solver]\nlinear = "gamg"\nlu_precision = "single"\n'),
     "solver.lu_precision", "applies to linear = 'mumps'", 'lu_precision = "single"'),
    ("solver-stall-iterations-not-below-max-it",
     append('[solver]\nmax_it = 20\nstall_iterations = 20\n'),
     "solver.stall_iterations", r"must be below max_it = 20 \(0 turns the stall test off\), got 20",
     "stall_iterations = 20"),
    ("solver-stall-iterations-whole",
     append('[solver]\nstall_iterations = 2.5\n'),
     "solver.stall_iterations", "expected a whole number, got 2.5", "stall_iterations = 2.5"),
    ("solver-stall-reduction-range",
     append('[solver]\nstall_iterations = 10\nstall_reduction = 1.0\n'),
     "solver.stall_reduction", r"expected a factor in \(0, 1\) that ‖R‖ must fall by, e.g. 0.5, got 1.0",
     "stall_reduction = 1.0"),
    ("solver-stall-reduction-without-iterations",
     append('[solver]\nstall_reduction = 0.3\n'),
     "solver.stall_reduction", r"needs solver.stall_iterations > 0", "stall_reduction = 0.3"),
    ("solver-petsc-list-value",
     append('[solver]\npetsc = { ksp_type = ["gmres"] }\n'),
     "solver.petsc.ksp_type", "a PETSc option takes a scalar value", "petsc = { ksp_type"),
    ("region-two-selectors",
     sub("skin = { all = true }", "skin = { all = true, point = [0.0, 0.0, 0.0] }"),
     "regions.skin",
     r"give exactly one selector of plane, box, cylinder, sphere, physical, point, all; got \['point', 'all'\]",
     "skin = { all = true, point"),
    ("region-no-selector",
     sub("skin = { all = true }", "skin = { tol = 1e-3 }"),
     "regions.skin", "give exactly one selector.*got none", "skin = { tol"),
    ("region-physical-without-gmsh",
     sub("skin = { all = true }", 'skin = { physical = "outer" }'),
     "regions.skin.physical", "a physical group needs geometry.type = 'gmsh', not 'box'", "skin = { physical"),
    ("region-all-false",
     sub("skin = { all = true }", "skin = { all = false }"),
     "regions.skin.all", "expected true, got False", "skin = { all = false }"),
    ("region-plane-bad-axis-first",
     sub('left = { plane = { axis = "x"', 'left = { plane = { axis = "q"'),
     "regions.left.plane.axis", r"expected one of \['x', 'y', 'z'\], got 'q'", 'left = { plane = { axis = "q"'),
]


@pytest.mark.parametrize(("edit", "key", "expected", "where"), [c[1:] for c in BAD], ids=[c[0] for c in BAD])
def test_bad_scene_names_key_line_and_expectation(edit, key, expected, where):
    check_bad(edit(BASE), key, expected, where)


def test_remesh_section_parsed_with_defaults():
    import tomllib

    raw = tomllib.loads(BASE)
    raw["remesh"] = {"every": 2, "plastic_work": 5.0}
    s = scene_from_dict(raw)
    assert "remesh" in s.effects
    assert (s.remesh.every, s.remesh.plastic_work, s.remesh.h_max, s.remesh.remove_fraction) == (2, 5.0, None, 0.3)


@pytest.mark.parametrize(("entry", "key", "expected"), [
    ({"every": 0}, "remesh.every", r"must be > 0"),
    ({"remove_fraction": 1.5}, "remesh.remove_fraction", r"must be in \[0, 1\)"),
    ({"min_quality": 2.0}, "remesh.min_quality", r"a radius ratio is at most 1"),
    ({"h_max": -1.0}, "remesh.h_max", r"must be > 0 \[mm\]"),
    ({"reconnect": "yes"}, "remesh.reconnect", r"expected true or false"),
    ({"interval": 1}, "remesh.interval", r"unknown key"),
    ({"alpha": 0.5}, "remesh.alpha", r"expected a number in \(0.8, 10\)"),
], ids=["every", "remove_fraction", "min_quality", "h_max", "reconnect", "unknown", "alpha"])
def test_bad_remesh_section(entry, key, expected):
    import tomllib

    raw = tomllib.loads(BASE)
    raw["remesh"] = entry
    with pytest.raises(SceneError, match=rf"^scene key '{re.escape(key)}': {expected}"):
        scene_from_dict(raw)


def test_remesh_needs_finite_kinematics():
    import tomllib

    raw = tomllib.loads(BASE)
    raw["formulation"]["kinematics"] = "linear"
    raw["remesh"] = {}
    with pytest.raises(SceneError, match=r"^scene key 'remesh': remeshing moves particles"):
        scene_from_dict(raw)


def test_plasticity_takes_either_kinematics():
    """Small-strain J2 (additive split) is accepted with kinematics = "linear", as finite strain is."""
    import tomllib

    for law, kin in (("linear_elastic", "linear"), ("neo_hookean", "linear"), ("neo_hookean", "finite")):
        raw = tomllib.loads(BASE)
        raw["material"]["law"] = law
        raw["formulation"]["kinematics"] = kin
        raw["plasticity"] = {"hardening": "linear", "sigma_y": 450.0, "H": 1290.0}
        s = scene_from_dict(raw)
        assert s.formulation.kinematics == kin and s.plasticity.params["sigma_y"] == 450.0
        assert "plasticity" in s.effects


def test_dict_scene_error_has_no_file_or_line():
    import tomllib

    raw = tomllib.loads(BASE)
    raw["formulation"]["type"] = "u-q"
    with pytest.raises(SceneError, match=r"^scene key 'formulation\.type': expected one of \['u', 'u-p', 'u-phi'\], "
                       r"got 'u-q'$") as info:
        scene_from_dict(raw)
    assert (info.value.key, info.value.source, info.value.line) == ("formulation.type", None, None)


def test_toml_syntax_error_is_a_scene_error():
    text = BASE.replace("nu = 0.3", "nu = = 0.3")
    with pytest.raises(SceneError, match=r"^scene key '<toml>' \(bad\.toml.*\): not valid TOML"):
        scene_from_text(text, source="bad.toml")


def test_toml_syntax_error_line():
    text = BASE.replace("nu = 0.3", "nu = = 0.3")
    with pytest.raises(SceneError) as info:
        scene_from_text(text, source="bad.toml")
    assert info.value.line == line_of(text, "nu = = 0.3")


# ------------------------------------------------------------------------------ fixed bugs (regressions)
def test_line_of_error_in_second_inline_region():
    text = sub('right = { plane = { axis = "x"', 'right = { plane = { axis = "w"')(BASE)
    check_bad(text, "regions.right.plane.axis", r"expected one of \['x', 'y', 'z'\], got 'w'",
              'right = { plane = { axis = "w"')


MAPPED = """\
[geometry]
type = "mapped_box"
corners = [
  [0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0],
  [0, 0, 1], [1, 0, 1], [0, 1, 1],
  [1, 1, 1]
]
divisions = [2.5, 2, 1]

[material]
law = "neo_hookean"
E = 100.0
nu = 0.3

[formulation]
type = "u"

[time]
end = 1.0
dt = 0.5
"""


def test_line_of_key_after_multiline_array():
    check_bad(MAPPED, "geometry.divisions", r"expected whole numbers, got \[2\.5, 2, 1\]", "divisions = [2.5")


@pytest.mark.parametrize(("edit", "key", "expected"), [
    pytest.param(lambda t: "regions = 5\n" + sub(t[t.index("[regions]"):t.index("[material]")], "")(t),
                 "regions", "expected a table",
                 id="regions-not-a-table"),
    pytest.param(sub('reactions = ["left"]', "probes = 5"), "output.probes", "expected a table",
                 id="probes-not-a-table"),
    pytest.param(sub('reactions = ["left"]', 'reactions = [["left"]]'), "output.reactions", "unknown region|expected",
                 id="reactions-nested-list"),
])
def test_wrong_container_type_is_a_scene_error(edit, key, expected):
    with pytest.raises(SceneError, match=pattern(key, expected)):
        scene_from_text(edit(BASE), source="bad.toml")


@pytest.mark.parametrize("formula", [
    pytest.param('"sin"', id="bare-function-name"),
    pytest.param("\"'abc'\"", id="string-constant"),
    pytest.param('"None"', id="None-constant"),
])
def test_formula_that_is_not_a_number_is_refused(formula):
    with pytest.raises(SceneError, match=pattern("bc[1].ux", "formula")):
        scene_from_text(sub('ux = "1.0*t"', f"ux = {formula}")(BASE), source="bad.toml")


# ------------------------------------------------------------------------------ valid scenes
def test_base_scene_is_valid():
    s = scene_from_text(BASE, source="bar.toml")
    assert isinstance(s, Scene)
    assert s.title == "bar"
    assert s.formulation.type == "u-p" and s.formulation.kinematics == "finite"
    assert [bc.type for bc in s.bcs] == ["symmetry", "displacement"]
    assert s.bcs[0].normal == 0  # taken from the plane region 'left'
    assert s.effects == ("mechanics",)


def test_example_scene_parses(unshifted):
    s = scene_from_text(EXAMPLE, source="stretch.toml")
    assert s.geometry.type == "box" and s.geometry.divisions == (4, 4, 4)
    assert s.geometry.upper == (10.0, 10.0, 10.0)
    assert s.material.law == "neo_hookean" and s.material.density == pytest.approx(1.1e-9)
    assert s.material.mu == pytest.approx(10.0 / 2.9)
    assert s.material.kappa == pytest.approx(10.0 / 0.3)
    assert s.formulation == type(s.formulation)("u-p", "finite", 1.0)
    assert [bc.normal for bc in s.bcs[:3]] == [0, 1, 2]
    ux = s.bcs[3].components[0]
    assert ux(0.5, np.zeros((3, 2))).tolist() == [5.0, 5.0]
    assert (s.time.dt, s.time.dt_min, s.time.dt_max, s.time.max_cutbacks) == (0.1, 1e-4, 0.25, 8)
    assert s.output.reactions == ("x1",) and s.output.probes == {"corner": (10.0, 10.0, 10.0)}
    assert s.effects == ("mechanics",)


def _docs_example() -> str:
    m = re.search(r"## 6\. A complete example.*?```toml\n(.*?)```", DOCS.read_text(), re.DOTALL)
    assert m, "no TOML example in section 6 of docs/scenes.md"
    return m.group(1)


@pytest.mark.skipif(not DOCS.is_file(), reason="docs/scenes.md not present")
def test_docs_example_is_valid_and_matches():
    doc = scene_from_text(_docs_example(), source="stretch.toml")
    assert doc == scene_from_text(EXAMPLE, source="stretch.toml")


def test_defaults(unshifted):
    s = scene_from_text(BASE, source="bar.toml")
    assert (s.time.start, s.time.dt_max, s.time.dt_min) == (0.0, 0.25, 0.25 * 0.5 ** 6)
    assert (s.time.max_cutbacks, s.time.growth, s.time.easy_iterations) == (6, 1.5, 5)
    assert (s.solver.rtol, s.solver.atol, s.solver.stol, s.solver.max_it) == (1e-8, 1e-8, 0.0, 25)
    assert (s.solver.linesearch, s.solver.linear, s.solver.predictor, s.solver.petsc) == ("basic", "mumps",
                                                                                        "previous", {})
    assert s.solver.linesearch_order is None  # PETSc's own (cubic for bt)
    assert (s.output.interval, s.output.fields, s.output.probes) == (1, True, {})
    assert s.formulation.stabilization == 1.0
    assert s.material.density is None
    assert s.regions["left"].tol == 1e-8
    assert scene_from_text(BASE.replace('title = "bar"\n', ""), source="dir/beam.toml").title == "beam"


@pytest.mark.parametrize("ulps", [3, -2])
def test_dt_ulps_shifts_every_step_bound(monkeypatch, ulps):
    """PFEMX_DT_ULPS = k (what ``pytest --dt-ulps k`` sets) adds k units in the last place to
    time.dt, dt_min and dt_max, given or defaulted, and nothing else; a non-integer is refused."""
    monkeypatch.setenv(DT_ULPS_ENV, str(ulps))
    s = scene_from_text(EXAMPLE, source="stretch.toml")
    assert (s.time.dt, s.time.dt_min, s.time.dt_max) == tuple(v + ulps * math.ulp(v) for v in (0.1, 1e-4, 0.25))
    assert (s.time.end, s.time.max_cutbacks) == (1.0, 8)
    d = scene_from_text(BASE, source="bar.toml").time
    assert (d.dt, d.dt_max) == (0.25 + ulps * math.ulp(0.25),) * 2 and d.dt_min == d.dt * 0.5**6
    monkeypatch.setenv(DT_ULPS_ENV, "three")
    with pytest.raises(SceneError, match=rf"'{DT_ULPS_ENV}'.*integer.*'three'"):
        scene_from_text(BASE, source="bar.toml")


def test_surface_loads_effect_only_with_traction_or_pressure():
    text = before_time('[[bc]]\nregion = "right"\ntype = "traction"\nvalue = [0.0, "2*t", 0.0]\n')(BASE)
    s = scene_from_text(text, source="bar.toml")
    assert s.effects == ("mechanics", "surface_loads")
    assert [f(0.5) for f in s.bcs[2].vector] == [0.0, 1.0, 0.0]


def test_symmetry_on_non_plane_region_with_normal():
    s = scene_from_text(before_time('[[bc]]\nregion = "skin"\ntype = "symmetry"\nnormal = "z"\n')(BASE),
                        source="bar.toml")
    assert s.bcs[2].normal == 2


# ------------------------------------------------------------------------------ ScalarFunction
def fn(value, allow_space=True) -> ScalarFunction:
    return parse_scalar_function(value, allow_space=allow_space, key="test")


def test_number():
    f = fn(2.5)
    assert f.constant == 2.5
    assert f(0.0) == 2.5 and f(7.0) == 2.5
    assert fn(3)(1.0) == 3.0 and isinstance(fn(3)(1.0), float)
    assert fn(2.5)(1.0, np.zeros((3, 4))).tolist() == [2.5] * 4


def test_formula_in_t():
    f = fn("0.5*t + sin(pi*t) + max(t, 0.25) + e**0", allow_space=False)
    assert not f.uses_space
    assert f(0.0) == pytest.approx(0.25 + 1.0)
    assert f(0.5) == pytest.approx(0.25 + 1.0 + 0.5 + 1.0)
    assert fn("where(t < 0.5, 2*t, 1.0)")(0.75) == 1.0


def test_formula_in_xyz():
    f = fn("t*(x + 2*y - z)")
    assert f.uses_space
    pts = np.array([[0.0, 1.0, 2.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])  # (3, n): columns are points
    out = f(2.0, pts)
    assert out.shape == (3,)
    assert out.tolist() == [0.0, 6.0, 2.0]
    assert fn("where(x > 0.5, t, 0)")(3.0, pts).tolist() == [0.0, 3.0, 3.0]
    with pytest.raises(ValueError, match="depends on x, y, z"):
        f(1.0)


def test_table_interpolates_and_holds_end_values():
    f = fn({"t": [0.0, 1.0, 3.0], "value": [0.0, 2.0, 4.0]})
    assert f(0.5) == pytest.approx(1.0)
    assert f(2.0) == pytest.approx(3.0)
    assert f(3.0) == 4.0
    assert f(10.0) == 4.0  # held after the last time
    assert f(-1.0) == 0.0  # and before the first
    assert f(2.0, np.zeros((3, 2))).tolist() == [3.0, 3.0]


def test_parse_scalar_function_refusals():
    with pytest.raises(ValueError, match="unknown name 'x' \\(allowed: t, pi, e\\)"):
        fn("x*t", allow_space=False)
    with pytest.raises(ValueError, match="boolean"):
        fn(True)
    with pytest.raises(ValueError, match="equal, non-zero length"):
        fn({"t": [0.0, 1.0], "value": [1.0]})
    with pytest.raises(ValueError, match="uses Attribute"):
        fn("t.real")


# ------------------------------------------------------------------------------ Scene.replace
def test_replace_changes_value_and_keeps_original(unshifted):
    s = scene_from_text(BASE, source="bar.toml")
    s2 = s.replace(**{"material.E": 70, "time.dt": 0.5, "geometry.divisions": [4, 2, 2]})
    assert s2.material.E == 70.0 and s2.time.dt == 0.5 and s2.geometry.divisions == (4, 2, 2)
    assert s.material.E == 100.0 and s.time.dt == 0.25 and s.geometry.divisions == (10, 1, 1)
    assert s2.source == "bar.toml"
    assert s2.replace(**{"material.E": 100.0, "time.dt": 0.25, "geometry.divisions": [10, 1, 1]}) == s


def test_replace_revalidates():
    s = scene_from_text(BASE, source="bad.toml")
    with pytest.raises(SceneError, match=pattern("material.nu", r"must lie in \(-1, 0\.5\).*got 0\.5")) as info:
        s.replace(**{"material.nu": 0.5})
    assert info.value.line is None  # a replaced scene has no text to locate the key in
    with pytest.raises(SceneError, match=pattern("formulation.type", "expected one of")):
        s.replace(**{"formulation.type": "p"})
    with pytest.raises(SceneError, match=pattern("remesh.interval", "unknown key")):
        s.replace(**{"remesh.interval": 1})
