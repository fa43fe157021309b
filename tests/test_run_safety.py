"""Runs that never lose work or lie: the output folder (lock, refusal, overwrite, scene.toml,
run.json, the "running" summary), exit codes, errors on one MPI rank, SIGINT/SIGTERM, the
study cache's check of its entries, and the early checks of probes and output options.

The first part is pure Python; the runs are a 10-element bar (tests/scenes.py, BAR_TOML).
"""

from __future__ import annotations

import errno
import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest
from launch import mpiexec
from scenes import BAR_TOML

from pfemx.cli import main
from pfemx.interrupt import Interrupted, InterruptedNow, StopOnSignal
from pfemx.io.rundir import LOCK_NAME, OutputError, RunLock, check_out_path, check_results
from pfemx.parallel import collective
from pfemx.scene import scene_from_text
from pfemx.scene.errors import printable

ROOT = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""), OMP_NUM_THREADS="1")


def _bar(tmp_path: Path, text: str = BAR_TOML, name: str = "bar.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def _summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


def _whole_rows(path: Path) -> list[list[str]]:
    """Rows of a history.csv, asserting every one is whole (ended, as many fields as the header)."""
    text = path.read_text()
    assert text.endswith("\n")
    rows = [r.split(",") for r in text.splitlines()]
    assert rows[0][0] == "step" and all(len(r) == len(rows[0]) for r in rows)
    return rows


# ---------------------------------------------------------------------------- pure Python
def test_collective_on_one_process_runs_the_function():
    assert collective(None, lambda a, b=1: a + b, 2, b=3) == 5
    with pytest.raises(KeyError, match="k"):
        collective(None, lambda: {}["k"])


def test_lock_names_its_holder_and_a_dead_holder_is_taken_over(tmp_path):
    first = RunLock(tmp_path)
    first.acquire()
    assert (tmp_path / LOCK_NAME).read_text().split() == [str(os.getpid()), socket.gethostname()]
    with pytest.raises(OutputError, match=f"pid {os.getpid()} on {socket.gethostname()}"):
        RunLock(tmp_path).acquire()
    first.release()
    assert not (tmp_path / LOCK_NAME).exists()
    # a killed run's lock: its pid is gone on this host
    (tmp_path / LOCK_NAME).write_text(f"{_dead_pid()} {socket.gethostname()}\n")
    lock = RunLock(tmp_path)
    lock.acquire()
    assert lock.held and (tmp_path / LOCK_NAME).read_text().split()[0] == str(os.getpid())
    lock.release()
    # another host's lock cannot be checked: respected
    (tmp_path / LOCK_NAME).write_text(f"{_dead_pid()} some-other-host\n")
    with pytest.raises(OutputError, match="on some-other-host"):
        RunLock(tmp_path).acquire()


def test_output_path_checks(tmp_path):
    for bad in ("", "  ", None):
        with pytest.raises(OutputError, match="empty"):
            check_out_path(bad)
    (tmp_path / "f").write_text("x")
    with pytest.raises(OutputError, match="is a file"):
        check_out_path(tmp_path / "f")
    assert check_out_path(tmp_path / "new") == tmp_path / "new"


def test_check_results_finds_torn_entries(tmp_path):
    (tmp_path / "summary.json").write_text(json.dumps({"status": "completed"}))
    (tmp_path / "history.csv").write_text("step,time,u\n1,0.5,0.25\n2,1.0,\n")
    assert check_results(tmp_path) is None
    (tmp_path / "history.csv").write_text("step,time,u\n1,0.5,0.25\n2,1.0")  # killed mid-row
    assert "ends inside a row" in check_results(tmp_path)
    (tmp_path / "history.csv").write_text("step,time,u\n1,0.5\n")
    assert "line 2 has 2 of 3 columns" in check_results(tmp_path)
    (tmp_path / "history.csv").write_text("")
    assert "ends inside a row" in check_results(tmp_path)
    (tmp_path / "history.csv").write_text("1,0.5,0.25\n")
    assert "no header" in check_results(tmp_path)
    (tmp_path / "summary.json").write_text('{"status": "comp')
    assert "summary.json unreadable" in check_results(tmp_path)
    for status in ("running", "interrupted", None):
        (tmp_path / "summary.json").write_text(json.dumps({"status": status}))
        assert "status" in check_results(tmp_path)


def test_signals_set_a_flag_inside_the_block_and_handlers_are_restored():
    before = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    with StopOnSignal() as stop:
        stop.check()  # nothing yet
        os.kill(os.getpid(), signal.SIGTERM)  # would end the test process outside the block
        with pytest.raises(Interrupted, match="SIGTERM") as e:
            stop.check()
        assert e.value.exit_code == 143 and stop.requested() == signal.SIGTERM
        with pytest.raises(InterruptedNow, match="SIGTERM"):  # a second signal: at once; the first decides
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(5)
    assert (signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)) == before
    assert Interrupted(signal.SIGINT).exit_code == 130


def test_control_characters_are_escaped():
    assert printable("bar\x1b[2J\nend\tok é") == "bar\\x1b[2J\\nend\\tok é"


def test_scene_replace_keeps_raw_for_scene_toml():
    s = scene_from_text(BAR_TOML).replace(**{"material.E": 70.0, "bc.1.ux": "0.5*t"})
    assert s.raw["material"]["E"] == 70.0 and s.raw["bc"][1]["ux"] == "0.5*t" and s.material.E == 70.0


def test_cli_refuses_an_empty_or_file_out_before_reading_the_scene(tmp_path, capsys):
    (tmp_path / "f").write_text("x")
    for out, msg in (("", "empty"), (str(tmp_path / "f"), "is a file")):
        assert main(["run", str(tmp_path / "missing.toml"), "--out", out]) == 2
        err = capsys.readouterr().err
        assert msg in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_a_torn_study_entry_is_run_again_with_a_warning(tmp_path):
    import pfemx

    calls = []

    def fake(run_dir: Path, s) -> int:
        calls.append(run_dir.name)
        (run_dir / "history.csv").write_text(f"step,time,tip_uy\n1,1.0,{s.material.E!r}\n")
        (run_dir / "summary.json").write_text(json.dumps({"status": "completed", "steps": 1, "wall_time": 0.1}))
        return 0

    base = scene_from_text(BAR_TOML)
    vary = {"material.E": [50.0, 100.0, 200.0]}
    t1 = pfemx.study(base, vary, tmp_path, runner=fake, progress=False)
    assert len(calls) == 3 and t1.executed == 3
    runs = [r["run"] for r in t1.rows]
    (tmp_path / "runs" / runs[0] / "history.csv").write_text("step,time,tip_uy\n1,1.0,5")  # killed mid-row
    (tmp_path / "runs" / runs[1] / "summary.json").write_text("{")  # a half-written summary
    with pytest.warns(UserWarning, match="is not whole") as w:
        t2 = pfemx.study(base, vary, tmp_path, runner=fake, progress=False)
    assert len(w) == 2 and sorted(calls[3:]) == sorted(runs[:2]) and t2.executed == 2
    assert all(r["status"] == "completed" for r in t2.rows)


# ---------------------------------------------------------------------------- runs (DOLFINx)
def test_a_second_run_into_results_is_refused_and_overwrite_replaces_them(tmp_path, capsys):
    out = tmp_path / "d"
    assert main(["run", str(_bar(tmp_path)), "--out", str(out), "--quiet"]) == 0
    first = (out / "history.csv").read_text()
    bad = _bar(tmp_path, BAR_TOML.replace('ux = "1.0*t"', 'ux = "-12.0*t"'), "bad.toml")
    assert main(["run", str(bad), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "holds another run's results" in err and "--overwrite" in err and "Traceback" not in err
    assert _summary(out)["status"] == "completed" and (out / "history.csv").read_text() == first
    (out / "notes.txt").write_text("mine")
    assert main(["run", str(bad), "--out", str(out), "--quiet", "--overwrite"]) == 3
    s = _summary(out)
    assert s["status"] == "failed" and s["steps"] == len(_whole_rows(out / "history.csv")) - 1
    assert (out / "notes.txt").read_text() == "mine" and not (out / LOCK_NAME).exists()
    assert tomllib.loads((out / "scene.toml").read_text())["bc"][1]["ux"] == "-12.0*t"


def test_a_scene_file_in_the_output_folder_is_never_replaced(tmp_path):
    here = _bar(tmp_path, "# my notes\n" + BAR_TOML, "scene.toml")
    assert main(["run", str(here), "--out", str(tmp_path), "--quiet", "--set", "material.E=70.0"]) == 0
    assert here.read_text() == "# my notes\n" + BAR_TOML
    assert main(["run", str(here), "--out", str(tmp_path), "--quiet", "--overwrite"]) == 0
    assert here.read_text() == "# my notes\n" + BAR_TOML and _summary(tmp_path)["status"] == "completed"


def test_a_crash_leaves_a_failed_summary_not_the_old_one(tmp_path, monkeypatch):
    import pfemx
    import pfemx.simulation as sim

    out = tmp_path / "d"
    s = scene_from_text(BAR_TOML)
    assert pfemx.run(s, out, progress=False).completed
    seen = {}

    def crash(scene, folder, comm, progress, stop, restart):
        seen["summary"] = _summary(folder.out)
        seen["files"] = sorted(p.name for p in folder.out.iterdir())
        raise RuntimeError("boom")

    monkeypatch.setattr(sim, "_run", crash)
    with pytest.raises(RuntimeError, match="boom"):
        pfemx.run(s.replace(**{"material.E": 70.0}), out, progress=False, overwrite=True)
    # at the start: the old results gone, the resolved scene and the environment written
    assert seen["summary"]["status"] == "running" and seen["summary"]["ranks"] == 1
    assert seen["files"] == [LOCK_NAME, "run.json", "scene.toml", "summary.json"]
    s = _summary(out)
    assert s["status"] == "failed" and s["message"] == "RuntimeError: boom"
    assert not (out / "history.csv").exists() and not (out / "fields").exists() and not (out / LOCK_NAME).exists()
    assert tomllib.loads((out / "scene.toml").read_text())["material"]["E"] == 70.0
    env = json.loads((out / "run.json").read_text())
    assert env["ranks"] == 1 and env["host"] == socket.gethostname() and env["pfemx"] == pfemx.__version__
    assert all(env[k] for k in ("dolfinx", "petsc", "numpy", "python", "command"))


def test_a_locked_folder_is_refused_naming_the_holder(tmp_path, capsys):
    out = tmp_path / "d"
    out.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        (out / LOCK_NAME).write_text(f"{holder.pid} {socket.gethostname()}\n")
        assert main(["run", str(_bar(tmp_path)), "--out", str(out), "--quiet"]) == 2
        err = capsys.readouterr().err
        assert f"pid {holder.pid} on {socket.gethostname()}" in err and len(err.strip().splitlines()) == 1
        assert sorted(p.name for p in out.iterdir()) == [LOCK_NAME]  # nothing touched
    finally:
        holder.kill()
        holder.wait()
    assert main(["run", str(_bar(tmp_path)), "--out", str(out), "--quiet"]) == 0  # the holder is gone
    assert not (out / LOCK_NAME).exists()


def test_a_write_error_exits_4_with_one_line_and_a_failed_summary(tmp_path, capsys, monkeypatch):
    from pfemx.io.history import HistoryWriter

    def full(self, row):
        if row["step"] == 2:
            raise OSError(errno.ENOSPC, "No space left on device", str(self._file.name))
        return real(self, row)

    real = HistoryWriter.write
    monkeypatch.setattr(HistoryWriter, "write", full)
    out = tmp_path / "d"
    assert main(["run", str(_bar(tmp_path)), "--out", str(out), "--quiet"]) == 4
    err = capsys.readouterr().err
    assert err.strip() == f"pfemx: No space left on device: {out / 'history.csv'}"
    s = _summary(out)
    assert s["status"] == "failed" and "No space left" in s["message"] and not (out / LOCK_NAME).exists()


def test_a_folder_without_write_permission_exits_2(tmp_path, capsys, monkeypatch):
    # the mapping of the OSError (root may write anywhere: the chmod test below skips then)
    def denied(self):
        raise PermissionError(errno.EACCES, "Permission denied", str(self.path))

    monkeypatch.setattr(RunLock, "acquire", denied)
    out = tmp_path / "d"
    assert main(["run", str(_bar(tmp_path)), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.strip() == f"pfemx: cannot use output folder '{out}': Permission denied ({out / LOCK_NAME})"
    assert sorted(p.name for p in out.iterdir()) == []


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_an_unwritable_out_exits_2(tmp_path, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        assert main(["run", str(_bar(tmp_path)), "--out", str(ro / "x"), "--quiet"]) == 2
        err = capsys.readouterr().err
        assert "cannot use output folder" in err and len(err.strip().splitlines()) == 1
    finally:
        ro.chmod(0o755)


def test_a_failed_run_writes_its_last_converged_fields(tmp_path):
    import xml.etree.ElementTree as ET

    out = tmp_path / "d"
    text = BAR_TOML.replace('ux = "1.0*t"', 'ux = "-12.0*t"') + "\n[output]\nfields = true\ninterval = 100\n"
    assert main(["run", str(_bar(tmp_path, text)), "--out", str(out), "--quiet"]) == 3
    s = _summary(out)
    steps = [d.get("file") for d in ET.parse(out / "fields.pvd").getroot().iter("DataSet")]
    assert s["status"] == "failed" and steps[0].endswith("step_000000.pvtu")
    assert steps[-1].endswith(f"step_{s['steps']:06d}.pvtu") and (out / steps[-1]).is_file()


def test_a_probe_off_the_body_is_refused_at_start(tmp_path, capsys):
    out = tmp_path / "d"
    argv = ["run", str(_bar(tmp_path)), "--out", str(out), "--quiet", "--set", "output.probes={far=[10.0,5.0,0.5]}"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "output.probes.far" in err and "not on the body" in err and "Traceback" not in err
    assert _summary(out)["status"] == "failed"


def test_control_characters_of_a_title_are_not_printed(tmp_path, capsys):
    text = BAR_TOML.replace('title = "bar"', 'title = "bar\\u001b[2J\\u0007"')
    assert main(["run", str(_bar(tmp_path, text)), "--out", str(tmp_path / "d")]) == 0
    shown = capsys.readouterr().out
    assert "\x1b" not in shown and "\x07" not in shown and "pfemx bar\\x1b[2J\\x07:" in shown


# ---------------------------------------------------------------------------- signals (subprocesses)
LONG = BAR_TOML.replace("dt = 0.25", "dt = 0.0005")  # 2000 steps: still running when the signal comes


def _signal_run(tmp_path: Path, sig: int, ranks: int = 1, times: int = 1) -> tuple[int, str, Path]:
    """Start the long bar, send ``sig`` (``times`` times) once it has written two history rows;
    (exit code, output, out)."""
    out = tmp_path / "d"
    cmd = [sys.executable, "-m", "pfemx.cli", "run", str(_bar(tmp_path, LONG)), "--out", str(out), "--quiet"]
    if ranks > 1:
        cmd = [*mpiexec(), "-n", str(ranks), *cmd]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=ENV,
                         start_new_session=True)
    try:
        hist = out / "history.csv"
        for _ in range(600):
            if hist.is_file() and hist.read_text().count("\n") >= 3:
                break
            assert p.poll() is None, p.stdout.read()
            time.sleep(0.1)
        for _ in range(times):
            p.send_signal(sig)
        text, _ = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    return p.returncode, text, out


GMSH_THEN_SIGNAL = """
import os, signal, numpy as np
import pfemx._dolfinx
from pfemx.interrupt import StopOnSignal
from pfemx.remesh import tetrahedralize
from pfemx.remesh.quality import boundary_faces, volumes
x = np.array([[i, j, k] for k in (0, 1) for j in (0, 1) for i in (0, 1)], dtype=float)
cells = np.array([[0, 1, 3, 7], [0, 1, 5, 7], [0, 2, 3, 7], [0, 2, 6, 7], [0, 4, 5, 7], [0, 4, 6, 7]])
neg = volumes(x, cells) < 0
cells[neg] = cells[neg][:, [0, 2, 1, 3]]
with StopOnSignal() as stop:
    tets = tetrahedralize(x, boundary_faces(cells))  # gmsh HXT, as in every regeneration
    os.kill(os.getpid(), signal.{sig})
    print("flag", stop.signum, "volume", volumes(x, tets).sum())
"""


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_gmsh_leaves_the_signal_handlers_in_place(sig):
    """``gmsh.initialize()`` resets SIGTERM to its default disposition behind Python's back:
    a SIGTERM after a regeneration's tessellation killed the run at once and left summary.json
    "running". With the handlers re-installed (pfemx.gmsh_session) the signal only sets the flag."""
    p = subprocess.run([sys.executable, "-c", GMSH_THEN_SIGNAL.replace("{sig}", sig)], capture_output=True,
                       text=True, env=ENV, timeout=120, check=False)
    assert p.returncode == 0, p.stdout + p.stderr
    word, flag, _, volume = p.stdout.split()
    assert (word, int(flag)) == ("flag", int(getattr(signal, sig)))
    assert float(volume) == pytest.approx(1.0, rel=1e-12)  # the unit cube was tessellated


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_stops_after_a_whole_step(tmp_path, sig, code):
    rc, text, out = _signal_run(tmp_path, sig)
    assert rc == code, text
    assert "Traceback" not in text and "PETSC ERROR" not in text
    s = _summary(out)
    rows = _whole_rows(out / "history.csv")
    assert s["status"] == "interrupted" and s["signal"] == signal.Signals(sig).name
    assert 2 <= s["steps"] == len(rows) - 1 < 2000 and int(rows[-1][0]) == s["steps"]
    assert not (out / LOCK_NAME).exists()


def test_an_interrupted_run_leaves_a_checkpoint_that_resumes(tmp_path):
    """SIGTERM writes a checkpoint of the last whole step; --restart continues from it (to a nearer
    end time: [time] may change at a restart) with every step once in the history."""
    rc, text, out = _signal_run(tmp_path, signal.SIGTERM)
    assert rc == 143, text
    steps, t = _summary(out)["steps"], _summary(out)["time_reached"]
    end = t + 3 * 0.0005
    p = subprocess.run([sys.executable, "-m", "pfemx.cli", "run", str(tmp_path / "bar.toml"), "--out", str(out),
                        "--quiet", "--restart", "--set", f"time.end={end!r}"], capture_output=True, text=True,
                       env=ENV, timeout=300, check=False)
    assert p.returncode == 0, p.stdout + p.stderr
    rows = _whole_rows(out / "history.csv")[1:]
    assert [int(r[0]) for r in rows] == list(range(1, steps + 4))
    s = _summary(out)
    assert s["status"] == "completed" and s["steps"] == steps + 3 and s["time_reached"] == pytest.approx(end)


def test_a_second_signal_stops_at_once_and_the_files_stay_whole(tmp_path):
    rc, text, out = _signal_run(tmp_path, signal.SIGINT, times=2)
    assert rc == 130, text
    assert "Traceback" not in text and "PETSC ERROR" not in text
    s = _summary(out)
    assert s["status"] == "interrupted" and s["signal"] == "SIGINT"
    assert len(_whole_rows(out / "history.csv")) >= 3 and not (out / LOCK_NAME).exists()


# ---------------------------------------------------------------------------- MPI
COLLECTIVE = """
from mpi4py import MPI
from pfemx.parallel import collective
comm = MPI.COMM_WORLD

def work():
    if comm.rank == 1:
        raise OSError(28, "No space left on device", "piece_r1.vtu")
    return comm.rank

try:
    collective(comm, work)
except OSError as err:
    print(f"rank {comm.rank}: {type(err).__name__} {err.errno} {err.filename}", flush=True)
assert collective(comm, lambda: comm.rank * 10) == comm.rank * 10
"""


@pytest.mark.mpi
def test_an_error_on_one_rank_is_raised_on_every_rank(tmp_path):
    script = tmp_path / "c.py"
    script.write_text(COLLECTIVE)
    p = subprocess.run([*mpiexec(), "-n", "2", sys.executable, str(script)], capture_output=True, text=True,
                       timeout=120, env=ENV, check=False)
    assert p.returncode == 0, p.stdout + p.stderr
    # the launcher may interleave the ranks' lines: find them anywhere in the output
    assert sorted(re.findall(r"rank \d: \w+ \d+ piece_r\d\.vtu", p.stdout)) == [
        f"rank {r}: OSError 28 piece_r1.vtu" for r in (0, 1)], repr(p.stdout)


@pytest.mark.mpi
def test_an_out_that_is_a_file_stops_both_ranks(tmp_path):
    # before: rank 0 raised in mkdir while rank 1 waited at a barrier forever
    (tmp_path / "f").write_text("x\n")
    p = subprocess.run([*mpiexec(), "-n", "2", sys.executable, "-m", "pfemx.cli", "run", str(_bar(tmp_path)),
                        "--out", str(tmp_path / "f"), "--quiet"], capture_output=True, text=True, timeout=120,
                       env=ENV, check=False)
    assert p.returncode == 2, p.stdout + p.stderr
    assert p.stderr.count("is a file") == 1 and "Traceback" not in p.stderr
    assert (tmp_path / "f").read_text() == "x\n"


@pytest.mark.mpi
def test_a_folder_refused_on_rank_0_stops_both_ranks(tmp_path):
    # only rank 0 reads the lock: the other rank must not wait for it at a barrier
    out = tmp_path / "d"
    out.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"])
    try:
        (out / LOCK_NAME).write_text(f"{holder.pid} {socket.gethostname()}\n")
        p = subprocess.run([*mpiexec(), "-n", "2", sys.executable, "-m", "pfemx.cli", "run", str(_bar(tmp_path)),
                            "--out", str(out), "--quiet"], capture_output=True, text=True, timeout=120, env=ENV,
                           check=False)
    finally:
        holder.kill()
        holder.wait()
    assert p.returncode == 2, p.stdout + p.stderr
    assert p.stderr.count(f"pid {holder.pid}") == 1 and "Traceback" not in p.stderr


@pytest.mark.mpi
@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_under_mpiexec_stops_every_rank_after_the_same_step(tmp_path, sig, code):
    rc, text, out = _signal_run(tmp_path, sig, ranks=2)
    assert rc == code, text
    assert "Traceback" not in text and "PETSC ERROR" not in text
    s = _summary(out)
    rows = _whole_rows(out / "history.csv")
    assert s["status"] == "interrupted" and s["ranks"] == 2 and s["steps"] == len(rows) - 1 >= 2
    # both ranks wrote their piece of the last step's fields, and none of a later one
    last = sorted(p.name for p in (out / "fields").glob("step_*_r*.vtu"))[-2:]
    assert last == [f"step_{s['steps']:06d}_r{r}.vtu" for r in (0, 1)]


def test_a_bad_petsc_option_is_one_line_and_exit_2(tmp_path, capsys):
    args = ["run", str(_bar(tmp_path)), "--out", str(tmp_path / "d"), "--quiet", "--set", "solver.linear=custom",
            "--set", 'solver.petsc={ksp_type="bogus"}']
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "solver.petsc" in err and "bogus" in err and "PETSC ERROR" not in err
    assert _summary(tmp_path / "d")["status"] == "failed"


ONE_RANK_BUG = """
import sys
from mpi4py import MPI
import pfemx.simulation as sim
from pfemx.cli import main

advance = sim._Run.advance
calls = [0]

def buggy(self):  # an error no check foresaw, on rank 0 only, in the middle of the run
    calls[0] += 1
    if MPI.COMM_WORLD.rank == 0 and calls[0] == 2:
        raise RuntimeError("an unforeseen bug on rank 0")
    advance(self)

sim._Run.advance = buggy
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.mpi
def test_an_unforeseen_error_on_one_rank_never_hangs_the_others(tmp_path):
    script = tmp_path / "bug.py"
    script.write_text(ONE_RANK_BUG)
    cmd = [*mpiexec(), "-n", "2", sys.executable, str(script), "run", str(_bar(tmp_path, LONG)), "--out",
           str(tmp_path / "d"), "--quiet"]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=180, env=ENV, check=False)
    assert p.returncode != 0
    assert "an unforeseen bug on rank 0" in p.stdout + p.stderr
    assert _summary(tmp_path / "d")["status"] == "failed"


@pytest.mark.unit
def test_a_zombie_holds_no_lock():
    """A run killed but not yet reaped (an MPI rank whose launcher died) is not alive for the lock."""
    from pfemx.io.rundir import _pid_alive

    p = subprocess.Popen([sys.executable, "-c", "pass"])
    stat = Path(f"/proc/{p.pid}/stat")
    for _ in range(200):  # exited, not reaped: a zombie
        if stat.read_text().rsplit(")", 1)[1].split()[0] == "Z":
            break
        time.sleep(0.05)
    try:
        assert not _pid_alive(p.pid)
        assert _pid_alive(os.getpid())
    finally:
        p.wait()
