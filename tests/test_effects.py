"""Only the declared physics is built: counted through what a run reports it created."""

import copy

import pytest
from scenes import scene, uniaxial

import pfemx
from pfemx.benchmarks import cook_scene


@pytest.mark.parametrize("formulation, scalar", [("u", None), ("u-p", "p"), ("u-phi", "phi")])
def test_fields_follow_the_formulation(formulation, scalar):
    r = pfemx.run(scene(uniaxial(formulation, 1.1, dt=1.0)), progress=False)
    fields = r.summary["fields"]
    assert fields == (["u"] if scalar is None else ["u", scalar])
    assert set(r.summary["history_fields"]) == {"b_n", "J_n"}  # finite strain keeps Fn Fnᵀ, Jn
    assert "surface_loads" not in r.summary["effects"]
    assert not any(f.startswith("surface") for f in r.summary["forms"])
    assert "mass" not in r.summary["forms"]  # quasi-static: no inertia


def test_linear_kinematics_keeps_no_history_and_loads_build_their_form():
    r = pfemx.run(cook_scene(4, "u-p"), progress=False)
    assert r.summary["history_fields"] == []
    assert "surface_loads" in r.summary["effects"]
    assert "surface_loads" in r.summary["forms"]


def test_no_output_folder_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    r = pfemx.run(scene(uniaxial("u", 1.1, dt=1.0)), progress=False)
    assert r.out is None and list(tmp_path.iterdir()) == []


@pytest.mark.unit
def test_replace_changes_a_value_and_revalidates():
    s = scene(uniaxial("u", 1.1))
    s2 = s.replace(**{"material.E": 70.0})
    assert s2.material.E == 70.0 and s.material.E == 1000.0
    with pytest.raises(pfemx.SceneError, match="material.nu"):
        s.replace(**{"material.nu": 0.5})
    d = copy.deepcopy(s.raw)
    assert d["material"]["E"] == 1000.0
