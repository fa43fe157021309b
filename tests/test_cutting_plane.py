"""The orthogonal cut in plane strain (demos/cutting_ti6al4v/cut_plane.toml): P1 triangles of the
section, the tool's profile, a regeneration after every step with a size field graded from the
cutting edge, forces per unit thickness [N/mm].

The CI version: the scene's conditions (Ti6Al4V Johnson–Cook, thermal, 200 m/min, depth
0.1 mm, tip radius 0.05 mm, h 0.0125 mm at the edge, 0.05 mm in the shear zones, 0.075 mm in the
bulk, coarsening where the mesh is finer than that) on a 0.6 × 0.25 mm
workpiece over 0.3 mm of travel. Asserted: no inverted element and no lost particle (exact
bookkeeping), Newton's iterations and cutbacks, the resolution and grading the size field gives
at the edge, the steady forces and their intervals, the chip, the heating, and that the steady
means do not depend on the last bit of Δt (one unit in the last place either way: the means agree
within their intervals and within 2 % (Fc) and 5 % (Ff)).
"""

import sys
from pathlib import Path

import numpy as np
import pytest

from pfemx.stats import steady_stats

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "demos" / "cutting_ti6al4v"))
from run_cutting import chip_measures, cut_scene, measures, mesh_measures, run_case

import pfemx

# tier (tests/conftest.py): every test here runs the cut
pytestmark = pytest.mark.integration

CASE = {"h": 0.05, "travel": 0.3, "length": 0.6, "height": 0.25}


@pytest.fixture(scope="module")
def plane_cut(tmp_path_factory):
    return run_case("plane", tmp_path_factory.mktemp("plane"), **CASE)


@pytest.fixture(scope="module")
def shifted_cuts(tmp_path_factory):
    """The same cut with Δt (and its bounds) one unit in the last place shorter, and one longer
    with the tool's penalty factor and Newton's tolerance also changed by 1e-15 (relative)."""
    out = []
    for direction in (-np.inf, np.inf):
        s = cut_scene("plane", **CASE)
        dt = float(np.nextafter(s.time.dt, direction))
        s = s.replace(**{"time.dt": dt, "time.dt_max": dt})
        if direction > 0:
            s = s.replace(**{"contact.tool.0.penalty_factor": s.tools[0].penalty_factor * (1 + 1e-15),
                             "solver.rtol": s.solver.rtol * (1 + 1e-15)})
        folder = tmp_path_factory.mktemp("ulp")
        r = pfemx.run(s, folder, progress=False, overwrite=True)
        out.append(measures("ulp", s, r.summary, r.history, r.summary["wall_time"], folder))
    return out


def test_plane_cut_completes_without_inverted_elements(plane_cut):
    r = plane_cut
    assert r["status"] == "completed", r["message"]
    assert r["travel"][-1] == pytest.approx(0.3, rel=1e-9)
    assert np.all(r["J_min"] > 0.0) and np.all(np.isfinite(r["Fc"])) and np.all(np.isfinite(r["theta_max"]))
    assert "Fz_tool" not in r["history"]  # per unit thickness: no z component


def test_plane_cut_particle_bookkeeping_is_exact(plane_cut):
    p, ins, rem = (plane_cut[k].astype(int) for k in ("particles", "inserted", "removed"))
    nx, ny = plane_cut["scene"].geometry.divisions
    np.testing.assert_array_equal(np.diff(np.concatenate([[(nx + 1) * (ny + 1)], p])), ins - rem)


def test_plane_cut_newton_and_cutbacks(plane_cut):
    """Halving line search on the contact kink (as the slab cut): few iterations per step and few
    cutbacks. Measured: median 10, 95th percentile 20, largest 25, 3 cutbacks in 63 steps (699
    iterations; with the size field h far from the edge and no coarsening: 15, 22, 2 in 62, 648);
    the bounds leave room for other discrete decisions on another machine (the 95th percentile
    sits at 20: bound 22)."""
    n = plane_cut["history"]["newton_iterations"]
    assert np.median(n) <= 12 and np.percentile(n, 95) <= 22
    assert plane_cut["cutbacks"] <= 0.1 * plane_cut["steps"]


def test_size_field_resolves_the_cutting_edge(plane_cut):
    """At the edge the triangles are about size_edge = d/8 (longest edge within 25 % of it), the
    far field keeps h, neighbours differ in size by the grading of the field (95 % of the
    neighbour pairs within 1.5), and the particles stay within a small multiple of the uniform
    mesh with three elements across the uncut chip. Measured: median longest edge 0.0132 mm at
    the edge (7.6 across d), grading 1.42 (largest 1.95), 206 particles against 171 (without the
    band, the zone and the coarsening: 0.0137 mm, 7.3 across, 1.41, 282 particles)."""
    m = mesh_measures(plane_cut)
    edge = plane_cut["scene"].remesh.size_edge
    assert m["edge_size"] <= 1.25 * edge and m["across"] >= 6.4
    assert m["grading"] <= 1.5
    assert m["particles"] <= 2.0 * m["uniform_3"]


def test_plane_cut_penetration_below_two_percent_of_the_edge_size(plane_cut):
    """Penalty 10 E/h_min (h_min of the initial mesh): measured 1.1e-4 mm, 0.9 % of size_edge."""
    assert plane_cut["penetration"].max() < 0.02 * plane_cut["scene"].remesh.size_edge


def test_plane_cut_steady_forces(plane_cut):
    """The steady window leaves out the rise from first contact; Fc/d is a specific cutting energy
    of Ti6Al4V (1–5 GPa); the feed force pushes the tool off the machined surface; the 95 %
    interval of the mean is within a few % of it (the size field resolves the edge; without it
    the coarse 2D force swings by ±40 % step to step). Measured: Fc 284.7 ± 3.5, Ff 144.9 ± 1.7
    N/mm over 0.15–0.30 mm of travel."""
    fc, ff = steady_stats(plane_cut["travel"], plane_cut["Fc"]), steady_stats(plane_cut["travel"], plane_cut["Ff"])
    d = plane_cut["depth"]
    assert fc.t0 > 0.5 * d
    assert 1e3 < fc.mean / d < 5e3  # MPa
    assert 0.2 * fc.mean < ff.mean < fc.mean
    assert 0.0 < fc.ci < 0.08 * fc.mean and 0.0 < ff.ci < 0.1 * ff.mean


def test_plane_cut_chip_and_heat(plane_cut):
    m = chip_measures(plane_cut)
    d = plane_cut["depth"]
    assert m["chip_height"] > d  # the chip climbs the rake face
    assert 1.0 * d < m["chip_thickness"] < 2.5 * d  # compression ratio of Ti6Al4V: ≈ 1–2
    assert 0.0 < m["contact_length"] < 5 * d
    th = plane_cut["theta_max"]
    assert th[-1] > 700.0 and th.max() < 1873.15  # hot shear zones, never above melting


def test_plane_cut_means_do_not_depend_on_the_last_bit_of_dt(plane_cut, shifted_cuts):
    """Reproducibility: Δt ± 1 ulp may change which particles the regenerations insert and remove;
    the steady means agree within their intervals and within 2 % (Fc) and 5 % (Ff) of each other.
    Measured on the demo scene (Δt −1 … +1 ulps; the tool's penalty, its velocity or Newton's
    rtol × (1 + 1e-15)): every run took the same regeneration decisions (320 particles at the end,
    Fc to 1e-12), unlike the slab and 3D cuts, whose decisions flip."""
    runs = [plane_cut, *shifted_cuts]
    for key, tol in (("Fc", 0.02), ("Ff", 0.05)):
        stats = [steady_stats(r["travel"], r[key]) for r in runs]
        means = np.array([s.mean for s in stats])
        assert np.ptp(means) <= tol * means.mean(), (key, means)
        for a in stats:
            for b in stats:
                assert abs(a.mean - b.mean) <= a.ci + b.ci, (key, means, [s.ci for s in stats])
