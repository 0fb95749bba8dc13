import os

import pytest

os.environ.setdefault("MAVLINK20", "1")
os.environ.setdefault("MPLBACKEND", "Agg")

#: Module-scoped fixtures that cost minutes (``fahex-sitl design`` run afresh; the μ-analysis cascade and
#: ``fahex-sitl analyze``): the tests of a module that use any of them run on one pytest-xdist worker (``--dist
#: loadgroup``), so that each fixture is built once, not once per worker.
_SHARED_FIXTURES = ("redesign", "cascade", "analyzed")


#: The longest work first (measured CPU seconds in a whole-suite run on the 2-core machine: the analyze fixture
#: ~100, the design fixture ~35, the Dask cluster pair ~35, the 200-draw Monte Carlo ~35, the fuzzers ~25 each):
#: pytest-xdist hands out tests in collection order, so a long group that came last would run alone at the end
#: while the other worker idles.
_LONGEST_FIRST = ("tests/test_mu.py", "tests/test_design.py", "tests/test_campaign.py",
                  "tests/test_docs_blocks.py::test_document_blocks_run_as_written[campaigns.md]",
                  "tests/test_scenarios.py::test_monte_carlo_200_draws", "tests/test_fuzz.py",
                  "tests/test_docs_blocks.py", "tests/test_wheel.py", "tests/test_link_faults.py")


def _rank(item) -> int:
    return next((i for i, prefix in enumerate(_LONGEST_FIRST) if item.nodeid.startswith(prefix)),
                len(_LONGEST_FIRST))


def pytest_collection_modifyitems(config, items):
    for item in items:
        if any(name in item.fixturenames for name in _SHARED_FIXTURES):
            item.add_marker(pytest.mark.xdist_group(f"{item.module.__name__}.shared"))
    items.sort(key=_rank)     # stable: each module keeps its own order


def pytest_xdist_auto_num_workers(config):
    """``-n auto``: one and a half workers per core. About a quarter of the suite's worker time is spent waiting on
    the wall clock (SITLs at 10x, MAVSDK subscriptions, link-loss and retry timers: measured 143 of 570 worker-s
    on 2 cores), and a third worker fills it."""
    return max(2, (3 * (os.cpu_count() or 1) + 1) // 2)


def pytest_sessionstart(session):
    """With pytest-xdist, compile (or load) the closed loop once in the controller before the workers start: they
    then load it from numba's cache in a second instead of each compiling it (about a minute of CPU each in a fresh
    clone)."""
    config = session.config
    if not hasattr(config, "workerinput") and config.getoption("numprocesses", default=None):
        from sitl_helpers import warm_numba_cache

        warm_numba_cache()
