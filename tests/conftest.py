import os

import pytest

os.environ.setdefault("MAVLINK20", "1")
os.environ.setdefault("MPLBACKEND", "Agg")

#: Module-scoped fixtures that cost minutes (``fahex-sitl design`` run afresh; the μ-analysis cascade and
#: ``fahex-sitl analyze``): the tests of a module that use any of them run on one pytest-xdist worker (``--dist
#: loadgroup``), so that each fixture is built once, not once per worker.
_SHARED_FIXTURES = ("redesign", "cascade", "analyzed")


def pytest_collection_modifyitems(config, items):
    for item in items:
        if any(name in item.fixturenames for name in _SHARED_FIXTURES):
            item.add_marker(pytest.mark.xdist_group(f"{item.module.__name__}.shared"))


def pytest_sessionstart(session):
    """With pytest-xdist, compile (or load) the closed loop once in the controller before the workers start: they
    then load it from numba's cache in a second instead of each compiling it (about a minute of CPU each in a fresh
    clone)."""
    config = session.config
    if not hasattr(config, "workerinput") and config.getoption("numprocesses", default=None):
        from sitl_helpers import warm_numba_cache

        warm_numba_cache()
