"""A 2D body (geometry.dimension = 2) on ``mpiexec -n 2`` gives the serial answer (MUMPS direct solve)."""

import json
from pathlib import Path

import numpy as np
import pytest
from launch import run_mpi

from pfemx.io import read_history

COOK2D = Path(__file__).resolve().parents[1] / "demos" / "cook_membrane" / "cook2d.toml"
# finite-strain axisymmetric u–φ: the panel revolved about x = 0 (the clamp is on the axis)
AXI = ["--set", 'formulation.plane="axisymmetric"', "--set", 'formulation.kinematics="finite"',
       "--set", 'material.law="neo_hookean"', "--set", 'formulation.type="u-phi"',
       "--set", "geometry.divisions=[12,12]"]
# small-strain J2 in plane strain: εᵖ (3×3, ε_zz^p included) and ēᵖ per cell, on owned and ghost cells
PLASTIC = ["--set", 'plasticity={hardening="voce", sigma_y=0.2, K_inf=0.3, delta=20.0, H=1.0}',
           "--set", "geometry.divisions=[8,8]"]

pytestmark = pytest.mark.mpi


@pytest.mark.parametrize("args", [[], PLASTIC, AXI], ids=["cook2d-linear-up", "cook2d-linear-up-j2",
                                                          "cook2d-axisymmetric-finite-uphi"])
def test_2d_two_ranks_equal_serial(tmp_path, args):
    from pfemx.cli import main

    assert main(["run", str(COOK2D), "--out", str(tmp_path / "serial"), "--quiet", *args]) == 0
    h1 = read_history(tmp_path / "serial" / "history.csv")
    run_mpi(2, ["-m", "pfemx.cli", "run", str(COOK2D), "--out", str(tmp_path / "np2"), "--quiet", *args])
    h2 = read_history(tmp_path / "np2" / "history.csv")
    s2 = json.loads((tmp_path / "np2" / "summary.json").read_text())
    assert s2["ranks"] == 2 and s2["status"] == "completed"
    np.testing.assert_array_equal(h1["time"], h2["time"])
    force = np.abs(h1["R_clamp_y"]).max()
    assert force > 1.0  # the clamp carries the load (not a vacuous comparison of zeros)
    plastic = ("ep_max", "plastic_work") if "ep_max" in h1 else ()
    for col in ("tip_ux", "tip_uy", "R_clamp_x", "R_clamp_y", "strain_energy", "volume", *plastic):
        atol = 1e-9 * force if col.startswith("R_") else 0.0
        np.testing.assert_allclose(h2[col], h1[col], rtol=1e-8, atol=atol, err_msg=col)
    if plastic:
        assert h1["ep_max"][-1] > 0.0  # the J2 case does yield
    assert (tmp_path / "np2" / "fields" / "step_000004_r1.vtu").exists()


def test_2d_axisymmetric_wall_two_ranks_equal_serial(tmp_path):
    """An axisymmetric cylinder bouncing off a wall (tests/test_contact_wall_2d.py): the
    effective radius of the wall's particles (summed over the ranks' facets) and the contact
    give the serial history on 2 ranks."""
    import sys

    sys.path.insert(0, str(Path(__file__).parent))
    from scenes import toml
    from test_contact_wall_2d import bounce_scene

    from pfemx.cli import main

    path = tmp_path / "bounce.toml"
    path.write_text(toml(bounce_scene("axisymmetric", divisions=(6, 6))))
    assert main(["run", str(path), "--out", str(tmp_path / "serial"), "--quiet"]) == 0
    h1 = read_history(tmp_path / "serial" / "history.csv")
    run_mpi(2, ["-m", "pfemx.cli", "run", str(path), "--out", str(tmp_path / "np2"), "--quiet"])
    h2 = read_history(tmp_path / "np2" / "history.csv")
    assert json.loads((tmp_path / "np2" / "summary.json").read_text())["ranks"] == 2
    force = h1["F_floor"].max()
    assert force > 0.0
    np.testing.assert_array_equal(h1["time"], h2["time"])
    for col in ("axis_uy", "rim_uy", "rim_ux", "kinetic_energy", "strain_energy"):
        np.testing.assert_allclose(h2[col], h1[col], rtol=1e-8, atol=1e-14, err_msg=col)
    np.testing.assert_allclose(h2["F_floor"], h1["F_floor"], rtol=1e-7, atol=1e-9 * force)


def test_plane_strain_cut_two_ranks_gives_the_serial_steady_forces(tmp_path):
    """The coarse plane-strain cut (demos/cutting_ti6al4v/cut_plane.toml on the CI workpiece, 0.6 ×
    0.25 mm, 0.3 mm of travel): each regeneration gathers the cloud on rank 0, regenerates the
    triangles and DOLFINx distributes them again. On 2 ranks the steady means of Fc and Ff agree
    with the serial ones within their intervals and within 2 % and 5 % (asserting the means, not
    the histories: another partition may flip a regeneration's decision)."""
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "demos" / "cutting_ti6al4v"))
    from run_cutting import cut_scene, read_run

    from pfemx.cli import main
    from pfemx.stats import steady_stats
    from pfemx.study import to_toml

    s = cut_scene("plane", h=0.05, travel=0.3, length=0.6, height=0.25)
    path = tmp_path / "cut.toml"
    path.write_text(to_toml(s.raw))
    args = ["--set", "output.interval=60"]
    assert main(["run", str(path), "--out", str(tmp_path / "serial"), "--quiet", *args]) == 0
    run_mpi(2, ["-m", "pfemx.cli", "run", str(path), "--out", str(tmp_path / "np2"), "--quiet", *args])
    s2 = json.loads((tmp_path / "np2" / "summary.json").read_text())
    assert s2["ranks"] == 2 and s2["status"] == "completed"
    runs = [read_run(tmp_path / k) for k in ("serial", "np2")]
    for key, tol in (("Fc", 0.02), ("Ff", 0.05)):
        a, b = (steady_stats(r["travel"], r[key]) for r in runs)
        assert a.mean > 100.0 and abs(a.mean - b.mean) <= min(a.ci + b.ci, tol * a.mean), (key, a, b)


def test_axisymmetric_thermal_necking_two_ranks_equal_serial(tmp_path):
    """The round necking bar (J2 with Voce hardening and thermal softening, the heat equation by
    the isothermal split, axisymmetric u–p) at h = 1.6 mm over 8 mm of elongation: 2 ranks give
    the serial force, neck and temperature through the peak and the softening."""
    from pfemx.cli import main

    scene = str(Path(__file__).resolve().parents[1] / "demos" / "necking" / "necking_axi.toml")
    args = ["--quiet", "--set", "geometry.divisions=[4,17]", "--set", "output.fields=false", "--set", "time.end=4.0"]
    assert main(["run", scene, "--out", str(tmp_path / "serial"), *args]) == 0
    h1 = read_history(tmp_path / "serial" / "history.csv")
    run_mpi(2, ["-m", "pfemx.cli", "run", scene, "--out", str(tmp_path / "np2"), *args])
    h2 = read_history(tmp_path / "np2" / "history.csv")
    s2 = json.loads((tmp_path / "np2" / "summary.json").read_text())
    assert s2["ranks"] == 2 and s2["status"] == "completed"
    np.testing.assert_array_equal(h1["time"], h2["time"])
    assert h1["R_end_y"].max() > 7e4 and h1["R_end_y"][-1] < 0.9 * h1["R_end_y"].max()  # peaks, softens
    for col in ("R_end_y", "neck_ux", "quarter_ux", "theta_max", "ep_max", "plastic_work", "volume"):
        np.testing.assert_allclose(h2[col], h1[col], rtol=1e-7, err_msg=col)
