"""The parts of ``fahex-sitl run`` below its run loop, in process: :func:`build_stack` (the vehicle the daemon serves and
the tests' Bench drives), the tlog files and the opening of the UDP links."""

from __future__ import annotations

import math
import os
import socket

os.environ.setdefault("MAVLINK20", "1")

import pytest  # noqa: E402
from pymavlink.dialects.v20 import common as M  # noqa: E402

from fahex_sitl.config import ConfigError  # noqa: E402
from fahex_sitl.model import layout as L  # noqa: E402
from fahex_sitl.sitl.vehicle.clock import BootClock  # noqa: E402
from fahex_sitl.sitl.autopilot.geo import parse_home  # noqa: E402
from fahex_sitl.sitl.process.links import LinkConfig, open_links  # noqa: E402
from fahex_sitl.sitl.process.stack import build_stack  # noqa: E402
from fahex_sitl.sitl.process.tlog import Tlogs, packet_key  # noqa: E402

from sitl_helpers import MISSIONS  # noqa: E402


def test_build_stack_wires_the_daemons_vehicle(tmp_path):
    """Identity, start heading and origin, start-up parameters in order, the preloaded mission, the payload's winch
    and, with a log directory, the flight logger behind LOG_* and MAVFTP (FTP in AUTOPILOT_VERSION)."""
    home = parse_home("-35.363261,149.165230,584,90")
    s = build_stack(home=home, sysid=4, speedup=0.0, payload=True, n_links=2, log_dir=tmp_path,
                    params=[("RTL_RETURN_ALT", 12.0), ("RTL_RETURN_ALT", 15.0)], mission=MISSIONS / "square.plan")
    assert s.mav.sysid == 4 and s.params["MAV_SYS_ID"] == 4 and s.params["SIM_SPEEDUP"] == 0.0
    assert s.params["RTL_RETURN_ALT"] == 15.0                       # applied in order: the last one wins
    assert math.degrees(s.autopilot.state.yaw) == pytest.approx(90.0)
    assert s.frame.origin.alt_m == 584 and s.autopilot.loop is s.loop and s.mav.ap is s.autopilot
    assert len(s.mav.mission_server.mission) == 6 and s.autopilot.mission_state == M.MISSION_STATE_NOT_STARTED
    assert s.winch is not None and s.mav.winch is s.winch and s.loop.p[L.P_PAY_M] > 0.0     # a payload hangs
    assert s.flight_log is not None and s.mav.file_services is not None
    assert s.mav.autopilot_version(0.0).capabilities & M.MAV_PROTOCOL_CAPABILITY_FTP
    assert s.controller_source == "shipped" and s.loop.dt == pytest.approx(1.0 / s.options.control_hz)
    bare = build_stack(clock=BootClock(source=lambda: 5.0))         # the Bench's vehicle: no logs, no winch
    assert bare.flight_log is None and bare.mav.file_services is None and bare.winch is None
    assert not bare.mav.autopilot_version(0.0).capabilities & M.MAV_PROTOCOL_CAPABILITY_FTP
    assert bare.clock.now() == 0.0 and bare.mav.sysid == 1


@pytest.mark.parametrize("kw, match", [
    ({"params": [("NO_SUCH_PARAM", 1.0)]}, "--param: NO_SUCH_PARAM.*unknown parameter"),
    ({"params": [("MAV_SYS_ID", 9.0)]}, "--param: MAV_SYS_ID.*read-only"),
    ({"mission": "bad"}, "bad.waypoints"),
    ({"mission": "missing"}, "none.plan: cannot read"),
])
def test_build_stack_refuses_bad_input_before_the_compile(tmp_path, kw, match):
    """A mistake is a ConfigError naming what is wrong, raised before ``before_compile`` (where the daemon binds its
    sockets and then compiles)."""
    if kw.get("mission") == "bad":
        kw["mission"] = tmp_path / "bad.waypoints"
        kw["mission"].write_text("QGC WPL 110\n0\t1\t3\t16\t0\t0\t0\t0\t95.0\t8.5\t10\t1\n")    # latitude 95
    elif kw.get("mission") == "missing":
        kw["mission"] = tmp_path / "none.plan"
    reached = []
    with pytest.raises(ConfigError, match=match):
        build_stack(before_compile=lambda: reached.append(True), **kw)
    assert reached == []


def _packed(sysid: int, seq: int) -> bytes:
    mav = M.MAVLink(None, srcSystem=sysid, srcComponent=1)
    mav.seq = seq
    return bytes(M.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3).pack(mav))


def test_tlogs_record_a_message_sent_on_two_links_once_and_each_link_in_its_file(tmp_path):
    from pymavlink import mavutil

    a, b = _packed(1, 7), _packed(1, 200)           # one message packed for two links: other seq and checksum
    assert a != b and packet_key(a) == packet_key(b) != packet_key(_packed(2, 7))
    usec = iter(range(1_700_000_000_000_000, 1_800_000_000_000_000, 1000))
    one = Tlogs(tmp_path / "one.tlog", False, ["gcs", "api"], lambda: next(usec))
    per = Tlogs(tmp_path / "per.tlog", True, ["gcs", "api"], lambda: next(usec))
    for tl in (one, per):
        batch: dict = {}
        tl.sent(a, 0, batch)
        tl.sent(b, 1, batch)
        tl.sent(_packed(1, 8), 0, {})                # the next batch: the same message again is a new record
        tl.received(_packed(245, 3), 1)
        tl.flush()
        tl.close()
    assert [w.packets for w in one.writers] == [3] and [w.packets for w in per.writers] == [2, 2]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["one.tlog", "per.api.tlog", "per.gcs.tlog"]
    log = mavutil.mavlink_connection(str(tmp_path / "per.api.tlog"))
    got = [(m.get_srcSystem(), m.get_seq()) for m in iter(lambda: log.recv_match(type="HEARTBEAT"), None)]
    assert got == [(1, 200), (245, 3)]
    assert not Tlogs(None, False, ["gcs"], lambda: 0).active


def test_open_links_closes_what_it_opened_when_one_cannot_bind():
    from fahex_sitl.testing import free_udp_port

    free = free_udp_port()
    first = LinkConfig("first", ("127.0.0.1", free), ("127.0.0.1", 9))
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        with pytest.raises(ConfigError, match=f"link second.*cannot bind UDP 127.0.0.1:{port}") as err:
            open_links([first, LinkConfig("second", ("127.0.0.1", port))], sysid=1)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as again:   # the first link's port was given back
        again.bind(("127.0.0.1", free))                                   # (while the traceback is still held)
    del err
    links = open_links([first, LinkConfig("listen", ("127.0.0.1", 0))], sysid=3)
    try:
        assert [ln.index for ln in links] == [0, 1] and links[0].remote == ("127.0.0.1", 9)
        assert all(ln.tx.srcSystem == 3 for ln in links) and links[1].remote is None
    finally:
        for ln in links:
            ln.close()
