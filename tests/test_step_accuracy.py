"""A converged step is also judged by its size in the solution (time.max_plastic_increment,
time.max_strain_increment): a 100× step of the necking bar is cut back to the normal answer
instead of being accepted with a wrong one."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import pfemx

NECKING = Path(__file__).resolve().parents[1] / "demos" / "necking" / "necking.toml"


@pytest.fixture(scope="module")
def necking():
    base = pfemx.load_scene(NECKING).replace(**{"geometry.divisions": [3, 2, 10], "output.fields": False})
    return base, pfemx.run(base, None, progress=False)  # dt = 0.05 s: 120 steps


@pytest.mark.parametrize("bound", [{"time.max_plastic_increment": 0.02}, {"time.max_strain_increment": 0.01}])
def test_a_hundredfold_step_is_cut_back_to_the_normal_answer(necking, bound):
    base, normal = necking
    r = pfemx.run(base.replace(**{"time.dt": 5.0, "time.dt_max": 5.0}, **bound), None, progress=False)
    assert r.completed and r.summary["cutbacks"] > 0
    h, n = r.history, normal.history
    (key, value), = bound.items()
    if key.endswith("plastic_increment"):  # the bound holds for every accepted step
        assert np.diff(np.concatenate([[0.0], h["ep_max"]])).max() <= value * (1 + 1e-12)
    # measured: ēᵖ_max 0.771 against 0.773, the end reaction 6 366 against 6 346 N (0.3 %)
    assert h["ep_max"][-1] == pytest.approx(n["ep_max"][-1], rel=0.01)
    assert h["R_end_z"][-1] == pytest.approx(n["R_end_z"][-1], rel=0.01)


def test_a_bound_is_validated():
    with pytest.raises(pfemx.SceneError, match="time.max_plastic_increment.*must be > 0"):
        pfemx.load_scene(NECKING).replace(**{"time.max_plastic_increment": 0.0})
