"""Launch ``mpiexec -n N`` with the right flags for MPICH (the wheel) or Open MPI (Debian)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path


def mpiexec() -> list[str]:
    """The launcher beside this interpreter (the mpich wheel puts one in the venv), else on PATH."""
    here = Path(sys.executable).parent / "mpiexec"
    exe = str(here) if here.exists() else shutil.which("mpiexec") or shutil.which("mpirun")
    if exe is None:
        raise RuntimeError("no mpiexec found beside the interpreter or on PATH")
    cmd = [exe]
    version = subprocess.run([exe, "--version"], capture_output=True, text=True, check=False).stdout
    if "Open MPI" in version or "OpenRTE" in version:
        cmd += ["--oversubscribe"] + (["--allow-run-as-root"] if os.geteuid() == 0 else [])
    return cmd


def run_mpi(n: int, args: list[str], timeout: float = 600) -> subprocess.CompletedProcess:
    """Run ``python args...`` on ``n`` ranks; raises with the output when it fails."""
    env = dict(os.environ, OMP_NUM_THREADS="1")
    p = subprocess.run([*mpiexec(), "-n", str(n), sys.executable, *args], capture_output=True, text=True,
                       timeout=timeout, env=env, check=False)  # raised below, with the output
    if p.returncode != 0:
        raise AssertionError(f"mpiexec failed ({p.returncode}):\n{p.stdout}\n{p.stderr}")
    return p
