"""gmsh started and stopped without losing the process's signal handlers.

``gmsh.initialize()`` puts the C-level disposition of SIGTERM back to the default (its own
signal set-up, measured with gmsh 4.15): Python still reports its handler, but a SIGTERM then
kills the process at once. A run stopped so by a batch system's time limit left ``summary.json``
saying "running" and lost the step in progress (pfemx.interrupt stops after a whole step).
Every gmsh session of pfemx goes through :func:`gmsh_session`, which re-installs the Python
handlers of SIGINT and SIGTERM after gmsh starts and after it stops.
"""

from __future__ import annotations

import contextlib
import signal
import threading

__all__ = ["gmsh_session"]

_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _reinstall(handlers: dict) -> None:
    for s, h in handlers.items():
        if h is not None:  # None: set outside Python; nothing to put back
            signal.signal(s, h)


@contextlib.contextmanager
def gmsh_session():
    """gmsh initialized for the block (reused, and left on, if it already was), with the
    SIGINT/SIGTERM handlers as they were before: ``with gmsh_session() as gmsh: ...``."""
    import gmsh

    main = threading.current_thread() is threading.main_thread()
    handlers = {s: signal.getsignal(s) for s in _SIGNALS} if main else {}
    started = not gmsh.isInitialized()
    if started:
        gmsh.initialize(interruptible=False)
        _reinstall(handlers)
    try:
        yield gmsh
    finally:
        if started:
            gmsh.finalize()
            _reinstall(handlers)
