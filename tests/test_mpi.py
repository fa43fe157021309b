"""Serial and ``mpiexec -n 2`` runs give the same answer (solver tolerance, MUMPS direct solve)."""

import json
from pathlib import Path

import numpy as np
import pytest
from launch import run_mpi

from pfemx.io import read_history

ROOT = Path(__file__).resolve().parents[1]
COOK = ROOT / "demos" / "cook_membrane" / "cook.toml"
FINITE = ["--set", 'formulation.kinematics="finite"', "--set", 'material.law="neo_hookean"',
          "--set", 'formulation.type="u-phi"', "--set", "geometry.divisions=[12,12,1]"]
# small-strain J2 on the linear u–p membrane: εᵖ and ēᵖ per cell, on owned and ghost cells
PLASTIC = ["--set", 'plasticity={hardening="voce", sigma_y=0.2, K_inf=0.3, delta=20.0, H=1.0}',
           "--set", "geometry.divisions=[8,8,1]"]

pytestmark = pytest.mark.mpi


def _serial(args, out):
    from pfemx.cli import main

    assert main(["run", str(COOK), "--out", str(out), "--quiet", *args]) == 0
    return read_history(out / "history.csv")


# the LU kept where Newton contracts (GMRES on it; MUMPS on 2 ranks): the same iterates
KEPT_LU = [*FINITE, "--set", "solver.reuse_factorization=0.9"]
# the LU factored in single precision, GMRES in double on it
SINGLE_LU = [*FINITE, "--set", 'solver.lu_precision="single"']


@pytest.mark.parametrize("args", [[], FINITE, PLASTIC, KEPT_LU, SINGLE_LU],
                         ids=["cook-linear-up", "cook-finite-uphi", "cook-linear-up-j2", "cook-finite-uphi-kept-lu",
                              "cook-finite-uphi-single-lu"])
def test_two_ranks_equal_serial(tmp_path, args):
    h1 = _serial(args, tmp_path / "serial")
    run_mpi(2, ["-m", "pfemx.cli", "run", str(COOK), "--out", str(tmp_path / "np2"), "--quiet", *args])
    h2 = read_history(tmp_path / "np2" / "history.csv")
    s2 = json.loads((tmp_path / "np2" / "summary.json").read_text())
    assert s2["ranks"] == 2 and s2["status"] == "completed"
    np.testing.assert_array_equal(h1["time"], h2["time"])
    force = np.abs(h1["R_clamp_y"]).max()  # R_clamp_x is round-off: compare it against the load
    plastic = ("ep_max", "plastic_work") if "ep_max" in h1 else ()
    for col in ("tip_ux", "tip_uy", "R_clamp_x", "R_clamp_y", "strain_energy", "volume", *plastic):
        atol = 1e-9 * force if col.startswith("R_") else 0.0
        np.testing.assert_allclose(h2[col], h1[col], rtol=1e-8, atol=atol, err_msg=col)
        worst = np.max(np.abs(h2[col] - h1[col]) / np.maximum(np.abs(h1[col]), atol or 1e-300))
        print(f"{col}: max relative difference serial vs 2 ranks {worst:.2e}")
    # both pieces of the parallel field output exist and the series lists every step
    assert (tmp_path / "np2" / "fields" / "step_000004_r1.vtu").exists()


def test_demo_two_ranks_equal_serial(tmp_path):
    demo = ROOT / "demos" / "cook_membrane" / "demo_cook.py"
    run_mpi(2, [str(demo), "--out", str(tmp_path / "np2"), "--levels", "4,8"])
    import csv

    with open(tmp_path / "np2" / "cook_tip.csv") as fh:
        parallel = {(r["formulation"], int(r["n"])): float(r["tip_uy"]) for r in csv.DictReader(fh)}
    import importlib.util

    spec = importlib.util.spec_from_file_location("demo_cook", demo)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    for row in mod.run_demo(None, (4, 8)):
        assert parallel[(row["formulation"], row["n"])] == pytest.approx(row["tip_uy"], rel=1e-8)
    assert (tmp_path / "np2" / "cook_tip.png").stat().st_size > 10_000


def test_necking_two_ranks_equal_serial(tmp_path):
    """Plasticity (return map per rank) and the heat equation in parallel: the coarse necking
    curve under mpiexec -n 2 equals the serial one."""
    demo = ROOT / "demos" / "necking" / "run_necking.py"
    args = [str(demo), "--divisions", "4,2,10", "--formulations", "u-p"]
    run_mpi(2, [*args, "--out", str(tmp_path / "np2")])
    import subprocess
    import sys

    subprocess.run([sys.executable, *args, "--out", str(tmp_path / "np1")], check=True, capture_output=True)
    import csv

    def curves(p):
        with open(p / "necking_curves.csv") as fh:
            return np.array([[float(r[k]) for k in ("elongation_mm", "force_N", "dT_max_K", "ep_max")]
                             for r in csv.DictReader(fh)])

    a, b = curves(tmp_path / "np1"), curves(tmp_path / "np2")
    assert a.shape == b.shape and a.shape[0] >= 100
    np.testing.assert_allclose(b, a, rtol=1e-6, atol=1e-8)


def test_one_regeneration_is_partition_independent(tmp_path):
    """Gather on rank 0, remesh there, distribute: the same cloud gives the same new cloud on 1
    and 2 ranks, bit for bit (particles, ids, cells in a canonical order), since the gathered
    cells come in a canonical order and rank 0 alone decides."""
    import subprocess
    import sys

    script = str(Path(__file__).parent / "mpi_regenerate.py")
    subprocess.run([sys.executable, script, str(tmp_path / "np1.npz")], check=True, capture_output=True, timeout=600)
    run_mpi(2, [script, str(tmp_path / "np2.npz")])
    a, b = np.load(tmp_path / "np1.npz"), np.load(tmp_path / "np2.npz")
    assert int(a["inserted"]) > 0 and int(a["removed"]) > 0  # the regeneration did change the cloud
    for key in a.files:
        np.testing.assert_array_equal(b[key], a[key], err_msg=key)


def test_remeshing_two_ranks_give_the_serial_answer(tmp_path):
    """The Taylor impact with a regeneration after every step, serial and on 2 ranks. The two
    solutions differ at the Newton tolerance (rank-dependent assembly and factorization order),
    and that is enough to flip a near-tie of removal. Measured: a run shifted by 3 ulps of Δt
    removes one particle fewer at step 7 and then differs by 1.5e-3 in rim_ux, 2.4e-3 in ēᵖ_max,
    7.6e-7 in volume and 1.4e-5 E₀ in the energies; 1 and 2 ranks with that shift part at step 3
    and differ by 2.6e-3 (rim_ux), 1.7e-2 (ēᵖ_max, one corner element), 2.2e-5 (volume) and
    9.3e-5 E₀. So the runs must agree to those flips' size, three or more times over, not bit for
    bit (the regeneration itself is: the test above)."""
    taylor = ROOT / "demos" / "taylor" / "taylor.toml"
    args = ["run", str(taylor), "--quiet", "--set", "geometry.size=1.2", "--set", "time.end=3e-6",
            "--set", "remesh.every=1", "--set", "output.interval=3"]
    from pfemx.cli import main

    assert main([*args, "--out", str(tmp_path / "serial")]) == 0
    h1 = read_history(tmp_path / "serial" / "history.csv")
    run_mpi(2, ["-m", "pfemx.cli", *args, "--out", str(tmp_path / "np2")])
    h2 = read_history(tmp_path / "np2" / "history.csv")
    assert h2["time"][-1] == pytest.approx(3e-6, rel=1e-12) == h1["time"][-1]
    # the same step times unless a cutback came in one run only: then compare at the serial times
    h2 = {k: np.interp(h1["time"], h2["time"], v) for k, v in h2.items()}
    assert h1["inserted"].sum() > 0 and h1["removed"].sum() > 0  # the regeneration added and removed
    for col, rel in (("particles", 0.01), ("cells", 0.02)):
        assert np.all(np.abs(h2[col] - h1[col]) <= rel * h1[col]), col
    for col, rtol in (("rim_ux", 1e-2), ("top_uz", 1e-3), ("volume", 1e-4), ("ep_max", 5e-2)):
        np.testing.assert_allclose(h2[col], h1[col], rtol=rtol, err_msg=col)
    E0 = h1["kinetic_energy"][0] + h1["strain_energy"][0] + h1["plastic_work"][0]
    for col in ("kinetic_energy", "strain_energy", "plastic_work"):
        np.testing.assert_allclose(h2[col], h1[col], rtol=0, atol=3e-4 * E0, err_msg=col)
    # energy balance of each run on its own: no work is lost or made by the regenerations
    for h in (h1, h2):
        total = h["kinetic_energy"] + h["strain_energy"] + h["plastic_work"]
        assert np.all(total <= E0 * (1 + 1e-3)) and np.all(total >= 0.99 * E0)
    assert (tmp_path / "np2" / "fields" / "step_000003_r1.vtu").exists()


def test_cutting_two_ranks_equal_serial(tmp_path):
    """The 3D cut (α-shape regeneration after every step, tool contact, thermal): 4 steps on
    2 ranks give the serial forces, temperatures and particle counts."""
    script = ROOT / "demos" / "cutting_ti6al4v" / "run_cutting.py"
    args = [str(script), "--case", "3d", "--travel", "0.02", "--no-figures"]
    run_mpi(2, [*args, "--out", str(tmp_path / "np2")])
    run_mpi(1, [*args, "--out", str(tmp_path / "serial")])
    h1 = read_history(tmp_path / "serial" / "3d" / "history.csv")
    h2 = read_history(tmp_path / "np2" / "3d" / "history.csv")
    assert len(h1["time"]) == 4 and h1["inserted"].sum() > 0
    np.testing.assert_array_equal(h2["particles"], h1["particles"])
    for col in ("Fc_tool", "Ff_tool", "theta_max", "volume"):
        np.testing.assert_allclose(h2[col], h1[col], rtol=1e-8, err_msg=col)


def test_cut_means_survive_two_ranks_and_a_shifted_step(tmp_path):
    """The coarse 2d cut scene (cut2d.toml, 0.3 mm of travel) run serially and on 2 ranks with Δt
    one unit in the last place larger: the steady means of the tool forces (pfemx.stats, batch
    means) agree within their 95 % intervals and within 2 % (Fc) and 5 % (Ff), and both runs keep
    the particle bookkeeping. Never bitwise: a remeshed cut may take other regeneration and
    cutback decisions under such a shift (measured: it takes the same ones, forces within 1e-11)."""
    import os

    from pfemx.scene.schema import DT_ULPS_ENV
    from pfemx.stats import steady_stats

    scene = ROOT / "demos" / "cutting_ti6al4v" / "cut2d.toml"
    run_mpi(1, ["-m", "pfemx.cli", "run", str(scene), "--out", str(tmp_path / "serial"), "--quiet"])
    shift = int(os.environ.get(DT_ULPS_ENV, "0") or 0) + 1
    os.environ[DT_ULPS_ENV] = str(shift)  # the launched ranks read it (run_mpi passes the environment)
    try:
        run_mpi(2, ["-m", "pfemx.cli", "run", str(scene), "--out", str(tmp_path / "np2"), "--quiet"])
    finally:
        if shift == 1:
            del os.environ[DT_ULPS_ENV]
        else:
            os.environ[DT_ULPS_ENV] = str(shift - 1)
    W = 0.05  # mm: the slab's width (forces per mm)
    means = {}
    for name in ("serial", "np2"):
        h = read_history(tmp_path / name / "history.csv")
        assert json.loads((tmp_path / name / "summary.json").read_text())["status"] == "completed"
        # bookkeeping: every regeneration's count follows from the last one
        n = h["particles"]
        np.testing.assert_array_equal(n[1:], n[:-1] + h["inserted"][1:] - h["removed"][1:])
        means[name] = {c: steady_stats(h["time"], h[c] / W, dt=h["dt"]) for c in ("Fc_tool", "Ff_tool")}
    for col, tol in (("Fc_tool", 0.02), ("Ff_tool", 0.05)):
        a, b = means["serial"][col], means["np2"][col]
        assert a.mean > 0 and b.mean > 0, col
        assert abs(a.mean - b.mean) <= a.ci + b.ci, col
        assert abs(a.mean - b.mean) <= tol * a.mean, (col, a.mean, b.mean)


@pytest.mark.parametrize("dimension", [3, 2])
def test_two_ranks_hold_a_particle_that_reaches_a_symmetry_plane(tmp_path, dimension):
    """The dented face of tests/test_regenerate.py on 2 ranks: the particles beyond the plane join
    it at the first regeneration (whichever rank owns or ghosts them) and are put back on it."""
    from scenes import toml
    from test_regenerate import _dented

    from pfemx.io import read_last_snapshot

    d = _dented(dimension)
    d["remesh"] = {"every": 1}
    path = tmp_path / "dented.toml"
    path.write_text(toml(d))
    run_mpi(2, ["-m", "pfemx.cli", "run", str(path), "--out", str(tmp_path / "np2"), "--quiet"])
    s = json.loads((tmp_path / "np2" / "summary.json").read_text())
    axis = dimension - 1
    u = read_history(tmp_path / "np2" / "history.csv")[f"dent_u{'xyz'[axis]}"]
    np.testing.assert_allclose(u[1:], 0.02, atol=1e-9)  # back on the plane from the second step
    x, *_ = read_last_snapshot(tmp_path / "np2")
    assert x[:, axis].min() > -1e-9
    assert s["ranks"] == 2 and s["symmetry_joined"] >= (9 if dimension == 3 else 3)


def test_a_failed_solve_names_the_largest_move_on_two_ranks():
    """tests/test_solver_options.py's report of the largest particle move, on 2 ranks: the move and
    the position come from the rank that owns the node (a reduction over (move, position))."""
    test = Path(__file__).with_name("test_solver_options.py")
    p = run_mpi(2, ["-m", "pytest", "-q", "-p", "no:cacheprovider", "-o", "addopts=",
                    f"{test}::test_a_failed_solve_names_the_largest_particle_move_and_where_it_is"])
    assert p.stdout.count("1 passed") == 2, p.stdout
