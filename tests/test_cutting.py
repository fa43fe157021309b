"""Orthogonal cutting by PFEM (seed §4.3; demos/cutting_ti6al4v) and the pieces it needs.

* new particles of a regeneration that fall inside a tool are moved onto its surface;
* ``solver.max_step`` bounds every Newton update without changing the converged answer;
* a step whose predictor inverts an element starts from zero instead;
* ``thermal.lumped_capacity`` keeps the discrete maximum principle that the consistent capacity
  matrix breaks next to a sharp temperature front;
* the CI regression of issue 5: a coarse plane-strain slab of Ti6Al4V (Johnson–Cook, thermal)
  cut over 0.3 mm of travel with a regeneration after every step;
* ``solver.penalty_continuation`` rescues a stiff contact without changing the converged answer;
* the demo's scene files (cut2d/cut3d/seed2d/seed3d.toml) are the scenes of the stated geometry,
  and the kernels of its pictures (the plane section of a tetrahedral mesh with P1 fields, the
  lumped L² projection of cell values, the tool's outline) are exact.
"""

import copy
import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest
from scenes import scene, uniaxial

import pfemx
from pfemx.io import read_last_snapshot
from pfemx.io.plot import nodal_average, plane_section, tool_profile
from pfemx.remesh.pipeline import project_out
from pfemx.scene import SceneError
from pfemx.stats import steady_stats
from pfemx.tools import CuttingTool

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "demos" / "cutting_ti6al4v"))
from run_cutting import PARAMETERS, SCENES, V_CUT, chip_measures, chip_thickness, cut_scene, read_run, run_case

TOOL = CuttingTool(radius=0.05, rake_angle=0.0, flank_angle=7.0, tip=(1.0, 0.3, 0.0),
                   cutting_direction=(-1.0, 0.0, 0.0), feed_direction=(0.0, 1.0, 0.0))


# ------------------------------------------------------------------------------ kernels
@pytest.mark.unit
def test_points_inside_a_tool_are_moved_onto_its_surface():
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(0.85, 1.1, 400), rng.uniform(0.2, 0.5, 400), rng.uniform(-1, 1, 400)])
    g0 = TOOL.closest_point(pts).gap
    out, moved = project_out(pts, (TOOL,))
    g1 = TOOL.closest_point(out).gap
    assert moved == int((g0 < 0).sum()) > 50  # the sample covers the rake, flank and tip zones
    np.testing.assert_allclose(g1[g0 < 0], 0.0, atol=1e-12)
    np.testing.assert_array_equal(out[g0 >= 0], pts[g0 >= 0])  # outside: untouched
    # the move is along the normal, by the penetration depth
    np.testing.assert_allclose(np.linalg.norm(out - pts, axis=1)[g0 < 0], -g0[g0 < 0], rtol=1e-9)


@pytest.mark.unit
def test_a_boundary_midpoint_on_the_tip_chord_is_put_back_on_the_tip():
    """Two particles on the tip cylinder: the midpoint of their chord lies inside by R(1 − cos θ/2)."""
    R, c = TOOL.radius, np.array(TOOL.tip)
    a, b = (c + R * np.array([np.cos(t), np.sin(t), 0.0]) for t in np.radians([200.0, 250.0]))
    mid = 0.5 * (a + b)
    assert TOOL.closest_point(mid[None]).gap[0] == pytest.approx(-R * (1 - np.cos(np.radians(25.0))), rel=1e-9)
    out, _ = project_out(mid[None], (TOOL,))
    assert np.linalg.norm(out[0, :2] - c[:2]) == pytest.approx(R, rel=1e-12)


# ------------------------------------------------------------------------------ solver safeguards
def test_max_step_bounds_the_updates_and_keeps_the_answer():
    d = uniaxial("u-p", 1.5, dt=1.0)  # one large step: the first update moves the face 0.5 mm
    free = pfemx.run(scene(d), progress=False)
    d["solver"] = {"max_step": 0.05}
    limited = pfemx.run(scene(d), progress=False)
    assert limited.summary["status"] == "completed"
    for k in ("R_x1_x", "corner_uy"):
        np.testing.assert_allclose(limited.history[k], free.history[k], rtol=1e-7)
    # 0.5 mm at ≤ 0.05 mm per update needs ≥ 10 updates: the limit was active
    assert limited.history["newton_iterations"][0] >= 10 > free.history["newton_iterations"][0]


@pytest.mark.unit
@pytest.mark.parametrize("value, message", [(0.0, "must be > 0"), (-1.0, "must be > 0"),
                                            ("big", "expected a number")])
def test_max_step_must_be_a_positive_length(value, message):
    d = uniaxial("u-p", 1.1)
    d["solver"] = {"max_step": value}
    with pytest.raises(SceneError, match=r"solver\.max_step.*" + message):
        scene(d)


def test_a_regeneration_no_step_converges_on_is_rolled_back(monkeypatch):
    """If no step size converges on a regenerated mesh, the step is taken on the mesh before the
    regeneration: with every regenerated model made to fail, the run equals the fixed-mesh run."""
    import pfemx.simulation as sim
    from pfemx.solver.snes import NewtonResult

    d = uniaxial("u-p", 1.3, dt=0.25)
    fixed = pfemx.run(scene(d), progress=False)
    d["remesh"] = {"every": 1}
    d["time"]["max_cutbacks"] = 1
    real = sim.regenerate
    made = []

    def regenerate(model, *a, **k):
        new, rep = real(model, *a, **k)
        if rep is not None:  # a new mesh (a failed regeneration keeps the old model): nothing converges on it
            fail = NewtonResult(False, -5, 25, np.array([1.0]), 0)
            new.solver.solve = lambda: fail
            made.append(rep)
        return new, rep

    monkeypatch.setattr(sim, "regenerate", regenerate)
    r = pfemx.run(scene(d), progress=False)
    assert r.summary["status"] == "completed"
    # every regeneration after a step either failed (mesh kept) or made a mesh that was rolled back
    assert len(made) >= 1 and r.summary["remesh_rollbacks"] == len(made)
    assert r.summary["remesh_rollbacks"] + r.summary["remesh_failures"] == len(r.history["time"]) - 1
    np.testing.assert_allclose(r.history["R_x1_x"], fixed.history["R_x1_x"], rtol=1e-10)
    # the history stays truthful: a row counts the regeneration after its step, the next row its
    # undoing, so every row's particles are the last row's + inserted − removed
    h = r.history
    before = np.concatenate([[r.summary["particles"]], h["particles"][:-1]])
    np.testing.assert_array_equal(h["particles"], before + h["inserted"] - h["removed"])
    assert h["particles"][-1] == r.summary["particles"]  # every regeneration was undone


def _heated_block(lumped: bool) -> dict:
    """Unit cube at 293.15 K whose face x = 0 is held at 1000 K; one step of 1e-4 s, short against
    the diffusion time h²ρc/k ≈ 0.005 s of a 0.25 mm element."""
    d = uniaxial("u", 1.0, dt=1e-4)
    d["geometry"]["divisions"] = [4, 4, 4]
    d["bc"] = [{"region": r, "type": "symmetry"} for r in ("x0", "y0", "z0")]
    d["material"]["density"] = 7.8e-9
    d["time"]["end"] = 1e-4
    d["thermal"] = {"conductivity": 45.0, "capacity": 0.46e9, "lumped_capacity": lumped,
                    "bc": [{"region": "x0", "type": "temperature", "value": 1000.0}]}
    return d


def test_lumped_capacity_keeps_the_maximum_principle():
    consistent = pfemx.run(scene(_heated_block(False)), progress=False).history
    lumped = pfemx.run(scene(_heated_block(True)), progress=False).history
    assert consistent["theta_min"][-1] < 293.15 - 1.0  # the consistent matrix undershoots (test can fail)
    assert lumped["theta_min"][-1] >= 293.15 - 1e-9
    assert lumped["theta_max"][-1] == pytest.approx(1000.0)
    assert lumped["heat_content"][-1] > 0.0


@pytest.mark.unit
def test_lumped_capacity_must_be_a_boolean():
    d = _heated_block(True)
    d["thermal"]["lumped_capacity"] = "yes"
    with pytest.raises(SceneError, match=r"thermal\.lumped_capacity.*true or false"):
        scene(d)


# ------------------------------------------------------------------------------ the cut
@pytest.fixture(scope="module")
def coarse_cut(tmp_path_factory):
    """A coarse plane-strain cut over 0.3 mm of travel: h 0.025 mm (four elements across the
    depth of 0.1 mm), tip radius 0.05 mm, 0.6 × 0.25 mm workpiece, 2.5 µm of travel per step.
    At h 0.05 mm (the demo's) the chip is two elements thick and the force of the last third
    swings by ±40 % step to step; at h 0.025 mm its standard deviation is 5 % (measured)."""
    out = tmp_path_factory.mktemp("cut")
    return run_case("2d", out, h=0.025, depth=0.1, radius=0.05, travel=0.3, step=0.0025, length=0.6,
                    height=0.25)


def test_cut_completes_without_inverted_elements(coarse_cut):
    r = coarse_cut
    assert r["status"] == "completed", r["message"]
    assert r["travel"][-1] == pytest.approx(0.3, rel=1e-9)
    assert np.all(r["J_min"] > 0.0)
    assert np.all(np.isfinite(r["Fc"])) and np.all(np.isfinite(r["theta_max"]))


def test_cut_steps_converge_in_few_newton_iterations(coarse_cut):
    """Newton on the contact kink: with the halving line search (``solver.linesearch_order = 1``)
    the fixture's steps take 7 iterations (median) and 11 (95th percentile; measured), and none is
    cut back; PETSc's cubic fit stalled at 0.1× and 0.01× updates while a particle entered or left
    the tool (2d coarse cut: 95th percentile 26). Bounds with room for other decisions."""
    n = coarse_cut["history"]["newton_iterations"]
    assert np.median(n) <= 10 and np.percentile(n, 95) <= 16
    assert coarse_cut["cutbacks"] <= 0.02 * coarse_cut["steps"]


def test_slab_particles_stay_in_the_plane(coarse_cut):
    """Plane strain: every particle, also those a regeneration inserts inside the one-element
    slab, stays in it (u_z = 0 at every particle; with u_z = 0 on the faces only, inserted
    particles were squeezed out of the slab under the tip)."""
    x, _, _, _ = read_last_snapshot(coarse_cut["out"])
    W = coarse_cut["width"]
    assert np.all(np.abs(x[:, 2] - np.clip(x[:, 2], 0.0, W)) < 1e-12)


def test_cut_penetration_below_one_percent_of_h(coarse_cut):
    assert coarse_cut["penetration"].max() < 0.01 * coarse_cut["h_min"]


def test_cut_particle_bookkeeping_is_exact(coarse_cut):
    p, ins, rem = (coarse_cut[k].astype(int) for k in ("particles", "inserted", "removed"))
    p0 = int(coarse_cut["scene"].geometry.divisions[0] + 1) * int(coarse_cut["scene"].geometry.divisions[1] + 1) * 2
    np.testing.assert_array_equal(np.diff(np.concatenate([[p0], p])), ins - rem)


def test_cutting_force_rises_and_levels_off(coarse_cut):
    """Force per unit width: it rises from the first contact and levels off (issue 5: the force
    of the last third varies by < 10 %); the order of magnitude is that of Ti6Al4V (specific
    cutting energy ~2 GPa × 0.1 mm depth ≈ 200 N/mm).

    "Varies" is judged on the standard deviation over the last third and on the means of its two
    halves: single steps swing by ~±10 % as particle rows pass the tip (measured: std/mean 5.3 %,
    halves 0.3 % apart at h 0.025 mm)."""
    t, F = coarse_cut["travel"], coarse_cut["Fc"]
    T = t[-1]
    last = F[t > 2 * T / 3]
    first_half, second_half = F[(t > 2 * T / 3) & (t <= 5 * T / 6)], F[t > 5 * T / 6]
    assert last.std() < 0.10 * last.mean()
    assert abs(first_half.mean() - second_half.mean()) < 0.10 * last.mean()
    assert F[0] < 0.8 * last.mean()
    assert 100.0 < last.mean() < 500.0
    Ff = coarse_cut["Ff"]
    assert np.all(Ff >= -1e-9)  # the workpiece never pulls the tool down
    assert Ff[t > 2 * T / 3].mean() > 0.1 * last.mean()  # thrust on the tool, along +f


def test_steady_force_statistics(coarse_cut):
    """summary.json's steady-state statistics of the tool force (pfemx.stats): the window leaves
    out the rise from first contact, its mean is the level of the last third, and the 95 %
    interval of the mean is positive and well inside the step-to-step spread."""
    s = coarse_cut["summary"]["steady"]["Fc_tool"]
    W = coarse_cut["width"]
    t, F = coarse_cut["travel"], coarse_cut["Fc"]
    last = F[t > 2 * t[-1] / 3]
    assert s["window"] == "mser" and 5 <= s["n_batches"] <= 30
    assert s["t0"] * V_CUT > 0.05  # [mm] the window starts after half the depth of travel
    # no drift: the last third's own 95 % interval (batch means over its rows) overlaps the steady
    # mean's. Its mean alone against the steady interval asserted luck: the last third's mean
    # scatters more than the whole window's (measured: 5.7 % off with the interval at ±9 %)
    lt = steady_stats(t, F, start=2 * t[-1] / 3)
    assert abs(s["mean"] / W - lt.mean) <= s["ci"] / W + lt.ci
    assert 0.0 < s["ci"] / W < last.std()
    assert s["low"] < s["mean"] < s["high"]
    assert coarse_cut["summary"]["steady"]["Ff_tool"]["mean"] > 0.0


@pytest.mark.unit
def test_chip_thickness_reaches_the_rake_face_or_the_chip_face():
    """The interval next to the rake face x = 0.7 mm counts: to the face when it touches it (or
    has sunk into the tool by the penalty's penetration), to its own end when the chip has lifted
    off by less than d/2; a chip curled back over the work crosses the line again farther away."""
    d, face = 0.1, 0.7
    assert chip_thickness(np.array([[0.59, 0.7003]]), face, d) == pytest.approx(0.11)
    assert chip_thickness(np.array([[0.59, 0.688]]), face, d) == pytest.approx(0.098)  # lifted 12 µm
    assert chip_thickness(np.array([[0.30, 0.40], [0.59, 0.70]]), face, d) == pytest.approx(0.11)
    assert chip_thickness(np.array([[0.50, 0.64]]), face, d) == 0.0  # 60 µm short: not this chip
    assert chip_thickness(np.empty((0, 2)), face, d) == 0.0


def test_chip_rises_above_the_uncut_surface(coarse_cut):
    m = chip_measures(coarse_cut)
    d = coarse_cut["depth"]
    assert m["chip_height"] > 1.0 * d  # the chip climbs the rake face above the uncut surface
    assert m["chip_thickness"] > 0.8 * d  # chip compression ratio > 0.8 (Ti6Al4V: ≈ 1–1.5)
    assert 0.0 < m["contact_length"] < 5 * d


def _section_area(x, tets, offset: float) -> float:
    """Area [mm²] of the section z = offset of the tetrahedra (pfemx.io.plot.plane_section)."""
    xs, tri, _ = plane_section(x, tets, axis=2, offset=offset)
    p = xs[tri]
    return 0.5 * float(np.abs(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])[:, 2]).sum())


def test_run_folder_gives_the_run_and_its_mid_section(coarse_cut):
    """The figures are drawn from the run folder (run_cutting.py --from): it gives the run's forces
    and scene to the bit. The sections of the regenerated slab are exact: a tetrahedron's section
    area A(z) is quadratic between the z of the particles, so two-point Gauss on each interval
    between them integrates it exactly, ∫ A dz = V, the mesh volume (1e-10; sections lost or
    doubled where the plane meets a particle would break it). On the mid-section z = W/2 the P1
    temperature and plastic strain stay within the run's bounds and show the hot shear zones."""
    r = read_run(coarse_cut["out"])
    assert r["scene"] == coarse_cut["scene"]
    for k in ("travel", "Fc", "Ff", "theta_max"):
        np.testing.assert_array_equal(r[k], coarse_cut[k], err_msg=k)
    x, tets, pdata, cdata = read_last_snapshot(coarse_cut["out"])
    volume = np.abs(np.linalg.det(x[tets][:, 1:] - x[tets][:, :1])).sum() / 6.0
    z = np.unique(x[:, 2])
    a, b = z[:-1], z[1:]
    g = 0.5 / np.sqrt(3.0)
    integral = sum(0.5 * (hi - lo) * (_section_area(x, tets, 0.5 * (lo + hi) - g * (hi - lo))
                                      + _section_area(x, tets, 0.5 * (lo + hi) + g * (hi - lo)))
                   for lo, hi in zip(a, b, strict=True))
    assert integral == pytest.approx(volume, rel=1e-10)
    W = coarse_cut["width"]
    fields = {"theta": pdata["theta"], "ep": nodal_average(x, tets, cdata["ep"])}
    _, _, v = plane_section(x, tets, fields, axis=2, offset=0.5 * W)
    # P1 interpolation on the section stays within the particles' range at the snapshot
    assert coarse_cut["history"]["theta_min"][-1] - 1e-9 <= v["theta"].min()
    assert v["theta"].max() <= coarse_cut["theta_max"][-1] + 1e-9
    assert v["theta"].max() > 500.0  # the shear zones are on the section
    assert v["ep"].min() >= 0.0 and v["ep"].max() <= cdata["ep"].max()


def test_cut_heats_the_shear_zones(coarse_cut):
    th = coarse_cut["theta_max"]
    assert th[-1] > 500.0  # plastic dissipation in the primary/secondary shear zones
    assert th.max() < 1873.15  # never above the melting temperature (θ* ≤ 1 stops the flow stress)
    # the thermoelastic source (α = 1e-5 /K) cools where the mean stress is tensile: ρc Δθ =
    # −3αθ Δp with p ≤ σ₁, so at most 3αθ₀ max σ₁/(ρc) below θ₀ (23 K with the run's peak σ₁
    # of 9 GPa at an element under the tip; measured 1.8 K).
    # Beyond it 0.5 K for the lumped capacity on the α-shape's obtuse tets, where the maximum
    # principle is not guaranteed (0.07 K measured without the source; consistent matrix: 40 K)
    sc = coarse_cut["scene"]
    t0 = sc.thermal.initial_temperature
    cooling = 3 * sc.thermal.expansion * t0 * coarse_cut["history"]["sigma1_max"].max() \
        / (sc.material.density * sc.thermal.capacity)
    assert cooling > 0.0
    assert coarse_cut["history"]["theta_min"].min() >= t0 - cooling - 0.5


@pytest.mark.unit
def test_cut_scene_in_code_matches_the_file():
    s = cut_scene("2d")
    assert s.tools[0].velocity[0] == pytest.approx(-V_CUT)
    assert s.remesh.alpha == pytest.approx(1.6) and s.solver.max_step == pytest.approx(0.005)
    assert s.thermal.lumped_capacity and s.plasticity.hardening == "johnson_cook"
    assert copy.deepcopy(s.tools[0].tip)[1] == pytest.approx(0.4 - 0.1 + 0.05)


def _approx_equal(a, b, rel: float, path: str = "") -> None:
    """Two TOML-shaped values equal, floats to ``rel``."""
    if isinstance(a, dict):
        assert set(a) == set(b), path
        for k in a:
            _approx_equal(a[k], b[k], rel, f"{path}.{k}")
    elif isinstance(a, list):
        assert len(a) == len(b), path
        for i, (u, v) in enumerate(zip(a, b, strict=True)):
            _approx_equal(u, v, rel, f"{path}.{i}")
    elif isinstance(a, float):
        assert a == pytest.approx(b, rel=rel, abs=1e-15), path
    else:
        assert a == b, path


@pytest.mark.unit
@pytest.mark.parametrize("seed, case", sorted(SCENES))
def test_scene_files_are_the_cuts_they_state(seed, case):
    """Each scene file is the cut of its parameters (lengths in mm): the builder that the
    options of run_cutting.py go through rebuilds cut3d, seed2d and seed3d.toml value for value,
    to the last bit (so ``run_cutting.py --case 3d`` and ``pfemx run cut3d.toml`` run one scene),
    and cut2d.toml, which writes the rounded literals (dt 1.5e-6 s), to 1e-6. The geometry is
    the one stated: the tool's lowest point at y = H − d, its rake face 1 µm in front of x = L,
    the tip centre at W/2, 200 m/min, h/10 of travel per step, the travel in the end time."""
    name = SCENES[(seed, case)]
    p = PARAMETERS[name]
    s = pfemx.load_scene(Path(__file__).resolve().parents[1] / "demos" / "cutting_ti6al4v" / name)
    rebuilt = cut_scene(case, seed=seed, **{k: v for k, v in p.items() if k != "width" or case == "3d"})
    if name in ("cut2d.toml", "cut_plane.toml", "seed_plane.toml"):
        _approx_equal(s.raw, rebuilt.raw | {"title": s.title}, rel=1e-6)
    else:
        assert s == dataclasses.replace(rebuilt, sections=s.sections)
    h, tool = p["h"], s.tools[0]
    L, H, W = (*s.geometry.upper, 0.0)[:3]  # plane strain: the section, W = 0 (the tip at z = 0)
    assert (L, H) == (p["length"], p["height"])
    assert W == pytest.approx({"2d": h, "plane": 0.0}.get(case, p["width"] or 3 * h), rel=1e-12)
    assert tool.tip[1] - tool.radius == pytest.approx(H - p["depth"], rel=1e-12)
    assert tool.tip[0] - tool.radius == pytest.approx(L + 1e-3, rel=1e-12)
    assert tool.tip[2] == pytest.approx(0.5 * W, rel=1e-12) and tool.radius == p["radius"]
    assert -tool.velocity[0] == pytest.approx(200e3 / 60, rel=1e-6)  # mm/s
    assert s.time.dt * V_CUT == pytest.approx(0.1 * h, rel=1e-6) and s.time.dt_max == s.time.dt
    assert s.time.end * V_CUT == pytest.approx(p["travel"], rel=1e-9)
    assert s.solver.max_step == pytest.approx(0.1 * h, rel=1e-9)
    assert list(s.geometry.divisions) == [round(L / h), round(H / h), 1 if case == "2d" else round(W / h)][
        :s.geometry.dimension]
    assert ("slab" in s.regions) == (case == "2d")  # plane strain: u_z = 0 at every particle
    if case == "3d":  # the lattice jitter moves no point off a face of the box
        for pts, axis in _face_points(s):
            assert np.abs(s.geometry.transform[(axis + 1) % 3](0.0, pts) - pts[(axis + 1) % 3]).max() > 0.05 * h


def _face_points(s):
    """(points on a face of the scene's box, the face's normal axis) for each of its six faces,
    after asserting that the geometry's transform keeps them on that face."""
    L, H, W = s.geometry.upper
    rng = np.random.default_rng(0)
    out = []
    for axis, value in ((0, 0.0), (0, L), (1, 0.0), (1, H), (2, 0.0), (2, W)):
        pts = rng.uniform(0.0, 1.0, (3, 50)) * np.array([[L], [H], [W]])
        pts[axis] = value
        np.testing.assert_allclose(s.geometry.transform[axis](0.0, pts), value, atol=1e-15)
        out.append((pts, axis))
    return out


EDGE_LENGTHS = ("size_edge", "size_band", "size_far", "size_zone")  # mm; the other size keys have no unit


@pytest.mark.unit
def test_edge_scenes_are_their_uniform_cuts_with_one_size_field_in_units_of_d():
    """cut3d_edge.toml and seed3d_edge.toml are cut3d.toml and seed3d.toml (material, tool, walls,
    thermal, travel: value for value) with the same size field in units of the depth of cut d
    (d/8 at the edge; the seed's d is 6 × the coarse one), an initial lattice of h ≈ d/2 whose
    jitter stays on the faces, d/40 of travel per step and updates bounded by 0.1 h."""
    folder = Path(__file__).resolve().parents[1] / "demos" / "cutting_ti6al4v"
    sizes = {}
    for uniform, edge in (("cut3d.toml", "cut3d_edge.toml"), ("seed3d.toml", "seed3d_edge.toml")):
        u, s = (pfemx.load_scene(folder / n) for n in (uniform, edge))
        for key in set(u.raw) | set(s.raw):
            if key not in ("title", "geometry", "remesh", "time", "solver"):
                assert s.raw.get(key) == u.raw.get(key), (edge, key)
        assert s.raw["geometry"]["upper"] == u.raw["geometry"]["upper"]
        assert {k: v for k, v in s.raw["time"].items() if k not in ("dt", "dt_max")} == \
            {k: v for k, v in u.raw["time"].items() if k not in ("dt", "dt_max")}
        tool = s.tools[0]
        L, H, W = s.geometry.upper
        d = H - (tool.tip[1] - tool.radius)
        h = np.array([L, H, W]) / np.array(s.geometry.divisions)
        assert h == pytest.approx(0.5 * d, rel=0.12)
        assert s.time.dt * V_CUT == pytest.approx(d / 40, rel=1e-9) and s.time.dt_max == s.time.dt
        assert s.solver.max_step == pytest.approx(0.1 * 0.5 * d, rel=1e-9)
        remesh = s.raw["remesh"]
        assert remesh["size_edge"] == pytest.approx(d / 8, rel=1e-12)
        sizes[edge] = {k: (v / d if k in EDGE_LENGTHS else v) for k, v in remesh.items()}
        _face_points(s)
    assert sizes["seed3d_edge.toml"] == pytest.approx(sizes["cut3d_edge.toml"], rel=1e-12)


# ------------------------------------------------------------------------------ the pictures' kernels
def _cube_mesh(jitter: bool):
    """Delaunay tetrahedra of the unit cube [mm]: 300 random points plus the corners, or a 5³ lattice."""
    from scipy.spatial import Delaunay

    g = np.linspace(0.0, 1.0, 5)
    lattice = np.array(np.meshgrid(g, g, g, indexing="ij")).reshape(3, -1).T
    if jitter:
        corners = lattice[np.all((lattice == 0.0) | (lattice == 1.0), axis=1)]
        pts = np.vstack([corners, np.random.default_rng(1).uniform(0.0, 1.0, (300, 3))])
    else:
        pts = lattice
    return pts, Delaunay(pts).simplices


@pytest.mark.unit
@pytest.mark.parametrize("jitter", [True, False])
@pytest.mark.parametrize("axis, offset", [(2, 0.5), (2, 0.37), (0, 0.25), (1, 0.75)])
def test_plane_section_is_the_exact_cross_section_of_a_p1_field(jitter, axis, offset):
    """The section of the unit cube's tetrahedra by a plane is the unit square (area 1 to 1e-12:
    no gap, no overlap, also when the plane holds lattice faces: offsets 0.5, 0.25, 0.75 on the
    lattice), and a linear field, exact in P1, is exact on it."""
    pts, tets = _cube_mesh(jitter)
    f = 2.0 * pts[:, 0] - 3.0 * pts[:, 1] + 0.5 * pts[:, 2] + 1.0  # a linear field
    x, tri, v = plane_section(pts, tets, {"f": f}, axis=axis, offset=offset)
    np.testing.assert_array_equal(x[:, axis], offset)
    p = x[tri]
    area = 0.5 * np.abs(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])[:, axis]).sum()
    assert area == pytest.approx(1.0, rel=1e-12)
    np.testing.assert_allclose(v["f"], 2.0 * x[:, 0] - 3.0 * x[:, 1] + 0.5 * x[:, 2] + 1.0, atol=1e-13)
    assert len(np.unique(np.round(x, 12), axis=0)) == len(x)  # one point per cut edge


@pytest.mark.unit
def test_nodal_average_keeps_the_integral_and_the_bounds():
    """Lumped L² projection of a cell field: Σ m_i f_i = Σ V_c f_c with m_i = Σ V_c / 4, and
    min f_c ≤ f_i ≤ max f_c; a cell-wise constant field that is constant stays exact."""
    pts, tets = _cube_mesh(True)
    fc = np.random.default_rng(2).uniform(0.0, 5.0, len(tets))
    fi = nodal_average(pts, tets, fc)
    x = pts[tets]
    V = np.abs(np.linalg.det(x[:, 1:] - x[:, :1])) / 6.0
    m = np.bincount(tets.ravel(), weights=np.repeat(V / 4.0, 4), minlength=len(pts))
    assert V.sum() == pytest.approx(1.0, rel=1e-12)
    assert (m * fi).sum() == pytest.approx((V * fc).sum(), rel=1e-12)
    assert fc.min() <= fi.min() and fi.max() <= fc.max()
    np.testing.assert_allclose(nodal_average(pts, tets, np.full(len(tets), 3.5)), 3.5, rtol=1e-14)
    with pytest.raises(ValueError, match=r"cell_values: expected one value per tetrahedron"):
        nodal_average(pts, tets, fc[:-1])
    # triangles (a plane-strain body): areas and / 3
    from scipy.spatial import Delaunay

    p2 = np.c_[np.random.default_rng(4).uniform(0.0, 1.0, (30, 2)), np.zeros(30)]
    tri = Delaunay(p2[:, :2]).simplices
    f3 = np.random.default_rng(5).uniform(0.0, 5.0, len(tri))
    e1, e2 = p2[tri[:, 1]] - p2[tri[:, 0]], p2[tri[:, 2]] - p2[tri[:, 0]]
    A = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    m3 = np.bincount(tri.ravel(), weights=np.repeat(A / 3.0, 3), minlength=len(p2))
    f3i = nodal_average(p2, tri, f3)
    assert (m3 * f3i).sum() == pytest.approx((A * f3).sum(), rel=1e-12)
    assert f3.min() <= f3i.min() and f3i.max() <= f3.max()


@pytest.mark.unit
@pytest.mark.parametrize("rake", [0.0, 8.0, -5.0])
def test_tool_profile_lies_on_the_tool(rake):
    """The drawn outline is the tool's surface: every point at gap 0 (1e-12 mm), through the
    flank, tip and rake zones in this order, each face drawn as long as asked."""
    from pfemx.tools.geometry import Zone

    tool = dataclasses.replace(TOOL, rake_angle=rake)
    line = tool_profile(tool, length=0.2)
    proj = tool.closest_point(line)
    np.testing.assert_allclose(proj.gap, 0.0, atol=1e-12)
    assert [proj.zone[0], proj.zone[len(line) // 2], proj.zone[-1]] == [Zone.FLANK, Zone.TIP, Zone.RAKE]
    assert np.linalg.norm(line[-1] - line[-2]) == pytest.approx(0.2, rel=1e-12)
    assert np.linalg.norm(line[0] - line[1]) == pytest.approx(0.2, rel=1e-12)


# ------------------------------------------------------------------------------ hard cases (issue 6)
def test_cut_with_a_tip_ten_times_smaller_than_the_element(tmp_path):
    """Tip radius h/10 (0.005 mm at h 0.05 mm): the tip falls between particles, the contact is
    carried by the rake and flank faces and a few particles; the cut over 0.1 mm stays sound."""
    r = run_case("2d", tmp_path, h=0.05, depth=0.1, radius=0.005, travel=0.1, step=0.005)
    assert r["status"] == "completed", r["message"]
    assert np.all(r["J_min"] > 0.0) and r["penetration"].max() < 0.01 * r["h_min"]
    assert np.all(np.isfinite(r["Fc"])) and 100.0 < r["Fc"][-5:].mean() < 500.0
    assert r["theta_max"].max() < 1873.15


def _stiff(s, factor: float, continuation: tuple = ()):
    """The scene with the tool's penalty_factor and the solver's penalty continuation replaced."""
    import dataclasses

    return dataclasses.replace(s, tools=(dataclasses.replace(s.tools[0], penalty_factor=factor),),
                               solver=dataclasses.replace(s.solver, penalty_continuation=continuation))


def test_cut_with_a_penalty_hundred_times_the_default(coarse_cut):
    """κ = 1e5 E/h_min: 100 × the code's default penalty_factor (1000) and 10⁴ × the cutting
    scene's (10), on the regression's mesh over 0.15 mm. Without help the contact Newton cycles
    (the h 0.05 cut stopped at 0.04 mm of travel even with bounded updates and
    regeneration rollback); with the penalty continuation 1e-4 … 1e-1 every step converges.
    Physics, against the default-penalty regression run over the same travel: the penetration
    falls as 1/κ, and the cutting force, its level and its step-to-step oscillation (no chatter)
    are those of the soft penalty: the force does not depend on κ once the penetration is small
    against h (measured: 247.2 against 250.9 N/mm, std 14.9 against 14.1 N/mm, penetration
    ratio 8.5e-5, 60 steps, 0 cutbacks)."""
    base = cut_scene("2d", h=0.025, depth=0.1, radius=0.05, travel=0.15, step=0.0025, length=0.6, height=0.25)
    stiff = pfemx.run(_stiff(base, 1e5, (1e-4, 1e-3, 1e-2, 1e-1)), None, progress=False)
    assert stiff.summary["status"] == "completed", stiff.summary["message"]
    assert stiff.summary["penalty_continuations"] > 0
    assert stiff.summary["cutbacks"] <= 0.1 * stiff.summary["steps"]
    assert np.all(stiff.history["J_min"] > 0.0)
    soft = coarse_cut["history"]
    windows = []
    for h in (soft, stiff.history):
        t = V_CUT * h["time"]
        windows.append(((t > 0.05) & (t <= 0.15 + 1e-9), t <= 0.15 + 1e-9))
    (m0, upto0), (m1, upto1) = windows
    ratio = stiff.history["penetration_max"][upto1].max() / soft["penetration_max"][upto0].max()
    assert 1e-4 / 3 < ratio < 3e-4  # penalty law: penetration = pressure / κ
    F0, F1 = soft["Fc_tool"][m0] / 0.025, stiff.history["Fc_tool"][m1] / 0.025
    assert F1.mean() == pytest.approx(F0.mean(), rel=0.05)
    assert F1.std() < 1.5 * F0.std()


def test_penalty_continuation_keeps_the_converged_answer(monkeypatch):
    """A failed solve retried by continuation (κ/100, κ/10, κ) ends at the state the direct solve
    reaches, with the penalty back at κ: a pressed block whose first solve is made to fail."""
    from test_contact_wall import _pressed_block

    from pfemx.solver import StepSolver

    d = _pressed_block(1e4)
    direct = pfemx.run(scene(d), progress=False)
    d["solver"]["penalty_continuation"] = [0.01, 0.1]
    solve, calls = StepSolver.solve, []

    def first_fails(self):
        calls.append(1)
        res = solve(self)
        return res if len(calls) > 1 else type(res)(False, -5, res.iterations, res.residuals, 0)

    monkeypatch.setattr(StepSolver, "solve", first_fails)
    cont = pfemx.run(scene(d), progress=False)
    assert cont.completed and cont.summary["penalty_continuations"] == cont.summary["steps"] == 2
    assert len(calls) == 1 + 3 + 3  # failed, then κ/100, κ/10, κ in step 1; soft first in step 2
    for k in ("F_floor", "c00_uz", "top_uz", "penetration_max"):
        np.testing.assert_allclose(cont.history[k], direct.history[k], rtol=1e-8)


@pytest.mark.unit
@pytest.mark.parametrize("value, message", [(0.5, "expected a list"), ([0.1, 0.01], "increase"),
                                            ([0.0, 0.5], r"\(0, 1\)"), ([0.5, 1.0], r"\(0, 1\)"),
                                            (["a"], "expected a list")])
def test_penalty_continuation_must_be_increasing_factors_below_one(value, message):
    d = uniaxial("u-p", 1.1)
    d["solver"] = {"penalty_continuation": value}
    with pytest.raises(SceneError, match=r"solver\.penalty_continuation.*" + message):
        scene(d)
