"""Shared test options.

``pytest --dt-ulps N`` shifts ``time.dt`` (and its bounds) of every scene the tests load by N
units in the last place, also in the runs they launch under ``mpiexec`` (through the
environment variable ``PFEMX_DT_ULPS`` that the scene reader takes). The default suite must pass
both ways: a test that fails under such a shift asserts luck, not physics.
"""

from __future__ import annotations

import os

from pfemx.scene.schema import DT_ULPS_ENV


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
