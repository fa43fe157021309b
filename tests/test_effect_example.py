"""docs/effects.md's worked example (a body force effect registered from a module of its own) runs:
a bar hanging from its top face carries its whole weight as the top's reaction."""

import copy
import re
import runpy
from pathlib import Path

import pytest
from scenes import BLOCK

import pfemx
from pfemx.effects import REGISTRY
from pfemx.scene.schema import SECTIONS

DOC = Path(__file__).resolve().parents[1] / "docs" / "effects.md"

def _hanging_bar(**change) -> dict:
    """A 1 × 1 × 10 mm steel bar (quarter: symmetry at x = 0, y = 0) held at its top face z = 10."""
    d = copy.deepcopy(BLOCK)
    d["title"] = "hanging bar"
    d["geometry"].update(upper=[1.0, 1.0, 10.0], divisions=[2, 2, 20])
    d["regions"] = {"top": {"plane": {"axis": "z", "value": 10.0}}, "x0": BLOCK["regions"]["x0"],
                    "y0": BLOCK["regions"]["y0"]}
    d["material"] = {"law": "linear_elastic", "E": 2.0e5, "nu": 0.3, "density": 7.85e-9}
    d["formulation"] = {"type": "u", "kinematics": "linear"}
    d["body_force"] = {"acceleration": [0.0, 0.0, -9.81e3]}  # mm/s²
    d["bc"] = [{"region": "top", "type": "displacement", "uz": "0.0"}]
    d["bc"] += [{"region": r, "type": "symmetry"} for r in ("x0", "y0")]
    d["time"] = {"end": 1.0, "dt": 1.0}
    d["output"] = {"probes": {"bottom": [0.0, 0.0, 0.0]}, "reactions": ["top"], "fields": False}
    d.update(change)
    return d


@pytest.fixture
def body_force(tmp_path):
    """The Python block of docs/effects.md run as a module; unregistered again afterwards."""
    (code,) = re.findall(r"```python\n(.*?)```", DOC.read_text(), re.DOTALL)
    script = tmp_path / "body_force.py"
    script.write_text(code)
    before = list(REGISTRY)
    try:
        yield runpy.run_path(str(script))["BodyForce"]
    finally:
        REGISTRY[:] = before
        SECTIONS.pop("body_force", None)


def test_the_hanging_bar_carries_its_weight(body_force):
    r = pfemx.run(pfemx.scene_from_dict(_hanging_bar()), None, progress=False)
    assert r.completed and "body_force" in r.summary["effects"]
    h = r.history
    rho, g, L, E = 7.85e-9, 9.81e3, 10.0, 2.0e5
    W = rho * g * L * 1.0 * 1.0  # [N]
    assert h["weight_z"][-1] == pytest.approx(-W, rel=1e-12)
    assert abs(h["R_top_z"][-1]) == pytest.approx(W, rel=1e-10)  # equilibrium holds exactly
    assert h["bottom_uz"][-1] == pytest.approx(-rho * g * L**2 / (2 * E), rel=0.01)  # measured: 0.5 %


def test_a_bad_section_is_one_line_naming_the_key(body_force):
    with pytest.raises(pfemx.SceneError, match="body_force.acceleration.*three numbers"):
        pfemx.scene_from_dict(_hanging_bar(body_force={"acceleration": [0.0, -9.81e3]}))


def test_without_the_module_the_section_is_refused():
    with pytest.raises(pfemx.SceneError, match="body_force"):
        pfemx.scene_from_dict(_hanging_bar())
