"""Soak and crash safety: a short as-fast-as-possible soak with a looping mission keeps the SITL's
memory flat and its counters clean; a SITL killed with SIGKILL mid-flight leaves a ``.tlog`` readable up to its last
second, both directions included. The one-hour soak is ``fahex-sitl bench --soak 1``."""

from __future__ import annotations

import math
import struct
import time

import pytest

from fahex_sitl.mission.files import load_mission
from sitl_helpers import (
    MISSIONS, Sitl, command, connect, free_udp_port, mavlink, upload_mission, wait_heartbeat, wait_msg,
    warm_numba_cache,
)

pytestmark = pytest.mark.slow

GCS_SYSID = 245


@pytest.fixture(scope="module", autouse=True)
def _warm():
    warm_numba_cache()


def test_short_soak_memory_flat_and_no_errors():
    from fahex_sitl.perf.soak import failures, run_soak

    out = run_soak(sim_hours=10 / 60, sample_s=0.25, max_wall_s=120.0)
    print({k: v for k, v in out.items() if k != "daemon"})
    assert not failures(out), failures(out)     # the soak's criterion: the whole time flown, flat memory, no error
    assert abs(out["sim_clock_drift_s"]) < 0.05                      # one 40 ms chunk at most
    assert out["mission_loops"] >= 3                                   # it really flew the loop
    assert out["armed_at_end"] is True
    assert out["rss_samples"] >= 4
    assert out["daemon"].get("handler_errors", 0) == 0 and out["daemon"].get("loop_errors", 0) == 0
    assert not out["warnings"], out["warnings"]


def test_soak_criterion_names_what_fails():
    """The criterion (one place: ``perf.soak.failures``) on the figures of a run that stopped early, counted errors
    and grew: each reason is named; the same figures within the limits pass."""
    from fahex_sitl.perf.soak import MAX_GROWTH_MB, failures, passed

    good = {"stop_reason": "sim_duration", "error_total": 0, "errors": {}, "memory_growth_mb": MAX_GROWTH_MB - 0.1}
    assert failures(good) == [] and passed(good)
    bad = {"stop_reason": "signal", "error_total": 2, "errors": {"handler_errors": 2},
           "memory_growth_mb": MAX_GROWTH_MB}
    got = failures(bad)
    assert len(got) == 3 and not passed(bad)
    assert "'signal'" in got[0] and "handler_errors" in got[1] and "memory grew" in got[2]
    assert not passed({**good, "memory_growth_mb": math.nan})        # no RSS sample: not flat, not passed


def _walk_tlog(data: bytes):
    """Split a tlog into (timestamp_us, frame) records by the MAVLink framing; returns (records, leftover bytes)."""
    recs, i = [], 0
    while i + 8 < len(data):
        (ts,) = struct.unpack(">Q", data[i:i + 8])
        stx = data[i + 8]
        if i + 10 > len(data):
            break
        ln = data[i + 9]
        if stx == 0xFD:
            if i + 11 > len(data):
                break
            size = 10 + ln + 2 + (13 if data[i + 10] & 0x01 else 0)
        elif stx == 0xFE:
            size = 6 + ln + 2
        else:
            raise AssertionError(f"no MAVLink frame at offset {i + 8}: 0x{stx:02x}")
        if i + 8 + size > len(data):
            break
        recs.append((ts, data[i + 8:i + 8 + size]))
        i += 8 + size
    return recs, len(data) - i


def test_sigkill_leaves_readable_tlog(tmp_path):
    from pymavlink import mavutil

    port = free_udp_port()
    tlog = tmp_path / "killed.tlog"
    conn = connect(f"udpout:127.0.0.1:{port}", sysid=GCS_SYSID)
    with Sitl("--no-gcs", "--no-api", "--listen", f"127.0.0.1:{port}", "--tlog", str(tlog),
              tmp=tmp_path, speedup=1.0) as sitl:
        wait_heartbeat(conn)
        assert upload_mission(conn, load_mission(MISSIONS / "square.waypoints")) == mavlink.MAV_MISSION_ACCEPTED
        assert command(conn, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
        assert command(conn, mavlink.MAV_CMD_MISSION_START, 0, 0) == mavlink.MAV_RESULT_ACCEPTED
        # mid-flight: airborne and past the takeoff item
        wait_msg(conn, "MISSION_CURRENT", lambda m: m.seq >= 1, timeout=60.0, keepalive=True)
        wait_msg(conn, "GLOBAL_POSITION_INT", lambda m: m.relative_alt > 3000, timeout=60.0, keepalive=True)
        t_end = time.monotonic() + 2.0
        while time.monotonic() < t_end:                       # keep both directions flowing up to the kill
            conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            conn.recv_match(blocking=True, timeout=0.2)
        kill_time = time.time()
        sitl.proc.kill()
        sitl.proc.wait(10)
        assert sitl.proc.returncode == -9
    conn.close()

    data = tlog.read_bytes()
    recs, leftover = _walk_tlog(data)
    assert len(recs) > 100
    assert leftover < 8 + 280                         # at most one record cut by the kill, never garbage
    stamps = [ts / 1e6 for ts, _ in recs]
    assert all(b >= a - 0.5 for a, b in zip(stamps, stamps[1:]))     # monotonic-ish
    assert abs(stamps[-1] - kill_time) < 1.0, (stamps[-1], kill_time)

    # pymavlink reads it to the end: every record parses, CRC checked
    log = mavutil.mavlink_connection(str(tlog))
    n, bad, srcs, last_ts = 0, 0, set(), None
    while True:
        m = log.recv_msg()
        if m is None:
            break
        if m.get_type() in ("BAD_DATA", "UNKNOWN") or m.get_type().startswith("UNKNOWN"):
            bad += 1
            continue
        n += 1
        srcs.add(m.get_srcSystem())
        last_ts = m._timestamp
    assert bad == 0
    assert n == len(recs)
    assert {GCS_SYSID, 1} <= srcs                     # both directions
    assert last_ts is not None and abs(last_ts - kill_time) < 1.0
    assert math.isclose(last_ts, stamps[-1], abs_tol=1e-3)
