"""The axisymmetric Taylor impact (demos/taylor/taylor_axi.toml, seed §4.2 copper bar on P1
triangles, u–p, fixed mesh): the final base radius and length inside the literature's bands,
the energy that γ = 0.6 may take (bounded), the bar's volume (J2 flow is isochoric) and
positive elements over the 80 µs; nothing passes the wall."""

from pathlib import Path

import numpy as np
import pytest

import pfemx

# tier (tests/conftest.py): the scene runs 400 steps (≈ 12 s)
pytestmark = pytest.mark.integration

SCENE = Path(__file__).resolve().parents[1] / "demos" / "taylor" / "taylor_axi.toml"
R0, L0 = 3.2, 32.4  # mm
# literature bands (2D axisymmetric and 3D), seed §4.2 and shared/references/benchmarks.md §2
RADIUS_BAND, LENGTH_BAND = (6.99, 7.24), (21.2, 21.7)  # mm


@pytest.fixture(scope="module")
def taylor(tmp_path_factory):
    out = tmp_path_factory.mktemp("taylor_axi")
    r = pfemx.run(pfemx.load_scene(SCENE), out, progress=False)
    assert r.summary["status"] == "completed"
    return r.history


def test_final_radius_and_length_in_the_literature_bands(taylor):
    radius, length = R0 + taylor["rim_ux"][-1], L0 + taylor["top_uy"][-1]
    assert RADIUS_BAND[0] <= radius <= RADIUS_BAND[1], radius
    assert LENGTH_BAND[0] <= length <= LENGTH_BAND[1], length
    # the bar is at rest at the end: kinetic energy below 1 % of the start's
    assert taylor["kinetic_energy"][-1] < 0.01 * taylor["kinetic_energy"][0]


def test_energy_is_not_created_and_damping_stays_small(taylor):
    # K + W + Dᵖ (totals of the revolved bar, N mm) never exceeds the first step's; the γ = 0.6
    # Newmark rule takes a few per cent (measured 1.8 % over the 80 µs at h 0.4 mm)
    total = taylor["kinetic_energy"] + taylor["strain_energy"] + taylor["plastic_work"]
    assert np.all(total <= total[0] * (1 + 1e-6))
    assert total[-1] > 0.95 * total[0]
    # the first step's energy is the analytic ½ ρ π R² L v² = 239.8e3 N mm less the impact face's share
    assert 0.97 < total[0] / (0.5 * 8.93e-9 * np.pi * R0**2 * L0 * 227.0e3**2) < 1.0


def test_volume_is_kept_and_elements_stay_positive(taylor):
    # the revolved volume π R² L = 1042.3 mm³; J2 flow is isochoric, the elastic part ~ p/κ
    volume = taylor["volume"]
    assert abs(volume[0] / (np.pi * R0**2 * L0) - 1) < 5e-3
    assert np.abs(volume / volume[0] - 1).max() < 5e-3  # measured 2.2e-3 (the impact's compression)
    assert taylor["J_min"].min() > 0.3
    assert taylor["penetration_max"].max() < 0.01 * 0.4  # nothing passes the wall (h = 0.4 mm)
    # the mixed volume field: the elastic compression of the impact, |p|/κ < 0.1 (measured 0.93–1.04)
    assert np.all(taylor["J_mixed_min"] > 0.9) and np.all(taylor["J_mixed_max"] < 1.1)
