"""``fahex_sitl.testing`` and its pytest plugin: a failing test's report carries the daemon logs and tlogs, and the
class works as a context manager outside pytest. (A user's own test file flying two vehicles at once through the
``fahex_sitl`` fixture is docs/testing.md's example, which tests/test_docs_blocks.py runs as a user would.)"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from fahex_sitl.testing import Sitl, SitlError
from sitl_helpers import MISSIONS, download_mission, read_all_params, warm_numba_cache

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module", autouse=True)
def _warm():
    warm_numba_cache()


def run_user_pytest(directory: Path, *args: str) -> subprocess.CompletedProcess:
    """pytest in ``directory`` as a user runs it: the plugin comes from the installed package's entry point only."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTEST_ADDOPTS", "PYTEST_PLUGINS", "PYTHONPATH",
                                                              "PYTEST_DISABLE_PLUGIN_AUTOLOAD", "MAVLINK20")}
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *args],
                          cwd=directory, env=env, capture_output=True, text=True, timeout=600)


def test_failing_test_report_carries_daemon_log_and_tlog(tmp_path):
    (tmp_path / "test_fails.py").write_text(
        "def test_fails(fahex_sitl):\n"
        "    v = fahex_sitl(speedup=10)\n"
        "    conn = v.connect()\n"
        "    assert conn.target_system == 99, 'deliberate failure'\n")
    r = run_user_pytest(tmp_path, "--junitxml", str(tmp_path / "report.xml"))
    assert r.returncode == 1, r.stdout + r.stderr
    out = r.stdout
    assert "deliberate failure" in out
    assert "fahex_sitl sysid 1 daemon log" in out and "fahex-sitl: ready" in out
    tlog = re.search(r"(\S+sitl_1\.tlog) \((\d+) bytes", out)
    assert tlog and Path(tlog.group(1)).exists() and int(tlog.group(2)) > 0, out
    assert 'name="fahex_sitl_1_tlog"' in (tmp_path / "report.xml").read_text()


def test_context_manager_with_mission_params_and_signing(tmp_path):
    with Sitl(speedup=10, mission=MISSIONS / "square.waypoints", params={"RTL_RETURN_ALT": 17},
              signing_key="a test passphrase", home=(47.0, 8.0, 400.0), sysid=7, workdir=tmp_path) as v:
        conn = v.connect()
        assert conn.target_system == 7 == v.sysid
        assert read_all_params(conn)["RTL_RETURN_ALT"] == pytest.approx(17.0)
        assert len(download_mission(conn)) == 6
        pos = conn.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=10)
        assert abs(pos.lat / 1e7 - 47.0) < 1e-4 and abs(pos.lon / 1e7 - 8.0) < 1e-4
        assert pos.get_signed()                               # the vehicle signs: the key reached it
        conn.close()
    assert v.returncode == 0 and v.stats["reason"] == "SIGTERM"
    assert v.stats["signing_good"] > 0 and v.stats.get("signing_rejected", 0) == 0
    assert v.tlog_path.stat().st_size > 0 and "fahex-sitl: stopped (SIGTERM)" in v.log_path.read_text()


def test_start_failure_says_why(tmp_path):
    with pytest.raises(SitlError, match="FOO_BAR: unknown parameter"):
        Sitl(params={"FOO_BAR": 3}, workdir=tmp_path).start()


def test_picked_client_ports_are_outside_the_kernels_ephemeral_range():
    # A port picked for a client (pymavlink/MAVSDK udpin) is released until the client binds it; in the ephemeral
    # range the kernel could meanwhile give it to any port-0 socket (a vehicle's own link, another worker's test).
    from fahex_sitl.testing import _ephemeral_ports, free_udp_port

    lo, hi = _ephemeral_ports()
    if lo < 21000:
        pytest.skip(f"ephemeral range {lo}-{hi} leaves no room below it")
    ports = {free_udp_port() for _ in range(50)}
    assert all(p < lo for p in ports), sorted(ports)
    assert len(ports) > 1   # picked at random, so that workers do not pick the same port


def test_a_vehicle_link_never_binds_a_port_another_of_its_links_sends_to():
    # Half the kernel's ephemeral ports are declared destinations: a port-0 bind lands on one about every other
    # time, and the link must give it back and take another. 40 links: a miss without the check has p = 2^-40.
    from fahex_sitl.sitl.process.links import LinkConfig, UdpLink
    from fahex_sitl.testing import _ephemeral_ports

    lo, hi = _ephemeral_ports()
    avoid = frozenset(range(lo + (lo % 2), hi + 1, 2))
    for i in range(40):
        link = UdpLink(i, LinkConfig(f"out{i}", ("127.0.0.1", 0), ("127.0.0.1", 9)), sysid=1, avoid_ports=avoid)
        try:
            assert link.local[1] not in avoid
        finally:
            link.sock.close()
