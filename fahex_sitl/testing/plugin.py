"""The pytest plugin (registered with the ``pytest11`` entry point): the ``fahex_sitl`` fixture.

``fahex_sitl(speedup=1.0, mission=None, params=None, vehicle=None, signing_key=None, home=None, **more)`` starts a
:class:`~fahex_sitl.testing.Sitl` in the test's ``tmp_path`` and returns it once ready; the n-th vehicle of a test
gets sysid n. When the test ends every vehicle is stopped (SIGTERM, as Ctrl-C). If the test failed, its report
carries each vehicle's daemon log and the path of its ``.tlog`` (shown with the failure, and as ``user_properties``
in a JUnit XML report).
"""

from __future__ import annotations

import pytest

from . import Sitl

_VEHICLES = pytest.StashKey[list]()


@pytest.fixture
def fahex_sitl(request, tmp_path):
    """Factory: ``v = fahex_sitl(speedup=10, mission="square.plan")`` starts a SITL and returns it when ready."""
    vehicles: list[Sitl] = []
    request.node.stash[_VEHICLES] = vehicles

    def start(speedup: float = 1.0, mission=None, params=None, vehicle=None, signing_key=None, home=None,
              **more) -> Sitl:
        sysid = more.pop("sysid", len(vehicles) + 1)
        v = Sitl(speedup=speedup, mission=mission, params=params, vehicle=vehicle, signing_key=signing_key,
                 home=home, sysid=sysid, workdir=tmp_path / f"fahex_sitl_{sysid}", **more)
        vehicles.append(v)
        v.start()
        return v

    yield start
    for v in vehicles:
        v.stop()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    vehicles = item.stash.get(_VEHICLES, None)
    if not vehicles or not report.failed:
        return
    for v in vehicles:
        report.sections.append((f"fahex_sitl sysid {v.sysid} daemon log ({v.log_path})", v.log or "(empty)\n"))
        size = v.tlog_path.stat().st_size if v.tlog_path.exists() else 0
        report.sections.append((f"fahex_sitl sysid {v.sysid} tlog",
                                f"{v.tlog_path} ({size} bytes; read it with mavlogdump.py or "
                                f"pymavlink.mavutil.mavlink_connection)\n"))
        item.user_properties.append((f"fahex_sitl_{v.sysid}_tlog", str(v.tlog_path)))
        item.user_properties.append((f"fahex_sitl_{v.sysid}_log", str(v.log_path)))
