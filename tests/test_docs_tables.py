"""docs/scenes.md's key tables agree with what the schema reads: the keys of each table are the
keys the section accepts (from the schema's own "unknown key; expected one of [...]"), a default
written as a TOML literal is the value a scene without the key gets, "none" is None (or nothing),
"**required**" is refused when missing; the hardening tables also agree on units and rules with
the registry (pfemx.materials.hardening.LAWS). The schema imports no module above pfemx.scene."""

import ast
import re
import tomllib
from pathlib import Path

import pytest
from scenes import scene, uniaxial

from pfemx.materials.hardening import LAWS
from pfemx.scene import SceneError

ROOT = Path(__file__).resolve().parents[1]
#: the laws of pfemx/materials/hardening.py (a registered function's kernel is built by a closure, not a class)
BUILT_IN = tuple(name for name, law in LAWS.items() if isinstance(law.build, type))


def _sections() -> dict[str, list[str]]:
    """``### name`` → its lines, up to the next ``###`` or ``##`` heading."""
    out, cur = {}, None
    for line in (ROOT / "docs" / "scenes.md").read_text().splitlines():
        if line.startswith("### "):
            cur = out.setdefault(line[4:].strip(), [])
        elif line.startswith("## "):
            cur = None
        elif cur is not None:
            cur.append(line)
    return out


def _tables(lines: list[str]) -> list[tuple[str | None, list[dict[str, str]]]]:
    """The tables of a section as rows (header → cell), each with the bold line before it."""
    tables, rows, header, caption = [], None, None, None
    for line in [*lines, ""]:
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if rows is None:
                rows, header = [], cells
                tables.append((caption, rows))
            elif not set(line) <= set("|-: "):
                rows.append(dict(zip(header, cells, strict=False)))  # a short row leaves cells empty
        else:
            rows = None
            if line.startswith("**"):
                caption = line
    return tables


def _key(row: dict) -> str:
    (name,) = re.findall(r"`([^`]+)`", row["Key"])
    return name


def _literal(cell: str):
    """The TOML value a Default cell starts with, or a marker: "required", "none", "described"."""
    if cell.startswith("**required**"):
        return "required"
    if cell.startswith("none"):
        return "none"
    m = re.match(r"`([^`]+)`", cell)
    if m:
        try:
            return tomllib.loads(f"v = {m.group(1)}")["v"]
        except tomllib.TOMLDecodeError:
            pass
    return "described"


def _plain(v):
    """Tuples as lists, so a TOML literal compares with what the schema stores."""
    if isinstance(v, tuple):
        return [_plain(a) for a in v]
    return v


def _refused(d: dict) -> SceneError:
    with pytest.raises(SceneError) as e:
        scene(d)
    return e.value


def _accepted(d: dict, table: dict, key: str) -> set[str]:
    """The keys the schema accepts in ``table`` (a part of ``d``), from its message for an unknown one."""
    table["zz_not_a_key"] = 1.0
    err = _refused(d)
    del table["zz_not_a_key"]
    assert err.key == f"{key}.zz_not_a_key", str(err)
    return set(ast.literal_eval(re.search(r"expected one of (\[.*\])", str(err)).group(1)))


def _base(density: bool = False) -> dict:
    d = uniaxial("u-p")
    if density:  # [thermal] and [dynamics] need it; [material] is read without it
        d["material"]["density"] = 7.85e-9
    return d


TOOL = {"radius": 0.05, "rake_angle": 10.0, "flank_angle": 5.0, "tip": [0.0, 0.0, 0.0],
        "cutting_direction": [1.0, 0.0, 0.0], "feed_direction": [0.0, 1.0, 0.0]}
#: dotted key of a table in a scene → (section of docs/scenes.md, index among its tables with a Default
#: column, the parsed object)
CASES = {
    "material": ("material", 0, lambda s: s.material),
    "formulation": ("formulation", 0, lambda s: s.formulation),
    "time": ("time", 0, lambda s: s.time),
    "solver": ("solver", 0, lambda s: s.solver),
    "output": ("output", 0, lambda s: s.output),
    "dynamics": ("dynamics", 0, lambda s: s.dynamics),
    "remesh": ("remesh", 0, lambda s: s.remesh),
    "thermal": ("thermal", 0, lambda s: s.thermal),
    "contact.wall[0]": ("contact", 0, lambda s: s.walls[0]),
    "contact.tool[0]": ("contact", 1, lambda s: s.tools[0]),
}
ATTRIBUTE = {("thermal", "bc"): "bcs"}


def _scene_with(key: str) -> tuple[dict, dict]:
    """A valid scene dict declaring ``key`` with only its required keys, and that table."""
    d = _base(density=key in ("thermal", "dynamics"))
    if key in ("material", "formulation", "time"):
        return d, d[key]
    if key == "thermal":
        d[key] = {"conductivity": 1.0, "capacity": 4.6e8}
    elif key == "contact.wall[0]":
        d["contact"] = {"wall": [{"point": [0.0, 0.0, -1.0], "normal": [0.0, 0.0, 1.0]}]}
        return d, d["contact"]["wall"][0]
    elif key == "contact.tool[0]":
        d["contact"] = {"tool": [dict(TOOL)]}
        return d, d["contact"]["tool"][0]
    else:
        d[key] = {}
    return d, d[key]


@pytest.mark.parametrize("key", list(CASES))
def test_a_section_table_lists_the_keys_and_defaults_the_schema_reads(key):
    section, index, get = CASES[key]
    rows = [r for _, r in _tables(_sections()[section]) if r and "Default" in r[0]][index]
    d, table = _scene_with(key)
    assert {_key(r) for r in rows} == _accepted(d, table, key), f"docs/scenes.md, [{key}]"
    obj = get(scene(d))
    for row in rows:
        name = _key(row)
        doc = _literal(row["Default"])
        if doc == "required":
            d2, t2 = _scene_with(key)
            t2.pop(name, None)
            err = _refused(d2)
            assert err.key == f"{key}.{name}" and "is required but missing" in str(err), str(err)
            continue
        value = getattr(obj, ATTRIBUTE.get((section, name), name))
        if doc == "none":
            assert value in (None, ()), f"{key}.{name}: documented none, read {value!r}"
        elif doc != "described":
            assert _plain(value) == doc, f"{key}.{name}: documented {doc!r}, read {value!r}"


def test_the_geometry_table_lists_the_keys_the_schema_reads():
    (rows,) = [r for _, r in _tables(_sections()["geometry"])]
    d = _base()
    assert {_key(r) for r in rows} == _accepted(d, d["geometry"], "geometry")
    d["geometry"] = {"type": "cylinder", "radius": 1.0, "length": 2.0, "size": 0.5}
    g = scene(d).geometry
    defaults = {_key(r): _literal(r["Default"]) for r in rows}
    assert (g.axis, g.sector) == (defaults["axis"], defaults["sector"])


def test_the_sections_table_lists_the_sections_the_schema_reads():
    lines = (ROOT / "docs" / "scenes.md").read_text().split("## 1. Structure of a scene")[1].split("\n## ")[0]
    documented = {re.sub(r"[\[\]`]", "", r["Section"]) for r in _tables(lines.splitlines())[0][1]}
    d = _base()
    d["zz_not_a_section"] = {}
    err = _refused(d)
    accepted = set(ast.literal_eval(re.search(r"expected one of (\[.*\])", str(err)).group(1)))
    assert {s for s in documented if "." not in s} == accepted


def test_the_study_table_lists_the_keys_the_study_reads():
    rows = next(r for _, r in _tables(_sections()["study"]) if r and "Default" in r[0])
    d = _base()
    d["study"] = {}
    assert {_key(r) for r in rows} == _accepted(d, d["study"], "study")


def _hardening_tables() -> dict[str, list[dict]]:
    out = {}
    for caption, rows in _tables(_sections()["plasticity"]):
        m = re.match(r'\*\*`hardening = "(\w+)"`\*\*', caption or "")
        if m and rows and "Rule" in rows[0]:
            out[m.group(1)] = rows
    return out


def test_every_built_in_hardening_law_has_its_table():
    (choice,) = [r for _, r in _tables(_sections()["plasticity"]) if r and _key(r[0]) == "hardening"]
    assert tuple(re.findall(r'"(\w+)"', choice[0]["Allowed values"])) == BUILT_IN
    assert tuple(_hardening_tables()) == BUILT_IN
    assert BUILT_IN[:3] == ("linear", "voce", "johnson_cook")


RULE = {"> 0": "> 0", "≥ 0": ">= 0"}


@pytest.mark.parametrize("law", BUILT_IN)
def test_a_hardening_table_agrees_with_the_registry(law):
    rows = _hardening_tables()[law]
    entry = LAWS[law]
    d = _base()
    d["material"] = {"law": "neo_hookean", "E": 206.9e3, "nu": 0.29}
    d["plasticity"] = {"hardening": law} | {k: 1.0 for k in entry.required}
    assert {_key(r) for r in rows} | {"hardening"} == _accepted(d, d["plasticity"], "plasticity")
    read = scene(d).plasticity.params
    params = {p.name: p for p in entry.params}
    for row in rows:
        name, p = _key(row), params[_key(row)]
        doc = _literal(row["Default"])
        if doc == "required":
            assert p.default is None, name
            d2 = {**d, "plasticity": {k: v for k, v in d["plasticity"].items() if k != name}}
            assert _refused(d2).key == f"plasticity.{name}"
        else:
            assert p.default == doc == read[name], f"{law}.{name}: documented {doc!r}, registry {p.default!r}"
        assert row["Unit"].replace("—", "-") == p.unit, f"{law}.{name}"
        rule = next((RULE[r] for r in RULE if row["Rule"].startswith(r)), "any")
        assert rule == p.rule, f"{law}.{name}: documented rule {rule!r}, registry {p.rule!r}"


def test_the_scene_package_imports_nothing_above_it():
    """pfemx.scene reads [study] through its section registry: no import of pfemx.study (or pfemx.simulation)."""
    for path in (ROOT / "pfemx" / "scene").glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level >= 2:
                assert node.module in ("materials.hardening",), f"{path.name} imports ..{node.module}"
