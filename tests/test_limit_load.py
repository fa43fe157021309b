"""Load factor and limit loads: the history columns of the prescribed values, the current stiffness
parameter of the surface loads' path (pfemx.solver.limit), status "limit reached" (exit 5) for a
load-controlled run that meets a limit load, and the displacement-controlled recipe whose reaction
plateaus at it. The limit problem: a thick-walled cylinder (inner radius a, outer b) in plane strain
under bore pressure, elastic–perfectly plastic (J2, small strain), whose limit pressure is
p_L = (2/√3) σ_y ln(b/a) (Hill, The Mathematical Theory of Plasticity, 1950, ch. V).
Lengths in mm, stresses and pressures in MPa, forces in N, times in s."""

from __future__ import annotations

import copy
import json
import math

import numpy as np
import pytest
from launch import run_mpi
from scenes import BLOCK, RING_A, RING_B, RING_L, ring, scene, write_ring

import pfemx
from pfemx.cli import exit_code, main
from pfemx.io.history import read_history
from pfemx.io.rundir import check_results
from pfemx.scene import SceneError
from pfemx.solver.limit import stiffness_parameter

SIGMA_Y = 1.0  # MPa
P_LIMIT = 2.0 / math.sqrt(3.0) * SIGMA_Y * math.log(RING_B / RING_A)  # Hill, plane strain [MPa]


# ---------------------------------------------------------------------------------------- the kernel
@pytest.mark.unit
def test_a_linear_path_has_the_stiffness_parameter_one():
    rng = np.random.default_rng(0)
    k_max = 0.0
    for _ in range(5):
        dd = rng.uniform(0.1, 1.0, 3)
        S, k_max = stiffness_parameter(2.5 * dd, dd, k_max)  # ΔP = 2.5 Δδ: the same stiffness every step
        assert S == pytest.approx(1.0, abs=1e-14)
    assert k_max == pytest.approx(2.5, rel=1e-14)


@pytest.mark.unit
def test_the_stiffness_parameter_of_a_saturating_path_is_the_secant_ratio():
    """P(δ) = P_L (1 − e^(−δ/δ₀)): each step's S is its secant slope over the first (stiffest) one's,
    it falls below the threshold as P nears P_L, and a perturbation of the inputs by 1e-12 in their
    last digits does not change that decision (the values are far from the threshold there)."""
    PL, d0 = 3.0, 0.2
    delta = np.linspace(0.0, 3.0, 31)
    P = PL * (1.0 - np.exp(-delta / d0))
    secant = np.diff(P) / np.diff(delta)
    k_max, S = 0.0, []
    for i in range(30):
        s, k_max = stiffness_parameter([P[i + 1] - P[i]], [delta[i + 1] - delta[i]], k_max)
        S.append(s)
    assert np.allclose(S, secant / secant[0], rtol=1e-12)
    assert np.all(np.diff(S) < 0)
    rng = np.random.default_rng(1)
    k_max, flipped = 0.0, []
    for i in range(30):
        noise = 1.0 + 1e-12 * rng.standard_normal(2)
        s, k_max = stiffness_parameter([(P[i + 1] - P[i]) * noise[0]], [(delta[i + 1] - delta[i]) * noise[1]], k_max)
        flipped.append((s < 0.01) != (S[i] < 0.01))
    assert not any(flipped)
    assert S[-1] < 1e-4  # the last step, at P = P_L (1 − e^(−15))


@pytest.mark.unit
def test_steps_that_tell_nothing_give_nan_and_a_softening_step_a_negative_parameter():
    assert math.isnan(stiffness_parameter([0.0], [1.0], 2.0)[0])  # no load change
    assert math.isnan(stiffness_parameter([1.0], [0.0], 2.0)[0])  # no motion
    assert stiffness_parameter([1.0], [0.0], 2.0)[1] == 2.0
    S, k = stiffness_parameter([-0.1], [1.0], 2.0)  # the load falls while the body moves on: past a limit
    assert S == pytest.approx(-0.05) and k == 2.0
    # two loads: the change of the first does no work on the motion conjugate to the second
    assert stiffness_parameter([1.0, 0.0], [0.0, 5.0], 1.0)[0] == 0.0


@pytest.mark.unit
@pytest.mark.parametrize(("value", "message"), [(1.5, "must be < 1"), (-0.1, "must be >= 0"),
                                                ("x", "expected a number")])
def test_a_bad_limit_stiffness_is_one_line_naming_the_key(value, message):
    d = copy.deepcopy(BLOCK)
    d["time"]["limit_stiffness"] = value
    with pytest.raises(SceneError, match=message) as e:
        scene(d)
    assert e.value.key == "time.limit_stiffness" and "\n" not in str(e.value)


@pytest.mark.unit
def test_limit_reached_has_its_own_exit_code_and_is_a_finished_run(tmp_path):
    assert [exit_code({"status": s}) for s in ("completed", "limit reached", "failed")] == [0, 5, 3]
    (tmp_path / "summary.json").write_text(json.dumps({"status": "limit reached"}))
    (tmp_path / "history.csv").write_text("step,time\n1,0.5\n")
    assert check_results(tmp_path) is None  # a study may reuse it


# ---------------------------------------------------------------------------------------- the columns
def test_prescribed_values_are_columns_equal_to_their_expressions_at_the_row_time():
    """Each displacement, velocity, traction and pressure given as a function of t is a column equal
    to that function at the row's time; clamps (the number 0), symmetry conditions and functions of
    x, y, z get none."""
    d = copy.deepcopy(BLOCK)
    d["regions"] |= {"y1": {"plane": {"axis": "y", "value": 1.0}}, "z1": {"plane": {"axis": "z", "value": 1.0}}}
    d["material"] = {"law": "linear_elastic", "E": 1000.0, "nu": 0.3}
    d["formulation"] = {"type": "u", "kinematics": "linear"}
    table = {"t": [0.0, 0.5, 1.0], "value": [0.0, 2.0, 1.0]}
    d["bc"] = [{"region": "x0", "type": "symmetry"}, {"region": "y0", "type": "symmetry"},
               {"region": "z0", "type": "symmetry"},
               {"region": "x1", "type": "displacement", "ux": "0.1*t + 0.05*t**2", "uy": 0.0, "uz": "0.01*t*y"},
               {"region": "y1", "type": "velocity", "vy": "0.02*cos(3*t)"},
               {"region": "z1", "type": "pressure", "value": table},
               {"region": "z1", "type": "traction", "value": ["0.5*t", 0.0, "-0.25*sin(t)"]}]
    d["time"] = {"end": 1.0, "dt": 0.3}
    r = pfemx.run(scene(d), None, progress=False)
    assert r.completed
    t = r.history["time"]
    assert len(t) == 4 and t[-1] == 1.0
    expected = {"ux_x1": 0.1 * t + 0.05 * t**2, "vy_y1": 0.02 * np.cos(3 * t), "p_z1": np.interp(t, *table.values()),
                "tx_z1": 0.5 * t, "ty_z1": 0.0 * t, "tz_z1": -0.25 * np.sin(t)}
    for name, values in expected.items():
        assert r.history[name] == pytest.approx(values, rel=1e-14, abs=1e-300), name
    columns = set(r.history)
    assert not {"uy_x1", "uz_x1", "ux_x0", "uy_y0", "uz_z0"} & columns
    # the resultant of the pressure and the traction on the unit face z = 1 (outward normal +z)
    assert r.history["load_z1_z"] == pytest.approx(-r.history["p_z1"] + r.history["tz_z1"], rel=1e-12, abs=1e-15)
    assert r.history["load_z1_x"] == pytest.approx(r.history["tx_z1"], rel=1e-12)


# ---------------------------------------------------------------------------------------- the limit
def _plastic_ring(tmp_path, bore: dict, **time) -> str:
    """The quarter ring, u–p (no volumetric locking of the isochoric plastic flow), J2 without
    hardening; ``bore`` the bore's condition (besides its region)."""
    d = ring(size=1.0)
    d["formulation"] = {"type": "u-p", "kinematics": "linear"}
    d["plasticity"] = {"hardening": "linear", "sigma_y": SIGMA_Y}
    d["bc"].append({"region": "bore", **bore})
    d["time"] = {"end": 1.0, **time}
    # near the limit MUMPS's pivoting outgrows its default workspace estimate (FACTOR_OUTMEMORY)
    d["solver"] = {"max_it": 12, "petsc": {"mat_mumps_icntl_14": 200}}
    d["output"] = {"fields": False, "reactions": ["bore"], "probes": {"bore": [RING_A, 0.0, RING_L / 2]}}
    return str(write_ring(tmp_path, d))


def test_pressure_control_ends_limit_reached_at_hills_limit_pressure(tmp_path):
    """The bore pressure rises to 1.2 p_L: the run stops when no step converges and says "limit
    reached" (exit 5), with the load factor and the pressure of its last converged step within 3 %
    of p_L; there the stiffness parameter is far below the threshold while the elastic steps have
    S = 1 (a linear response), and the bore has moved by many times its elastic displacement."""
    f = _plastic_ring(tmp_path, {"type": "pressure", "value": f"{1.2 * P_LIMIT}*t"},
                      dt=0.1, dt_min=2.5e-4, max_cutbacks=12)
    assert main(["run", f, "--out", str(tmp_path / "out"), "--quiet"]) == 5
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["status"] == "limit reached" and "limit load reached" in summary["message"]
    lim = summary["limit"]
    p = lim["loads"]["p_bore"]
    assert p == pytest.approx(P_LIMIT, rel=0.03)
    assert p == pytest.approx(1.2 * P_LIMIT * lim["load_factor"], rel=1e-12)
    assert lim["time"] == summary["time_reached"] == summary["final"]["time"]
    assert lim["stiffness_parameter"] < 1e-3 < lim["limit_stiffness"]
    # the resultant of p on the quarter bore: p a L in x and in y (exact for the faceted bore too)
    assert lim["loads"]["load_bore_x"] == pytest.approx(p * RING_A * RING_L, rel=2e-3)
    h = read_history(tmp_path / "out" / "history.csv")
    elastic = h["p_bore"] < 0.4 * P_LIMIT  # first yield at the bore: p ≈ 0.54 p_L for b/a = 2
    assert elastic.sum() >= 3 and h["stiffness_parameter"][elastic] == pytest.approx(1.0, abs=1e-9)
    assert h["bore_ux"][-1] > 20 * h["bore_ux"][0] / h["p_bore"][0] * p
    # time.limit_stiffness = 0 turns the detection off: continued from the checkpoint at the limit,
    # the run fails there
    assert main(["run", f, "--out", str(tmp_path / "out"), "--quiet", "--restart",
                 "--set", "time.limit_stiffness=0"]) == 3
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["status"] == "failed"


def test_a_failure_far_from_a_limit_still_fails(tmp_path):
    """One Newton iteration per step solves the elastic steps exactly but no plastic one: the run
    runs out of cutbacks with the stiffness parameter near 1, far from a limit: "failed", exit 3."""
    f = _plastic_ring(tmp_path, {"type": "pressure", "value": f"{1.2 * P_LIMIT}*t"}, dt=0.1, max_cutbacks=2)
    d = pfemx.load_scene(f).replace(**{"solver.max_it": 1})
    r = pfemx.run(d, tmp_path / "out", progress=False)
    assert r.summary["status"] == "failed" and r.summary["limit"] is None
    assert exit_code(r.summary) == 3
    assert r.history["stiffness_parameter"][-1] > 0.5
    assert r.history["p_bore"][-1] < 0.8 * P_LIMIT


def test_displacement_control_gives_a_reaction_plateau_at_hills_limit_pressure(tmp_path):
    """The recipe of docs/scenes.md: the bore's radial displacement prescribed, u = δ(t) X/a; the
    reaction of the bore, R_x = R_y = p a L for the quarter, rises and levels off at p_L a L (within
    3 %), its last increment a small fraction of a % while the displacement grew by a quarter."""
    c = 0.04 / RING_A  # δ(1) = 0.04 mm, about five times the bore's displacement at the limit
    f = _plastic_ring(tmp_path, {"type": "displacement", "ux": f"{c}*t*x", "uy": f"{c}*t*y"}, dt=0.2)
    r = pfemx.run(pfemx.load_scene(f), None, progress=False)
    assert r.completed and r.summary["limit"] is None
    for c in "xy":
        R = r.history[f"R_bore_{c}"] / (RING_A * RING_L)  # the bore pressure the reaction stands for [MPa]
        assert R[-1] == pytest.approx(P_LIMIT, rel=0.03)
        assert abs(R[-1] - R[-2]) < 2e-3 * R[-1]
        assert R[0] < 0.9 * R[-1]  # it rose to the plateau


def test_a_restart_carries_the_load_path(tmp_path):
    """The stiffness parameter needs the previous step's loads and the stiffest step so far: a run
    stopped at t = 0.5 and continued to 1 from its checkpoint gives the uninterrupted run's values
    (a linear elastic ring: S = 1 at every step; the loads of t = 0, not 0.5, would make the
    step after the restart look 6 times stiffer and every later one 1/6 as stiff)."""
    d = ring(size=1.5)
    d["bc"].append({"region": "bore", "type": "pressure", "value": "0.1*t"})
    d["time"] = {"end": 0.5, "dt": 0.1}
    d["output"] = {"fields": False}
    f = write_ring(tmp_path, d)
    first = pfemx.load_scene(f)
    pfemx.run(first, tmp_path / "out", progress=False)
    longer = first.replace(**{"time.end": 1.0})
    r = pfemx.run(longer, tmp_path / "out", progress=False, restart=True)
    whole = pfemx.run(longer, None, progress=False)
    assert r.completed and len(r.history["time"]) == 10
    assert r.history["stiffness_parameter"] == pytest.approx(1.0, abs=1e-9)
    assert r.history["stiffness_parameter"] == pytest.approx(whole.history["stiffness_parameter"], abs=1e-12)
    assert r.history["p_bore"] == pytest.approx(0.1 * r.history["time"], rel=1e-14)


@pytest.mark.unit
def test_a_study_takes_the_quantities_of_a_run_at_a_limit_load(tmp_path):
    """The limit pressure is a run's answer: a study reads it from a "limit reached" run's history
    as from a completed one's, and from a failed one reads nothing."""
    from pfemx.study import Run, _table, parse_study_table

    spec = parse_study_table({"quantity": [{"name": "pL", "kind": "history_final", "column": "p_bore",
                                            "reference": P_LIMIT, "source": "Hill 1950, plane strain"}]})
    runs = []
    for name, status in (("a", "limit reached"), ("b", "failed")):
        d = tmp_path / "runs" / name
        d.mkdir(parents=True)
        (d / "summary.json").write_text(json.dumps({"status": status, "wall_time": 1.0}))
        (d / "history.csv").write_text("step,time,p_bore\n1,0.5,0.4\n2,0.84,0.8076\n")
        runs.append(Run({}, None, name))
    limit, failed = _table(runs, spec, tmp_path, set()).rows
    assert limit["pL"] == 0.8076 and limit["pL_error"] == pytest.approx(abs(0.8076 - P_LIMIT) / P_LIMIT, rel=1e-12)
    assert math.isnan(failed["pL"])


# ---------------------------------------------------------------------------------------- arc length
def test_arc_length_on_a_linear_problem_takes_the_load_steps_and_lands_on_the_end(tmp_path):
    """Linear elasticity: the tangent is the secant, so every arc ‖Δu‖ = Δs (the arc of the first load
    step time.dt) is a load step of time.dt; the run ends on time.end with the whole load, and the
    bore's displacement is proportional to the pressure (Lamé) at every step."""
    d = ring(size=1.5)
    d["bc"].append({"region": "bore", "type": "pressure", "value": "0.1*t"})
    d["time"] = {"end": 1.0, "dt": 0.25, "control": "arc_length"}
    d["output"] = {"fields": False, "probes": {"bore": [RING_A, 0.0, RING_L / 2]}}
    r = pfemx.run(pfemx.load_scene(write_ring(tmp_path, d)), None, progress=False)
    assert r.completed and r.summary["limit"] is None
    assert r.history["time"] == pytest.approx([0.25, 0.5, 0.75, 1.0], abs=1e-9)
    assert r.history["time"][-1] == 1.0 and r.history["p_bore"][-1] == pytest.approx(0.1, rel=1e-15)
    compliance = r.history["bore_ux"] / r.history["p_bore"]
    assert compliance == pytest.approx(compliance[0], rel=1e-9)


def test_arc_length_follows_the_path_to_hills_limit_with_converged_steps(tmp_path):
    """Arc-length control on the elastic–perfectly plastic ring: the steps keep converging while the
    load factor levels off (its last increment a few % of the first, the bore's displacement
    increment not shrinking), and the run ends "limit reached" (exit 5) within 3 % of p_L."""
    f = _plastic_ring(tmp_path, {"type": "pressure", "value": f"{1.2 * P_LIMIT}*t"}, dt=0.1,
                      control="arc_length")
    assert main(["run", f, "--out", str(tmp_path / "out"), "--quiet"]) == 5
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["status"] == "limit reached" and "arc-length" in summary["message"]
    lim = summary["limit"]
    assert lim["loads"]["p_bore"] == pytest.approx(P_LIMIT, rel=0.03)
    assert lim["loads"]["p_bore"] == pytest.approx(1.2 * P_LIMIT * lim["load_factor"], rel=1e-12)
    h = read_history(tmp_path / "out" / "history.csv")
    dlam, du = np.diff(h["time"]), np.diff(h["bore_ux"])
    assert dlam[-1] < 0.1 * dlam[0] and du[-1] > 0.5 * du[0]
    assert h["stiffness_parameter"][-1] < lim["limit_stiffness"] <= h["stiffness_parameter"][-2]


@pytest.mark.unit
@pytest.mark.parametrize(("change", "key", "message"), [
    ({"bc": [{"region": "x1", "type": "displacement", "ux": "0.1*t"}]}, "bc[0].ux", "must be the number 0"),
    ({"bc": [{"region": "x1", "type": "pressure", "value": "t*t"}]}, "bc[0].value", "proportional to t - time.start"),
    ({"bc": [{"region": "x0", "type": "symmetry"}]}, "time.control", "the scene has none"),
    ({"dynamics": {}}, "time.control", r"\[dynamics\] is not supported"),
    ({"time": {"end": 1.0, "dt": 0.5, "control": "arc_length", "limit_stiffness": 0.0}}, "time.limit_stiffness",
     "must be > 0"),
    ({"time": {"end": 1.0, "dt": 0.5, "control": "arcs"}}, "time.control", "expected one of"),
])
def test_arc_length_refuses_what_it_cannot_scale(change, key, message):
    d = copy.deepcopy(BLOCK)
    d["material"]["density"] = 1e-9
    d["time"] = {"end": 1.0, "dt": 0.5, "control": "arc_length"}
    d["bc"] = [{"region": "x1", "type": "pressure", "value": "2*t"}]
    d.update(copy.deepcopy(change))
    with pytest.raises(SceneError, match=message) as e:
        scene(d)
    assert e.value.key == key and "\n" not in str(e.value)


def test_a_constant_load_has_no_load_path(tmp_path):
    """A pressure given as a number acts in full from time.start: no step changes it, so no step
    has a stiffness parameter (empty cells, NaN in the arrays, none in summary.json's last row)."""
    d = ring(size=1.5)
    d["bc"].append({"region": "bore", "type": "pressure", "value": 0.05})
    d["time"] = {"end": 1.0, "dt": 0.5}
    d["output"] = {"fields": False}
    r = pfemx.run(pfemx.load_scene(write_ring(tmp_path, d)), tmp_path / "out", progress=False)
    assert r.completed and np.all(r.history["p_bore"] == 0.05)
    assert np.all(np.isnan(r.history["stiffness_parameter"])) and "stiffness_parameter" not in r.summary["final"]
    assert json.loads((tmp_path / "out" / "summary.json").read_text(), parse_constant=pytest.fail)["limit"] is None


@pytest.mark.mpi
def test_arc_length_on_two_ranks_gives_the_serial_limit(tmp_path):
    """The arc's dot products and the bordered solves are global: on 2 ranks the run takes the same
    steps to the same limit (solver tolerance)."""
    f = _plastic_ring(tmp_path, {"type": "pressure", "value": f"{1.2 * P_LIMIT}*t"}, dt=0.1,
                      control="arc_length")
    assert main(["run", f, "--out", str(tmp_path / "serial"), "--quiet"]) == 5
    code = ("import sys, pfemx; r = pfemx.run(pfemx.load_scene(sys.argv[1]), sys.argv[2], progress=False); "
            "sys.exit(0 if r.limit_reached else 1)")
    run_mpi(2, ["-c", code, f, str(tmp_path / "np2")])
    s1, s2 = (json.loads((tmp_path / k / "summary.json").read_text()) for k in ("serial", "np2"))
    assert s2["ranks"] == 2 and s2["status"] == "limit reached" and s2["steps"] == s1["steps"]
    assert s2["limit"]["load_factor"] == pytest.approx(s1["limit"]["load_factor"], rel=1e-8)
    h1, h2 = (read_history(tmp_path / k / "history.csv") for k in ("serial", "np2"))
    np.testing.assert_allclose(h2["bore_ux"], h1["bore_ux"], rtol=1e-8)


def test_an_arc_length_run_restarts_on_its_arc(tmp_path):
    """A restart continues on the run's path: stopped early by a loose bound (limit_stiffness = 0.5)
    and continued with the default one from its checkpoint (step control, arc, last increment), the
    run takes the uninterrupted run's steps to the same limit (round-off: the restart rebuilds the
    mesh from the checkpoint's cloud)."""
    f = _plastic_ring(tmp_path, {"type": "pressure", "value": f"{1.2 * P_LIMIT}*t"}, dt=0.1,
                      control="arc_length")
    whole = pfemx.run(pfemx.load_scene(f), None, progress=False)
    early = pfemx.run(pfemx.load_scene(f).replace(**{"time.limit_stiffness": 0.5}), tmp_path / "out", progress=False)
    assert early.limit_reached and len(early.history["time"]) < len(whole.history["time"]) - 5
    r = pfemx.run(pfemx.load_scene(f), tmp_path / "out", progress=False, restart=True)
    assert r.limit_reached and len(r.history["time"]) == len(whole.history["time"])
    for c in ("time", "bore_ux", "p_bore"):
        np.testing.assert_allclose(r.history[c], whole.history[c], rtol=1e-8, err_msg=c)
