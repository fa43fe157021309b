"""The output folder of one run: checked, locked, and truthful about its state at every moment.

At the start (:meth:`RunFolder.open`, collective) the folder is created, locked against a
second run (``.pfemx.lock`` holding the pid and host), refused if it holds another run's
results (unless ``overwrite``, which deletes pfemx's own outputs only), and given the
resolved ``scene.toml``, ``run.json`` (command, versions, host, ranks) and a ``summary.json``
with status ``"running"``. The run ends by writing the final summary (``"completed"``,
``"failed"``, ``"limit reached"`` or ``"interrupted"``) with :meth:`RunFolder.write_summary` and
:meth:`RunFolder.close`. Only rank 0 touches these files; errors reach every rank
(:func:`pfemx.parallel.collective`).
"""

from __future__ import annotations

import errno
import json
import os
import platform
import shutil
import socket
import sys
import tomllib
from pathlib import Path

from ..parallel import on_root

__all__ = ["FINISHED", "LOCK_NAME", "OWN_OUTPUTS", "RESULTS", "OutputError", "RunFolder", "RunLock", "check_out_path",
           "check_results"]

#: files and folders a run writes; ``overwrite`` deletes exactly these
OWN_OUTPUTS = ("summary.json", "summary.json.tmp", "history.csv", "fields.pvd", "fields.pvd.tmp", "fields",
               "scene.toml", "run.json", "run.json.tmp", "checkpoint", "checkpoint.tmp", "checkpoint.old")
#: what makes a folder hold a run's results (a second run into it is refused without overwrite)
RESULTS = ("summary.json", "history.csv", "fields.pvd", "fields", "checkpoint")
LOCK_NAME = ".pfemx.lock"
#: summary statuses of a run that ended by itself (a cache may reuse it)
FINISHED = ("completed", "failed", "limit reached")

# the OSErrors of setting up a folder that are the user's choice of path, not the machine's state
_USER_ERRNOS = {errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOTDIR, errno.EEXIST, errno.EISDIR,
                errno.ENAMETOOLONG}


class OutputError(ValueError):
    """The output folder cannot be used (empty path, a file, not writable, locked, holds results)."""


def check_out_path(out) -> Path:
    """``out`` as a Path, refusing an empty one and an existing file (:class:`OutputError`)."""
    if out is None or str(out).strip() == "":
        raise OutputError("the output folder is empty: give --out DIR")
    path = Path(out)
    if path.exists() and not path.is_dir():
        raise OutputError(f"output folder '{path}' is a file, not a folder")
    return path


def _pid_alive(pid: int) -> bool:
    """True while process ``pid`` of this host runs; a zombie (killed, not yet reaped: e.g. an MPI
    rank whose launcher was killed) holds nothing."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):  # no /proc (not Linux): the signal test is all there is
        return True


class RunLock:
    """``DIR/.pfemx.lock``: created exclusively, holding ``"pid host"``; removed by :meth:`release`.

    A lock whose pid is not alive on this host is stale (the run was killed) and is taken over;
    a lock of another host cannot be checked and is respected.
    """

    def __init__(self, folder: Path):
        self.path = Path(folder) / LOCK_NAME
        self.held = False

    def acquire(self) -> None:
        """Take the lock or raise :class:`OutputError` naming its holder."""
        me = f"{os.getpid()} {socket.gethostname()}"
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
            except FileExistsError:
                pid, host = self.holder()
                if host == socket.gethostname() and (pid is None or not _pid_alive(pid)):
                    self.path.unlink(missing_ok=True)  # stale: its run is gone
                    continue
                raise OutputError(f"output folder '{self.path.parent}' is in use by another pfemx run "
                                  f"(pid {pid} on {host}); remove {self.path} if that run is gone") from None
            with os.fdopen(fd, "w") as fh:
                fh.write(me + "\n")
            self.held = True
            return
        raise OutputError(f"could not take the lock {self.path}")

    def holder(self) -> tuple[int | None, str]:
        """(pid, host) written in the lock file; pid None when unreadable."""
        try:
            pid, _, host = self.path.read_text().strip().partition(" ")
            return int(pid), host
        except (OSError, ValueError):
            return None, socket.gethostname()

    def release(self) -> None:
        if self.held:
            self.path.unlink(missing_ok=True)
            self.held = False


def _atomic_json(path: Path, data: dict) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, default=float))
    os.replace(tmp, path)


def environment(comm_size: int) -> dict:
    """Command line, versions and host of this run (``run.json``)."""
    from .. import __version__

    info = {"command": list(sys.argv), "cwd": os.getcwd(), "host": socket.gethostname(), "pid": os.getpid(),
            "ranks": comm_size, "pfemx": __version__, "python": platform.python_version()}
    for name, mod in (("numpy", "numpy"), ("dolfinx", "dolfinx"), ("petsc4py", "petsc4py"), ("mpi4py", "mpi4py")):
        module = sys.modules.get(mod)
        info[name] = getattr(module, "__version__", None) if module is not None else None
    petsc = sys.modules.get("petsc4py.PETSc")
    if petsc is not None:
        info["petsc"] = ".".join(map(str, petsc.Sys.getVersion()))
    return info


def _wrote_scene_toml(out: Path) -> bool:
    try:
        return json.loads((out / "run.json").read_text()).get("scene_toml") == "written"
    except (OSError, ValueError, AttributeError):
        return False


def _same_file(path: Path, source) -> bool:
    try:
        return source is not None and path.exists() and path.samefile(source)
    except OSError:
        return False


class RunFolder:
    """One run's output folder (see the module text). ``out=None``: no files, every call a no-op."""

    def __init__(self, out, comm=None, *, overwrite: bool = False, resume: bool = False):
        """``resume``: the folder holds the run to continue (a restart): its results stay."""
        self.out = None if out is None else check_out_path(out)
        self.comm, self.overwrite, self.resume = comm, overwrite, resume
        self.rank = comm.rank if comm is not None else 0
        self.lock = RunLock(self.out) if self.out is not None else None
        self.started: dict = {}

    # ------------------------------------------------------------------ start
    def open(self, scene) -> None:
        """Create, lock and prepare the folder; write ``scene.toml``, ``run.json`` and the
        ``"running"`` summary. Collective: an error on rank 0 is raised on every rank."""
        if self.out is None:
            return
        size = self.comm.size if self.comm is not None else 1
        self.started = {"pfemx": None, "title": scene.title, "source": scene.source, "status": "running",
                        "message": "", "ranks": size}
        try:
            on_root(self.comm, self._open_rank0, scene, size)
        except BaseException as err:  # another rank failed after rank 0 took the folder
            self.write_failure(f"{type(err).__name__}: {err}".splitlines()[0])
            self.close()
            raise

    def _open_rank0(self, scene, size) -> None:
        from .. import __version__

        self.started["pfemx"] = __version__
        out = self.out
        try:
            out.mkdir(parents=True, exist_ok=True)
            self.lock.acquire()
        except OSError as err:
            raise self._user_error(err) from None
        try:
            present = [n for n in RESULTS if (out / n).exists()]
            if self.resume:  # the run continues here: its results stay, pfemx's scene copy is renewed
                from .checkpoint import checkpoint_path

                if checkpoint_path(out) is None:
                    raise OutputError(f"no checkpoint in '{out}' to restart from (a run writes one at its end "
                                      "and every output.checkpoint steps)")
                if _wrote_scene_toml(out) and not _same_file(out / "scene.toml", scene.source):
                    (out / "scene.toml").unlink(missing_ok=True)
                _atomic_json(out / "summary.json", self.started)
                self._write_scene(scene)
                self._write_run_json(size)
                return
            if present and not self.overwrite:
                raise OutputError(f"output folder '{out}' holds another run's results ({', '.join(present)}); "
                                  "use --overwrite (overwrite=True) to replace them, or another folder")
            # a scene.toml is pfemx's own only if the previous run.json says it wrote it; else it
            # may be the user's scene itself (`pfemx run scene.toml --out .`)
            ours = _wrote_scene_toml(out) and not _same_file(out / "scene.toml", scene.source)
            for name in OWN_OUTPUTS:  # only pfemx's own files: a user's notes in the folder stay
                p = out / name
                if name == "scene.toml" and not ours:
                    continue
                if p.is_dir() and not p.is_symlink():
                    shutil.rmtree(p)
                else:
                    p.unlink(missing_ok=True)
            _atomic_json(out / "summary.json", self.started)
            self._write_scene(scene)  # after the clearing: a scene.toml still there is not pfemx's
            self._write_run_json(size)
        except BaseException as err:
            self.lock.release()
            if isinstance(err, OSError) and err.errno in _USER_ERRNOS:
                raise self._user_error(err) from None
            raise

    def _write_run_json(self, size: int) -> None:
        _atomic_json(self.out / "run.json", {**environment(size),
                                             "scene_toml": self.started.get("scene_toml", "written")})

    def _user_error(self, err: OSError) -> OutputError:
        why = {errno.EEXIST: "a file is in the way", errno.ENOTDIR: "a file is in the way"}.get(
            err.errno, err.strerror or str(err))
        return OutputError(f"cannot use output folder '{self.out}': {why}"
                           + (f" ({err.filename})" if err.filename else ""))

    def _write_scene(self, scene) -> None:
        from ..study import to_toml

        raw = getattr(scene, "raw", None)
        if not raw:
            return
        try:  # a scene built in code may hold tuples and NumPy numbers: as JSON they are lists and floats
            plain = json.loads(json.dumps(raw, default=float))
            text = to_toml(plain)
        except (TypeError, ValueError) as err:  # no TOML for it (a None): the run goes on without the copy
            self.started["scene_toml"] = f"not written: {err}"
            return
        path = self.out / "scene.toml"
        if path.exists():
            try:
                same = tomllib.loads(path.read_text()) == plain  # a study's copy, or the scene's own file
            except (OSError, ValueError):
                same = False
            if not same:  # never replace a user's file
                self.started["scene_toml"] = "not written: the folder holds another scene.toml"
            return
        path.write_text(text)

    # ------------------------------------------------------------------ end
    def write_summary(self, summary: dict) -> None:
        """Write ``summary.json`` atomically (rank 0; collective)."""
        if self.out is None:
            return
        on_root(self.comm, _atomic_json, self.out / "summary.json", summary)

    def write_failure(self, message: str, status: str = "failed", **extra) -> bool:
        """After a crash: the start summary with ``status``, ``message`` and ``extra`` keys, if it
        can still be written (rank 0 only, never raises: the original error matters). True when
        written."""
        if self.out is None or self.rank != 0 or not self.lock.held:
            return False
        try:
            _atomic_json(self.out / "summary.json",
                         {**self.started, "status": status, "message": message, **extra})
            return True
        except OSError:
            return False

    def close(self) -> None:
        """Release the lock (rank 0)."""
        if self.lock is not None and self.rank == 0:
            self.lock.release()


def check_results(folder) -> str | None:
    """Why the results in ``folder`` cannot be reused, or None when they are whole.

    Whole: ``summary.json`` parses to a table whose status is a finished one (:data:`FINISHED`;
    "running" is a run killed on its way, "interrupted" one stopped early), and ``history.csv``
    has its header and only whole rows (as many numbers as columns, the last line ended).
    """
    import csv
    import math

    folder = Path(folder)
    try:
        summary = json.loads((folder / "summary.json").read_text())
    except FileNotFoundError:
        return "no summary.json"
    except (OSError, ValueError) as err:
        return f"summary.json unreadable ({type(err).__name__})"
    status = summary.get("status") if isinstance(summary, dict) else None
    if status not in FINISHED:
        return f"summary.json status {status!r}, not one of {', '.join(FINISHED)}"
    try:
        text = (folder / "history.csv").read_text()
    except FileNotFoundError:
        return "no history.csv"
    except (OSError, ValueError) as err:
        return f"history.csv unreadable ({type(err).__name__})"
    if not text.endswith("\n"):
        return "history.csv ends inside a row"
    rows = list(csv.reader(text.splitlines()))
    if not rows or not rows[0] or rows[0][0] != "step":
        return "history.csv has no header"
    for k, row in enumerate(rows[1:], start=2):
        if len(row) != len(rows[0]):
            return f"history.csv line {k} has {len(row)} of {len(rows[0])} columns"
        try:
            [math.isnan(float(v)) for v in row if v != ""]
        except ValueError:
            return f"history.csv line {k} holds a value that is not a number"
    return None
