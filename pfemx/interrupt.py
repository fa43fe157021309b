"""Stop a run cleanly on SIGINT (Ctrl-C) or SIGTERM (a batch system's time limit).

A signal only sets a flag; the run looks at it at the boundary between two steps, after the
step's history row and fields are written, so every file stays whole. Under MPI the ranks
agree on the flag there (a signal may reach one rank only), so all stop after the same step.
PETSc's own handlers would abort the process at once with an error dump: pfemx starts PETSc
with ``-no_signal_handler`` (:mod:`pfemx._dolfinx`), and these handlers replace any left.
"""

from __future__ import annotations

import signal
import threading
from typing import Self

__all__ = ["EXIT_CODES", "Interrupted", "InterruptedNow", "StopOnSignal"]

#: exit status of a run stopped by a signal: 128 + the signal number, as a shell reports it
EXIT_CODES = {signal.SIGINT: 130, signal.SIGTERM: 143}


class _BySignal:
    """The signal an interruption came from, its message and exit status."""

    def __init__(self, signum: int):
        self.signum = int(signum)
        super().__init__(f"interrupted by {signal.Signals(self.signum).name}")

    @property
    def exit_code(self) -> int:
        """Shell exit status for this signal (130 for SIGINT, 143 for SIGTERM)."""
        return 128 + self.signum


class Interrupted(_BySignal, Exception):
    """The run was asked to stop by ``signum``; raised at a step boundary on every rank."""


class InterruptedNow(_BySignal, KeyboardInterrupt):
    """A second signal: raised at once, wherever Python code runs. A KeyboardInterrupt, not an
    Exception, so that no ``except Exception`` on the way (solver fallbacks) swallows it."""


class StopOnSignal:
    """Context manager: while active, SIGINT and SIGTERM set :attr:`signum` instead of killing.

    A second signal raises :class:`InterruptedNow` at once (wherever Python code runs: the step's
    files may then miss its last row, never hold half a row). The previous handlers are
    restored on exit. A signal the parent process set to be ignored
    (a background job ignores SIGINT) stays ignored. Outside the main thread (where Python
    cannot install handlers) it does nothing and :meth:`check` only sees other ranks' signals.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.signum = 0
        self._old: dict[int, object] = {}

    def _handler(self, signum, _frame):
        if self.signum:  # a second signal: the user will not wait for the step to end
            raise InterruptedNow(self.signum)
        self.signum = signum  # the first signal decides the exit status

    def __enter__(self) -> Self:
        if threading.current_thread() is threading.main_thread():
            for s in self.SIGNALS:
                old = signal.getsignal(s)
                if old is signal.SIG_IGN:
                    continue
                self._old[s] = old
                signal.signal(s, self._handler)
        return self

    def __exit__(self, *exc) -> bool:
        for s, old in self._old.items():
            signal.signal(s, old if old is not None else signal.SIG_DFL)
        self._old.clear()
        return False

    def requested(self, comm=None) -> int:
        """The signal number every rank agrees on (the largest seen on any rank), 0 for none.
        Collective when ``comm`` has more than one rank."""
        if comm is None or comm.size == 1:
            return self.signum
        from mpi4py import MPI

        return int(comm.allreduce(self.signum, op=MPI.MAX))

    def check(self, comm=None) -> None:
        """Raise :class:`Interrupted` on every rank if any rank got a signal (collective)."""
        signum = self.requested(comm)
        if signum:
            raise Interrupted(signum)
