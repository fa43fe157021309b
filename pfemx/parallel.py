"""Errors that reach every MPI rank.

An exception on one rank (a full disk on rank 1, a bad output folder seen by rank 0) must not
leave the other ranks waiting in the next collective call forever. :func:`collective` runs a
piece of work on every rank, agrees on whether it failed anywhere, and then raises the same
exception on every rank, so that all of them unwind together and exit with the same message.
"""

from __future__ import annotations

import pickle

__all__ = ["RemoteError", "collective", "on_root"]


class RemoteError(RuntimeError):
    """Another rank failed with an exception that cannot be sent (not picklable): its text."""


def _portable(err: BaseException) -> BaseException:
    """``err`` if it survives pickling (to be sent to the other ranks), else its text."""
    try:
        pickle.loads(pickle.dumps(err))
        return err
    except Exception:  # noqa: BLE001 - whatever pickling raises, the text still goes
        return RemoteError(f"{type(err).__name__}: {err}")


def collective(comm, fn, *args, **kwargs):
    """Run ``fn(*args, **kwargs)`` on every rank of ``comm``; return its value on each rank.

    If it raises (any :class:`Exception`) on one or more ranks, the exception of the lowest such
    rank is raised on every rank (same type and message; the local exception, if any, as its
    cause). Every rank must call this, like any collective call. ``comm=None`` runs ``fn`` alone.
    """
    if comm is None or comm.size == 1:
        return fn(*args, **kwargs)
    err, value = None, None
    try:
        value = fn(*args, **kwargs)
    except Exception as e:  # noqa: BLE001 - every error must reach the other ranks
        err = e
    from mpi4py import MPI  # here: importing pfemx must not start MPI

    first = comm.allreduce(comm.rank if err is not None else comm.size, op=MPI.MIN)
    if first == comm.size:
        return value
    sent = comm.bcast(_portable(err) if comm.rank == first else None, root=first)
    if comm.rank == first:
        raise err
    raise sent from err


def on_root(comm, fn, *args, **kwargs):
    """Run ``fn`` on rank 0 only (a file only rank 0 writes), with the error check of
    :func:`collective`: every rank calls this, every rank raises if rank 0 failed. Returns
    ``fn``'s value on rank 0 and None elsewhere."""
    root = comm is None or comm.rank == 0
    return collective(comm, fn if root else (lambda *_a, **_k: None), *args, **kwargs)
