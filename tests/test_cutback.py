"""Step control: a too-large step is cut back and recovers; an impossible one stops cleanly."""

import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from scenes import BLOCK, cube, scene, toml, uniaxial

import pfemx
from pfemx.io import read_history
from pfemx.materials.hyperelastic import uniaxial_stress_neo_hookean
from pfemx.scene.schema import TimeStepping
from pfemx.solver import StepControl, StepFailure


def test_cutback_recovers_and_lands_on_the_exact_state(tmp_path):
    # compressing to 15 % in one step needs ~20 Newton iterations: with max_it = 8 the full step
    # fails, is cut back, and the smaller steps succeed
    d = uniaxial("u-p", 0.15, dt=1.0, max_cutbacks=4)
    d["solver"] = {"rtol": 1e-12, "max_it": 8}
    r = pfemx.run(scene(d), tmp_path, progress=False)
    assert r.completed and r.summary["cutbacks"] >= 1
    mu, kappa = 1000 / 2.6, 1000 / (3 * 0.4)
    lt, sigma = uniaxial_stress_neo_hookean(0.15, mu, kappa)
    assert r.history["R_x1_x"][-1] == pytest.approx(sigma * lt**2, rel=1e-8)


def test_impossible_step_stops_cleanly_with_readable_files(tmp_path):
    # a displacement of -150 % of the length inverts the body: no step size can succeed
    s = scene(uniaxial("u-p", -0.5, dt=1.0, max_cutbacks=3))
    s = s.replace(**{"output.fields": True})
    r = pfemx.run(s, tmp_path, progress=False)
    assert r.summary["status"] == "failed"
    assert "no cutback left" in r.summary["message"]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "failed" and summary["steps"] == r.summary["steps"]
    h = read_history(tmp_path / "history.csv")
    assert len(h["time"]) == r.summary["steps"] >= 1
    assert np.all(np.diff(h["time"]) > 0) and h["time"][-1] < 1.0
    # every field snapshot listed in the series exists and holds finite data only
    files = [d.get("file") for d in ET.parse(tmp_path / "fields.pvd").getroot().iter("DataSet")]
    assert len(files) == r.summary["steps"] + 1  # initial state + each converged step
    import meshio

    for f in files:
        piece = (tmp_path / f).with_name((tmp_path / f).stem + "_r0.vtu")
        mesh = meshio.read(piece)
        assert np.all(np.isfinite(mesh.point_data["u"]))
        assert np.all(np.isfinite(mesh.cell_data["sigma"][0]))


def test_cli_exit_code_for_a_failed_run(tmp_path):
    from pfemx.cli import main

    # one box of the softer material, clamped at x = 0 and pressed through itself at x = 1
    d = cube(material={"law": "neo_hookean", "E": 100.0, "nu": 0.3}, formulation={"type": "u"},
             regions={r: BLOCK["regions"][r] for r in ("x0", "x1")},
             bc=[{"region": "x0", "type": "displacement", "ux": 0, "uy": 0, "uz": 0},
                 {"region": "x1", "type": "displacement", "ux": "-2.0*t"}],
             time={"end": 1.0, "dt": 1.0, "max_cutbacks": 2})
    path = tmp_path / "bad_step.toml"
    path.write_text(toml(d))
    assert main(["run", str(path), "--out", str(tmp_path / "o"), "--quiet"]) == 3


@pytest.mark.unit
def test_step_control_policy():
    ts = TimeStepping(end=1.0, dt=0.4, dt_min=0.01, dt_max=0.5, max_cutbacks=2, growth=2.0)
    c = StepControl(ts)
    assert c.propose() == pytest.approx(0.4)
    c.reject(0.4, "test")
    assert c.propose() == pytest.approx(0.2)
    c.accept(0.2, newton_iterations=3)  # easy: grows back, capped by dt_max
    assert c.t == pytest.approx(0.2) and c.dt == pytest.approx(0.4)
    c.accept(0.4, newton_iterations=9)  # hard: no growth
    assert c.dt == pytest.approx(0.4)
    assert c.propose() == pytest.approx(0.4)  # 0.6 → 1.0 lands exactly on end
    c.reject(0.4, "x")
    c.reject(0.2, "x")
    with pytest.raises(StepFailure, match="max_cutbacks"):
        c.reject(0.1, "x")
