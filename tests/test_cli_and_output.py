"""The command line, the output files and the solver options a scene passes to PETSc."""

import json
import subprocess
import sysconfig
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from scenes import scene, uniaxial

import pfemx
from pfemx.benchmarks import cook_scene
from pfemx.cli import main
from pfemx.io import read_history

ROOT = Path(__file__).resolve().parents[1]
COOK = ROOT / "demos" / "cook_membrane" / "cook.toml"


def test_run_writes_history_summary_fields_and_plot(tmp_path, capsys):
    out = tmp_path / "cook"
    assert main(["run", str(COOK), "--out", str(out), "--set", "geometry.divisions=[8,8,1]"]) == 0
    log = capsys.readouterr()
    text = log.out + log.err
    assert "step    4  t = 1" in text and "newton" in text and "pfemx: done, 4 steps" in text
    h = read_history(out / "history.csv")
    assert np.allclose(h["time"], [0.25, 0.5, 0.75, 1.0])
    assert np.allclose(h["R_clamp_y"], -100.0 * h["time"], rtol=1e-7)  # reaction follows the load
    # linear problem: the tip displacement is proportional to the load
    assert np.allclose(h["tip_uy"] / h["time"], h["tip_uy"][-1], rtol=1e-9)
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "completed" and s["fields"] == ["u", "p"] and s["steps"] == 4
    for phase in ("assembly", "solve", "constitutive", "output"):
        assert f"t_{phase}" in h and s["wall_time_phases"][phase] >= 0
    steps = list(ET.parse(out / "fields.pvd").getroot().iter("DataSet"))
    # to round-off: the step times are sums of Δt (pytest --dt-ulps shifts it); the last lands on end
    assert [float(d.get("timestep")) for d in steps] == pytest.approx([0.0, 0.25, 0.5, 0.75, 1.0], rel=1e-12, abs=0)
    assert all((out / d.get("file")).exists() for d in steps)
    png = tmp_path / "tip.png"
    assert main(["plot", str(out / "history.csv"), "--x", "time", "--y", "tip_uy", "--out", str(png)]) == 0
    assert png.stat().st_size > 5000


def test_check_and_bad_scene_exit_code(tmp_path, capsys):
    assert main(["check", str(COOK)]) == 0
    assert "valid" in capsys.readouterr().out
    bad = tmp_path / "bad.toml"
    bad.write_text(COOK.read_text().replace("nu = 0.4999", "nu = 0.5"))
    assert main(["run", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "scene key 'material.nu'" in err and "bad.toml, line" in err
    assert not (tmp_path / "o").exists()  # stopped before any computation


def test_console_script_is_installed(tmp_path):
    # pip puts scripts in the scheme's scripts dir: the venv's bin/, /usr/local/bin for Debian's Python
    exe = Path(sysconfig.get_path("scripts")) / "pfemx"
    p = subprocess.run([str(exe), "check", str(COOK)], capture_output=True, text=True, check=False)
    assert p.returncode == 0, p.stderr


def test_plot_names_unknown_columns(tmp_path):
    r = pfemx.run(scene(uniaxial("u", 1.1, dt=1.0)), tmp_path, progress=False)
    assert r.completed
    with pytest.raises(KeyError, match="columns"):
        pfemx.plot_history(tmp_path / "history.csv", "time", "nope", tmp_path / "x.png")


def test_iterative_solver_options_give_the_direct_answer():
    direct = pfemx.run(cook_scene(16, "u", E=70.0, nu=1 / 3), progress=False).history["tip_uy"][-1]
    s = cook_scene(16, "u", E=70.0, nu=1 / 3).replace(**{"solver.linear": "gamg", "solver.petsc": {"ksp_rtol": 1e-12}})
    gamg = pfemx.run(s, progress=False)
    assert gamg.completed and gamg.rows[-1]["newton_iterations"] == 1
    assert gamg.history["tip_uy"][-1] == pytest.approx(direct, rel=1e-8)
    raw = s.replace(**{"solver.linear": "custom", "solver.petsc": {"ksp_type": "cg", "pc_type": "jacobi",
                                                                   "ksp_rtol": 1e-12, "ksp_max_it": 20000}})
    assert pfemx.run(raw, progress=False).history["tip_uy"][-1] == pytest.approx(direct, rel=1e-7)


@pytest.mark.unit
def test_replace_reaches_array_entries():
    s = scene(uniaxial("u", 2.0))
    s2 = s.replace(**{"bc.3.ux": "0.5*t"})
    assert s2.bcs[3].components[0](1.0) == 0.5
    with pytest.raises(pfemx.SceneError, match="bc.9.ux"):
        s.replace(**{"bc.9.ux": 1.0})
