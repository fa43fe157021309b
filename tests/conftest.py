"""Shared test options, fixtures and tiers.

``pytest --dt-ulps N`` shifts ``time.dt`` (and its bounds) of every scene the tests load by N
units in the last place, also in the runs they launch under ``mpiexec`` (through the
environment variable ``PFEMX_DT_ULPS`` that the scene reader takes). The default suite must pass
both ways: a test that fails under such a shift asserts luck, not physics.

Every test belongs to exactly one tier (tests/README.md): ``unit`` (numpy/scipy kernels and the
scene reader: no DOLFINx model is built, no scene is run), ``integration`` (runs scenes or
assembles forms with DOLFINx) or ``mpi`` (launches ``mpiexec -n 2``). A test is ``integration``
unless it or its module is marked ``unit`` or ``mpi``: an unclassified new test then lands in
the tier that is not assumed to be quick. ``slow`` is orthogonal to the tiers.
"""

from __future__ import annotations

import os

import pytest

from pfemx.scene.schema import DT_ULPS_ENV

TIERS = ("unit", "integration", "mpi")


def pytest_addoption(parser):
    parser.addoption("--dt-ulps", type=int, default=None,
                     help=f"shift every scene's time step by N units in the last place (sets {DT_ULPS_ENV})")


def pytest_configure(config):
    n = config.getoption("--dt-ulps")
    if n is not None:
        os.environ[DT_ULPS_ENV] = str(n)


def pytest_report_header(config):
    n = os.environ.get(DT_ULPS_ENV)
    return f"time steps shifted by {n} units in the last place ({DT_ULPS_ENV})" if n else None


# before pytest's own hook deselects by -m: the default tier must be on the items by then
@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    for item in items:
        tiers = {m.name for m in item.iter_markers() if m.name in TIERS}
        if len(tiers) > 1:
            raise pytest.UsageError(f"{item.nodeid}: in more than one tier {sorted(tiers)}")
        if not tiers:
            item.add_marker(pytest.mark.integration)


@pytest.fixture
def unshifted(monkeypatch):
    """The scene reader without the time-step shift of ``pytest --dt-ulps``: for the tests that check
    that a value is read as written (or as a sweep gave it), to the bit."""
    monkeypatch.delenv(DT_ULPS_ENV, raising=False)
