"""Parameter studies (pfemx/study.py): sweep expansion and validation, quantity kinds on
synthetic histories, the Pareto front, caching, and one tiny real study of Cook's membrane.

Everything but the last test is pure Python (no DOLFINx): runs are faked by a runner that
writes ``summary.json`` and ``history.csv`` the way a run does.
"""

from __future__ import annotations

import csv
import json
import sys
import threading
import tomllib
from pathlib import Path

import numpy as np
import pytest
from scenes import BLOCK, scene, uniaxial

import pfemx
from pfemx.cli import main
from pfemx.scene import SceneError, load_scene, scene_from_dict, scene_from_text
from pfemx.study import (
    KINDS,
    check_vary,
    expand_sweep,
    pareto_front,
    parse_quantity,
    parse_study_table,
    parse_vary_option,
    resolve_runs,
    scene_hash,
    split_values,
    to_toml,
)

ROOT = Path(__file__).resolve().parents[1]
COOK = ROOT / "demos" / "cook_membrane" / "cook.toml"
TAYLOR = ROOT / "demos" / "taylor" / "taylor.toml"
CUT = ROOT / "demos" / "cutting_ti6al4v" / "cut2d.toml"


# ---------------------------------------------------------------------------- sweep and --vary
@pytest.mark.unit
def test_vary_option_reads_toml_values_split_at_top_level_commas():
    assert parse_vary_option("geometry.divisions=[16,16,1],[32,32,1]") == (
        "geometry.divisions", [[16, 16, 1], [32, 32, 1]])
    assert parse_vary_option("formulation=u-p,u-phi") == ("formulation.type", ["u-p", "u-phi"])  # alias
    assert parse_vary_option("mesh.divisions=[2,2,1]") == ("geometry.divisions", [[2, 2, 1]])
    assert parse_vary_option("time.dt=0.5,0.25,1e-3") == ("time.dt", [0.5, 0.25, 1e-3])
    assert split_values('"a,b",{x = [1, 2]},3') == ['"a,b"', "{x = [1, 2]}", "3"]
    assert parse_vary_option('bc.2.value="1,2",x')[1] == ["1,2", "x"]
    with pytest.raises(SceneError, match="--vary"):
        parse_vary_option("time.dt")
    with pytest.raises(SceneError, match="'--vary time.dt'.*empty value"):
        parse_vary_option("time.dt=0.5,,0.25")


@pytest.mark.unit
def test_full_factorial_in_key_order():
    runs = expand_sweep({"a": [1, 2, 3], "b": ["x", "y"]})
    assert len(runs) == 6
    assert runs[:3] == [{"a": 1, "b": "x"}, {"a": 1, "b": "y"}, {"a": 2, "b": "x"}]  # last key fastest
    assert expand_sweep({}) == [{}]


@pytest.mark.unit
def test_linked_keys_take_their_values_together():
    runs = expand_sweep({"a": [1, 2, 3], "b": ["x", "y"], "c": [10, 20, 30]}, link=(("a", "c"),))
    assert len(runs) == 6  # 3 linked levels × 2, not 3 × 2 × 3
    assert runs[:3] == [{"a": 1, "b": "x", "c": 10}, {"a": 1, "b": "y", "c": 10}, {"a": 2, "b": "x", "c": 20}]
    assert list(runs[0]) == ["a", "b", "c"]  # columns keep the order the keys were given
    # a linked key may repeat a value (its group's tuples must differ): the mesh changes, the step not
    spec = parse_study_table({"vary": {"geometry.divisions": [[2, 2, 1], [4, 4, 1], [8, 8, 1]],
                                       "time.dt": [0.5, 0.25, 0.25], "formulation": ["u", "u-p"]},
                              "link": ["mesh.divisions", "time.dt"]})
    assert spec.link == (("geometry.divisions", "time.dt"),)
    assert len(expand_sweep(spec.vary, spec.link)) == 6
    base = {"geometry.divisions": [[2, 2, 1], [4, 4, 1]], "time.dt": [0.5, 0.25], "time.dt_max": [0.5, 0.25]}
    for vary, link, what in [
            (base, ["time.dt", "material.E"], "'material.E' is linked but not varied"),
            ({**base, "time.dt": [0.5, 0.25, 0.1]}, ["time.dt", "time.dt_max"], "as many values"),
            (base, [["time.dt", "time.dt_max"], ["time.dt", "geometry.divisions"]], "'time.dt' is linked twice"),
            ({**base, "time.dt": [0.5, 0.5], "time.dt_max": [0.5, 0.5]}, ["time.dt", "time.dt_max"], "alike"),
            (base, ["time.dt"], "two or more varied keys"),
            (base, "time.dt", "two or more varied keys")]:
        with pytest.raises(SceneError) as e:
            parse_study_table({"vary": vary, "link": link})
        assert e.value.key == "study.link" and what in str(e.value), (link, str(e.value))
    with pytest.raises(SceneError, match="'study.vary.time.dt'.*appears twice"):  # unlinked: still refused
        parse_study_table({"vary": {"time.dt": [0.5, 0.5], "time.dt_max": [0.5, 0.25]}})


@pytest.mark.unit
def test_linked_values_are_validated_together(unshifted):
    """dt ≤ dt_max: dt = 0.8 is valid only with its linked dt_max = 1.0, so each linked tuple is
    tried as a whole; a bad tuple names the keys and their values."""
    base = scene({**uniaxial("u-p"), "time": {"end": 1.0, "dt": 0.5, "dt_max": 0.5}})
    vary = {"time.dt": (0.8, 0.25), "time.dt_max": (1.0, 0.25), "formulation.type": ("u-p", "u-phi")}
    runs = resolve_runs(base, vary, link=(("time.dt", "time.dt_max"),))
    assert [(r.scene.time.dt, r.scene.time.dt_max, r.scene.formulation.type) for r in runs] == [
        (0.8, 1.0, "u-p"), (0.8, 1.0, "u-phi"), (0.25, 0.25, "u-p"), (0.25, 0.25, "u-phi")]
    with pytest.raises(SceneError) as e:
        resolve_runs(base, {"time.dt": (0.8,), "time.dt_max": (0.5,)}, link=(("time.dt", "time.dt_max"),))
    assert e.value.key == "study.vary" and "'time.dt': 0.8" in str(e.value) and "'time.dt_max': 0.5" in str(e.value)


@pytest.mark.unit
def test_vary_table_is_flattened_and_checked():
    assert check_vary({"geometry": {"divisions": [[2, 2, 2]]}, "formulation": ["u"]}) == {
        "geometry.divisions": ([2, 2, 2],), "formulation.type": ("u",)}
    for bad, key, what in [({"time.dt": 0.5}, "study.vary.time.dt", "non-empty list"),
                           ({"time.dt": []}, "study.vary.time.dt", "non-empty list"),
                           ({"time.dt": [0.5, 0.5]}, "study.vary.time.dt", "appears twice"),
                           ({"study.lines": [["a"]]}, "study.vary.study.lines", "its own"),
                           ({"formulation": ["u"], "formulation.type": ["u-p"]}, "study.vary.formulation.type",
                            "varied twice")]:
        with pytest.raises(SceneError) as e:
            check_vary(bad)
        assert e.value.key == key and what in str(e.value)


@pytest.mark.unit
def test_resolved_runs_name_the_bad_key_and_value(unshifted):
    base = scene(uniaxial("u-p"))
    runs = resolve_runs(base, {"formulation.type": ("u", "u-phi"), "time.dt": (0.5, 0.25)})
    assert [(r.scene.formulation.type, r.scene.time.dt) for r in runs] == [
        ("u", 0.5), ("u", 0.25), ("u-phi", 0.5), ("u-phi", 0.25)]
    assert len({r.hash for r in runs}) == 4
    with pytest.raises(SceneError) as e:  # an unknown key
        resolve_runs(base, {"material.EE": (70.0,)})
    assert e.value.key == "study.vary.material.EE" and "scene key 'material.EE': unknown key" in str(e.value)
    with pytest.raises(SceneError) as e:  # a bad value, named even next to a good key
        resolve_runs(base, {"time.dt": (0.5,), "material.nu": (0.3, 0.7)}, {"material.nu": "--vary material.nu"})
    assert e.value.key == "--vary material.nu" and "0.7" in str(e.value) and "'material.nu'" in str(e.value)
    with pytest.raises(SceneError, match="'material.E' holds a value, not a table"):
        resolve_runs(base, {"material.E.x": (1.0,)})


def test_study_table_in_a_scene_is_validated_with_line_numbers_and_ignored_by_the_solver():
    text = COOK.read_text()
    s = scene_from_text(text, source="cook.toml")
    assert s.study.vary["formulation.type"] == ("u", "u-p", "u-phi")
    assert s.study.quantities[0].reference == 8.0 and s.study.lines == ("formulation.type",)
    assert s.effects == ("mechanics", "surface_loads")  # no physics from [study]
    assert all("study" not in r.scene.raw for r in resolve_runs(s, s.study.vary))
    assert scene_hash(s.raw) == scene_hash({k: v for k, v in s.raw.items() if k != "study"})
    bad = text.replace('kind = "history_final"', 'kind = "history_last"')
    with pytest.raises(SceneError) as e:
        scene_from_text(bad, source="cook.toml")
    line = next(i + 1 for i, ln in enumerate(bad.splitlines()) if "history_last" in ln)
    assert e.value.key == "study.quantity[0].kind" and e.value.line == line
    assert "history_mean" in str(e.value)
    with pytest.raises(SceneError, match="'study.vari': unknown key"):
        scene_from_text(text.replace("[study.vary]", "[study.vari]"))


def test_cut_study_links_the_step_to_the_element_size():
    """demos/cutting_ti6al4v/cut2d.toml declares 2 formulations × 4 linked levels: each run's
    travel per step (Δt × 200 m/min) equals its Newton step bound, 0.1 h, with h from its divisions."""
    s = load_scene(CUT)
    runs = resolve_runs(s, s.study.vary, link=s.study.link)
    assert len(runs) == 8 and s.study.link == (("geometry.divisions", "time.dt", "time.dt_max", "solver.max_step"),)
    v = 3333.333  # mm/s, the tool's speed
    for r in runs:
        t, sol, g = r.scene.time, r.scene.solver, r.scene.geometry
        h = (g.upper[0] - g.lower[0]) / g.divisions[0]
        assert t.dt == t.dt_max and t.dt * v == pytest.approx(sol.max_step, rel=1e-6)
        assert sol.max_step == pytest.approx(0.1 * h, rel=0.02)
    assert {q.name: q.params["scale"] for q in s.study.quantities} == {"Fc": 20.0, "Ff": 20.0}  # 1/W, W = 0.05 mm


def test_plane_cut_study_links_the_size_field_to_the_element_size():
    """demos/cutting_ti6al4v/cut_plane.toml declares 4 linked levels: each run's travel per step
    equals its Newton step bound, 0.1 h, and its size field is h/4 at the edge (within h/10 of
    it), h in the shear zones and 1.5 h far from them (the bulk keeps the initial mesh), the zone's
    plastic work per step in proportion to the step, with h from its divisions (the rule
    bench/cut_convergence.py rebuilds the scene by)."""
    s = load_scene(CUT.with_name("cut_plane.toml"))
    runs = resolve_runs(s, s.study.vary, link=s.study.link)
    assert len(runs) == 4
    v = 3333.333  # mm/s, the tool's speed
    for r in runs:
        t, sol, g, rm = r.scene.time, r.scene.solver, r.scene.geometry, r.scene.remesh
        h = (g.upper[0] - g.lower[0]) / g.divisions[0]
        assert t.dt == t.dt_max and t.dt * v == pytest.approx(sol.max_step, rel=2e-3)
        assert sol.max_step == pytest.approx(0.1 * h, rel=0.02)
        assert rm.size_zone == pytest.approx(h, rel=0.02)
        assert rm.size_edge == pytest.approx(0.25 * rm.size_zone, rel=1e-9)
        assert rm.size_far == pytest.approx(1.5 * rm.size_zone, rel=1e-4)
        assert rm.size_band == pytest.approx(0.1 * rm.size_zone, rel=1e-3)
        assert rm.size_work == pytest.approx(15.0 * t.dt / 1.5e-6, rel=1e-3)  # MPa per step
    assert {q.name for q in s.study.quantities} == {"Fc", "Ff"}


@pytest.mark.unit
@pytest.mark.parametrize("edit, key, what", [
    ({"reference": 0.0}, "reference", "non-zero"),
    ({"reference": "8"}, "reference", "non-zero"),
    ({"source": ""}, "source", "citing"),
    ({"kind": "history_at"}, "t", "required"),
    ({"kind": "history_at", "t": "end"}, "t", "finite number"),
    ({"kind": "history_mean", "t0": 0.0}, "t1", "required"),
    ({"column": 3}, "column", "column name"),
    ({"offset": 1.0}, "offset", "not a key"),
    ({"name": "wall_time"}, "name", "column of the study table"),
    ({"name": "tip uy"}, "name", "letters"),
])
def test_bad_quantities_name_their_key(edit, key, what):
    q = {"name": "tip", "kind": "history_final", "column": "tip_uy", "reference": 8.0, "source": "ref"}
    with pytest.raises(SceneError) as e:
        parse_quantity({**q, **edit}, "study.quantity[0]")
    assert e.value.key == f"study.quantity[0].{key}" and what in str(e.value)
    with pytest.raises(SceneError, match="used by another"):
        parse_study_table({"quantity": [q, q]})


# ---------------------------------------------------------------------------- quantity kinds
def _history():
    t = np.array([0.1, 0.2, 0.45, 0.5, 0.6, 0.9, 1.0])  # non-uniform steps
    return {"time": t, "sq": t ** 2, "lin": 3.0 * t + 1.0, "travel": 2.0 * t, "dip": np.cos(2 * np.pi * t)}


@pytest.mark.unit
def test_quantity_kinds_on_a_synthetic_history():
    h = _history()
    q = lambda kind, **p: KINDS[kind](h, **p)
    assert q("history_final", column="sq") == 1.0 and q("history_final", column="sq", add=3.2) == 4.2
    assert q("history_max", column="dip") == 1.0 and q("history_min", column="dip") == pytest.approx(-1.0)
    assert q("history_max", column="lin", add=-1.0) == pytest.approx(3.0)  # max(3t + 1) − 1
    assert q("history_at", column="sq", t=0.55) == pytest.approx((0.25 + 0.36) / 2)  # linear between rows
    assert q("history_at", column="sq", t=0.45) == pytest.approx(0.2025)
    # the trapezoidal mean is exact for a linear column: mean of 3t + 1 on [0.15, 0.8] is 3 * 0.475 + 1
    assert q("history_mean", column="lin", t0=0.15, t1=0.8) == pytest.approx(2.425, rel=1e-14)
    # over another column: travel = 2t in [0.3, 1.6] is t in [0.15, 0.8]
    assert q("history_mean", column="lin", t0=0.3, t1=1.6, over="travel") == pytest.approx(2.425, rel=1e-14)
    assert q("history_mean", column="lin", t0=0.15, t1=0.8, scale=20.0) == pytest.approx(48.5, rel=1e-14)
    # piecewise-linear t² between rows: ∫ over [0.2, 0.5] by hand
    hand = (0.25 * (0.04 + 0.2025) + 0.05 * (0.2025 + 0.25)) / 2 / 0.3
    assert q("history_mean", column="sq", t0=0.2, t1=0.5) == pytest.approx(hand, rel=1e-14)


@pytest.mark.unit
def test_quantity_kinds_refuse_what_the_history_cannot_answer():
    h = _history()
    with pytest.raises(ValueError, match="no history column 'Fc_tool'.*'dip'"):
        KINDS["history_final"](h, column="Fc_tool")
    with pytest.raises(ValueError, match="outside the rows"):
        KINDS["history_at"](h, column="sq", t=0.05)
    with pytest.raises(ValueError, match="t1 > t0"):
        KINDS["history_mean"](h, column="sq", t0=0.5, t1=0.5)
    with pytest.raises(ValueError, match="increase strictly"):
        KINDS["history_at"](h, column="sq", t=0.5, over="dip")
    q = parse_quantity({"name": "F", "kind": "history_final", "column": "Fc_tool", "reference": 1.0,
                        "source": "s"}, "study.quantity[2]")
    with pytest.raises(SceneError) as e:
        q.value(h)
    assert e.value.key == "study.quantity[2]" and "Fc_tool" in str(e.value)
    assert q.error(1.5) == 0.5 and np.isnan(q.value({}))


# ---------------------------------------------------------------------------- Pareto front
@pytest.mark.unit
def test_pareto_front_on_a_hand_checked_set():
    cost = [1.0, 2.0, 3.0, 4.0, 5.0, 0.5, 2.0]
    err = [0.5, 0.3, 0.4, 0.1, 0.1, np.nan, 0.3]
    # 2 is dominated by 1 (cheaper and better), 4 by 3 (same error, dearer); 5 has no error;
    # 1 and 6 are equal, so neither dominates the other
    assert pareto_front(cost, err).tolist() == [True, True, False, True, False, False, True]
    # three objectives: a point better in one error only stays on the front
    assert pareto_front([1, 1, 2], [0.2, 0.1, 0.1], [0.1, 0.3, 0.05]).tolist() == [True, True, True]
    assert pareto_front([1, 1, 2], [0.2, 0.1, 0.3], [0.1, 0.1, 0.2]).tolist() == [False, True, False]


# ---------------------------------------------------------------------------- hashing, TOML
@pytest.mark.unit
def test_scene_hash_and_toml_round_trip():
    raw = tomllib.loads(COOK.read_text())
    assert scene_hash(raw) == scene_hash(dict(reversed(list(raw.items()))))
    other = json.loads(json.dumps(raw))
    other["material"]["nu"] = 0.3
    assert scene_hash(other) != scene_hash(raw)
    for d in (raw, tomllib.loads(TAYLOR.read_text()), uniaxial("u-phi"),
              {"a": {"b c": [{"x": 1, "y": {"z": [1.5, "q\"\\"]}}, {"x": 2}]}, "e": [], "f": {"g": {}}}):
        assert tomllib.loads(to_toml(d)) == d


# ---------------------------------------------------------------------------- caching (fake runs)
class FakeRunner:
    """Writes what a run writes, tip_uy = 8 (1 − 2/n); counts the runs it executes."""

    def __init__(self):
        self.calls, self.lock = [], threading.Lock()

    def __call__(self, run_dir: Path, s) -> int:
        with self.lock:
            self.calls.append(run_dir.name)
        n = s.geometry.divisions[0]
        tip = 8.0 * (1 - 2.0 / n)
        cost = {"u": 1.0, "u-p": 1.5, "u-phi": 1.6}[s.formulation.type] * n ** 2 * 1e-3
        (run_dir / "history.csv").write_text(f"step,time,tip_uy\n1,0.5,{tip / 2!r}\n2,1.0,{tip!r}\n")
        (run_dir / "summary.json").write_text(json.dumps({
            "status": "completed", "dofs": 3 * n * n, "cells": 6 * n * n, "particles": n * n, "steps": 2,
            "newton_iterations": 2, "cutbacks": 0, "wall_time": cost + 0.1,
            "wall_time_phases": {"assembly": cost / 2, "solve": cost / 2}}))
        return 0


def test_a_second_study_executes_nothing(tmp_path):
    base = load_scene(COOK)
    vary = {"geometry.divisions": [[4, 4, 1], [8, 8, 1], [16, 16, 1]], "formulation": ["u", "u-p"]}
    fake = FakeRunner()
    t1 = pfemx.study(base, vary, tmp_path, runner=fake, progress=False, jobs=2)
    assert len(fake.calls) == 6 and t1.executed == 6 and not any(t1["cached"])
    assert t1.columns[:3] == ["run", "geometry.divisions", "formulation.type"]
    # error (1) of tip = 8 (1 - 2/n) against 8 is 2/n
    assert np.allclose(t1["tip_uy_error"], [0.5, 0.5, 0.25, 0.25, 0.125, 0.125], rtol=1e-14)
    assert t1["t_assembly"] == pytest.approx(t1["t_solve"]) and np.allclose(t1["t_other"], 0.1)
    # the cheaper u run dominates u-p at equal error in this fake: the front is the u line
    assert t1["pareto"].tolist() == [True, False, True, False, True, False]
    t2 = pfemx.study(base, vary, tmp_path, runner=fake, progress=False)
    assert len(fake.calls) == 6 and t2.executed == 0 and all(t2["cached"])
    assert t2.rows == [{**r, "cached": True} for r in t1.rows]
    with open(t2.csv, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["pareto"] for r in rows] == ["True", "False"] * 3 and rows[4]["geometry.divisions"] == "[16, 16, 1]"
    assert t2.png.is_file() and t2.png.stat().st_size > 1000
    # a key added to the sweep makes new scenes; a shared point is still reused
    t3 = pfemx.study(base, {**vary, "material.E": [240.565, 100.0]}, tmp_path, runner=fake, progress=False)
    assert t3.executed == 6 and len(fake.calls) == 12
    pfemx.study(base, vary, tmp_path, runner=fake, progress=False, cache=False)
    assert len(fake.calls) == 18
    # a run that left no summary (a crash) is re-run next time
    (tmp_path / "runs" / t1.rows[0]["run"] / "summary.json").unlink()
    t4 = pfemx.study(base, vary, tmp_path, runner=fake, progress=False)
    assert t4.executed == 1 and fake.calls[-1] == t1.rows[0]["run"]


def test_cli_bad_vary_exits_2_naming_the_key(tmp_path, capsys):
    assert main(["study", str(COOK), "--out", str(tmp_path), "--vary", "material.nu=0.3,0.5"]) == 2
    err = capsys.readouterr().err
    assert "--vary material.nu" in err and "Poisson" in err
    assert not (tmp_path / "runs").exists()
    d = {**BLOCK, "study": {"lines": "material.E", "vary": {"time.dt": [0.5]}}}
    with pytest.raises(SceneError, match="'study.lines'.*not a key of"):
        scene_from_dict(d)
    with pytest.raises(SceneError, match="'lines'.*not a varied key"):
        pfemx.study(scene(BLOCK), {"time.dt": [0.5]}, tmp_path, lines="material.E", runner=FakeRunner(),
                    progress=False)
    assert main(["study", str(COOK), "--out", str(tmp_path), "--vary", "material.nu=0.3,0.4",
                 "--link", "material.nu,material.E"]) == 2
    assert "'link'" in capsys.readouterr().err and not (tmp_path / "runs").exists()


def test_cli_link_runs_the_zipped_sweep(tmp_path, capsys, monkeypatch):
    fake = FakeRunner()
    monkeypatch.setattr(sys.modules["pfemx.study"], "subprocess_runner", lambda d, s, jobs=1: fake(d, s))
    assert main(["study", str(COOK), "--out", str(tmp_path), "--quiet", "--vary", "mesh.divisions=[4,4,1],[8,8,1]",
                 "--vary", "time.dt=0.5,0.25", "--vary", "formulation=u-p,u-phi", "--link",
                 "mesh.divisions,time.dt"]) == 0
    assert len(fake.calls) == 4
    with open(tmp_path / "study.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["geometry.divisions"], r["time.dt"]) for r in rows] == (
        [("[4, 4, 1]", "0.5")] * 2 + [("[8, 8, 1]", "0.25")] * 2)
    assert json.loads((tmp_path / "study.json").read_text())["link"] == [["geometry.divisions", "time.dt"]]


# ---------------------------------------------------------------------------- one real study
def test_tiny_cook_study_error_decreases_with_refinement(tmp_path, capsys):
    out = tmp_path / "study"
    args = ["study", str(COOK), "--out", str(out), "--vary", "geometry.divisions=[2,2,1],[4,4,1]",
            "--vary", "formulation=u-p", "--set", "output.fields=false", "--quiet"]
    assert main(args) == 0
    assert "pfemx study:" in capsys.readouterr().out
    table = pfemx.study(load_scene(COOK).replace(**{"output.fields": False}),
                        {"geometry.divisions": [[2, 2, 1], [4, 4, 1]], "formulation.type": ["u-p"]}, out,
                        progress=False)
    assert table.executed == 0  # the CLI's runs are the API's
    assert table["status"].tolist() == ["completed", "completed"]
    e = table["tip_uy_error"]
    assert e[1] < 0.8 * e[0]  # a coarse locking-free mesh converges towards 8.0 mm
    for r in table.rows:  # the quantity is the run's own last tip_uy, and the sizes its summary's
        run_dir = out / "runs" / r["run"]
        h = np.genfromtxt(run_dir / "history.csv", delimiter=",", names=True)
        summary = json.loads((run_dir / "summary.json").read_text())
        assert r["tip_uy"] == h["tip_uy"][-1] and r["dofs"] == summary["dofs"]
        assert r["tip_uy_error"] == pytest.approx(abs(r["tip_uy"] - 8.0) / 8.0, rel=1e-14)
    assert table["dofs"].tolist() == [72, 200]  # P1-P1 on (n+1)^2 x 2 nodes: 4 fields each
