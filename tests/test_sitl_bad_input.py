"""Hostile and broken input over real UDP, while the vehicle flies: random and truncated bytes, bad CRCs, unknown
message ids, mission items out of range or NaN, wrong sequence numbers, an upload abandoned halfway, a second
uploader, commands with absurd parameters. Each gets its proper result code or is dropped; the vehicle keeps
hovering where it was and the stored mission stays the one preloaded.

The SITL runs in server mode (``--listen``): both clients use ``udpout:`` and the vehicle answers whoever talks.
"""

from __future__ import annotations

import math
import random
import socket
import time

import pytest
from pymavlink.dialects.v20 import common as C

from fahex_sitl.mission.files import load_mission
from fahex_sitl.mission.items import Mission, MissionItem
from sitl_helpers import (
    MISSIONS, Sitl, command, connect, download_mission, drain, free_udp_port, mavlink, upload_mission,
    wait_heartbeat, wait_msg, warm_numba_cache,
)

pytestmark = pytest.mark.slow

LAT, LON = 473977420, 85455940


@pytest.fixture(scope="module", autouse=True)
def _warm():
    warm_numba_cache()


def _for(conn):
    """Only messages addressed to this client (both clients hear everything the listen link sends)."""
    return lambda m: getattr(m, "target_system", conn.mav.srcSystem) == conn.mav.srcSystem


def _ack(conn, timeout: float = 10.0):
    f = _for(conn)
    return wait_msg(conn, "MISSION_ACK", f, timeout=timeout)


def _request(conn, seq=None, timeout: float = 5.0):
    f = _for(conn)
    return wait_msg(conn, "MISSION_REQUEST_INT", lambda m: f(m) and (seq is None or m.seq == seq), timeout=timeout)


def _send_bad_item(conn, item: MissionItem) -> int:
    """COUNT 2, answer request 0 with ``item``; returns the MISSION_ACK type."""
    conn.mav.mission_count_send(conn.target_system, 1, 2, 0)
    _request(conn, 0)
    conn.mav.send(item.to_mission_item_int(conn.target_system, 1))
    return _ack(conn).type


def _hovering(conn, alt: float = 8.0) -> bool:
    g = wait_msg(conn, "GLOBAL_POSITION_INT", timeout=10.0)
    hb = wait_msg(conn, "HEARTBEAT", lambda m: m.get_srcComponent() == 1, timeout=10.0)
    return (abs(g.relative_alt / 1000.0 - alt) < 0.5 and abs(g.lat - LAT) < 50 and abs(g.lon - LON) < 80
            and bool(hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED))


def _frame(payload_len: int, msgid: int, seed: int) -> bytes:
    """A MAVLink 2 frame with a valid header shape (any CRC): for ids nobody knows."""
    rnd = random.Random(seed)
    body = bytes(rnd.randrange(256) for _ in range(payload_len))
    hdr = bytes([0xFD, payload_len, 0, 0, rnd.randrange(256), 245, 190,
                 msgid & 0xFF, (msgid >> 8) & 0xFF, (msgid >> 16) & 0xFF])
    return hdr + body + bytes([rnd.randrange(256), rnd.randrange(256)])


def test_bad_input_is_answered_without_harm(tmp_path):
    port = free_udp_port()
    square = load_mission(MISSIONS / "square.waypoints")
    with Sitl("--no-gcs", "--no-api", "--listen", f"127.0.0.1:{port}", "--mission", str(MISSIONS /
              "square.waypoints"), "--param", "MIS_TAKEOFF_ALT=8", "--param", "COM_DISARM_PRFLT=-1",
              tmp=tmp_path) as sitl:
        a = connect(f"udpout:127.0.0.1:{port}", 245, 190)
        b = connect(f"udpout:127.0.0.1:{port}", 246, 190)
        wait_heartbeat(a)
        wait_heartbeat(b)
        assert download_mission(a).items == tuple(it.replace(current=0) for it in square)
        # take off and hover at 8 m (MIS_TAKEOFF_ALT) in Hold
        assert command(a, C.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan) == 0
        assert command(a, C.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
        wait_msg(a, "HEARTBEAT", lambda m: m.custom_mode == 0x03040000 and m.base_mode & 128, timeout=60.0,
                 keepalive=True)
        assert _hovering(a)

        # ---- garbage on the wire -----------------------------------------------------------------------------
        raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        rnd = random.Random(5)
        tx = C.MAVLink(None, srcSystem=245, srcComponent=190)
        disarm = bytearray(C.MAVLink_command_long_message(1, 1, C.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196,
                                                          0, 0, 0, 0, 0).pack(tx))
        disarm[-1] ^= 0x5A                                           # bad CRC: a forced disarm that must not act
        read = bytes(C.MAVLink_param_request_read_message(1, 1, b"MIS_TAKEOFF_ALT", -1).pack(tx))
        for i in range(300):
            raw.sendto(bytes(rnd.randrange(256) for _ in range(rnd.randrange(1, 400))), ("127.0.0.1", port))
            if i % 10 == 0:
                raw.sendto(bytes(disarm), ("127.0.0.1", port))
                raw.sendto(read[:rnd.randrange(1, len(read) - 1)], ("127.0.0.1", port))     # truncated
                raw.sendto(_frame(rnd.randrange(0, 255), 0xABCDE + i, i), ("127.0.0.1", port))  # unknown id
                raw.sendto(bytes([0xFD, 255]) + b"\x00" * 5, ("127.0.0.1", port))           # claims 255 bytes
        raw.sendto(read, ("127.0.0.1", port))                        # a good one after all that is answered
        pv = wait_msg(a, "PARAM_VALUE", lambda m: m.param_id == "MIS_TAKEOFF_ALT", timeout=10.0)
        assert pv.param_value == 8.0
        raw.close()
        assert _hovering(a)

        # ---- bad mission items: proper MAV_MISSION_RESULT, stored plan untouched -----------------------------------
        good = square[1]
        cases = [
            (good.replace(x=950_000_000), C.MAV_MISSION_INVALID_PARAM5_X),          # latitude 95°
            (good.replace(y=-1_900_000_000), C.MAV_MISSION_INVALID_PARAM6_Y),       # longitude −190°
            (good.replace(z=math.nan), C.MAV_MISSION_INVALID_PARAM7),               # NaN altitude
            (good.replace(param1=-3.0), C.MAV_MISSION_INVALID_PARAM1),              # negative hold time
            (good.replace(param2=math.inf), C.MAV_MISSION_INVALID_PARAM2),          # infinite radius
            (good.replace(command=C.MAV_CMD_DO_SET_SERVO), C.MAV_MISSION_UNSUPPORTED),
            (good.replace(frame=C.MAV_FRAME_LOCAL_NED), C.MAV_MISSION_UNSUPPORTED_FRAME),
        ]
        for item, expect in cases:
            assert _send_bad_item(a, item.replace(seq=0)) == expect, item
        a.mav.mission_count_send(a.target_system, 1, 5000, 0)                       # too many
        assert _ack(a).type == C.MAV_MISSION_NO_SPACE
        a.mav.mission_count_send(a.target_system, 1, 3, 7)                          # unknown mission type
        assert _ack(a).type == C.MAV_MISSION_UNSUPPORTED
        assert download_mission(a).items == tuple(it.replace(current=0) for it in square)

        # ---- wrong sequence numbers: re-requested, then the upload completes -----------------------------------
        a.mav.mission_count_send(a.target_system, 1, len(square), 0)
        _request(a, 0)
        a.mav.send(square[2].to_mission_item_int(a.target_system, 1))              # seq 2 instead of 0
        _request(a, 0)                                                             # asked again for 0
        a.mav.send(square[0].to_mission_item_int(a.target_system, 1))
        _request(a, 1)
        a.mav.send(square[0].to_mission_item_int(a.target_system, 1))              # duplicate of 0
        _request(a, 1)
        for seq in range(1, len(square)):
            a.mav.send(square[seq].to_mission_item_int(a.target_system, 1))
            if seq < len(square) - 1:
                _request(a, seq + 1)
        assert _ack(a).type == C.MAV_MISSION_ACCEPTED

        # ---- an upload abandoned halfway: retries, then cancelled; old plan kept -------------------------------
        other = Mission.from_items([square[0], square[3], square[5]])
        a.mav.mission_count_send(a.target_system, 1, len(other), 0)
        _request(a, 0)
        a.mav.send(other[0].to_mission_item_int(a.target_system, 1))
        _request(a, 1)
        t0 = time.monotonic()
        _request(a, 1)                                                             # re-sent on timeout ...
        assert _ack(a, timeout=10.0).type == C.MAV_MISSION_OPERATION_CANCELLED     # ... then given up
        assert time.monotonic() - t0 > 0.5                                        # it waited for the retries
        assert download_mission(a).items == tuple(it.replace(current=0) for it in square)

        # ---- a second uploader while an upload runs: DENIED, the first completes -------------------------------
        a.mav.mission_count_send(a.target_system, 1, len(square), 0)
        _request(a, 0)
        drain(b)                  # b has not read for a while: empty its socket buffer first
        b.mav.mission_count_send(b.target_system, 1, 2, 0)
        assert _ack(b).type == C.MAV_MISSION_DENIED
        b.mav.send(other[1].replace(seq=0).to_mission_item_int(b.target_system, 1))
        assert _ack(b).type == C.MAV_MISSION_DENIED
        b.mav.mission_clear_all_send(b.target_system, 1, 0)
        assert _ack(b).type == C.MAV_MISSION_DENIED
        for seq in range(len(square)):
            a.mav.send(square[seq].to_mission_item_int(a.target_system, 1))
            if seq < len(square) - 1:
                _request(a, seq + 1)
        assert _ack(a).type == C.MAV_MISSION_ACCEPTED
        assert upload_mission(b, other) == C.MAV_MISSION_ACCEPTED                  # now b may; then a puts back
        assert upload_mission(a, square) == C.MAV_MISSION_ACCEPTED
        assert download_mission(b).items == tuple(it.replace(current=0) for it in square)

        # ---- commands with absurd parameters: refused, never executed, never fatal -----------------------------
        assert command(a, 12345, 1, 2, 3) == C.MAV_RESULT_UNSUPPORTED
        assert command(a, C.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, math.inf) == C.MAV_RESULT_DENIED
        assert command(a, C.MAV_CMD_DO_REPOSITION, -1, 1, 0, 0, 1e9, 1e9, 10) == C.MAV_RESULT_DENIED
        assert command(a, C.MAV_CMD_MISSION_START, 1e9, 0) == C.MAV_RESULT_DENIED
        assert command(a, C.MAV_CMD_DO_SET_MISSION_CURRENT, 99) == C.MAV_RESULT_FAILED
        assert command(a, C.MAV_CMD_SET_MESSAGE_INTERVAL, math.nan, 1000) == C.MAV_RESULT_DENIED
        assert command(a, C.MAV_CMD_DO_SET_MODE, 1, 99, 99) == C.MAV_RESULT_UNSUPPORTED
        assert command(a, C.MAV_CMD_COMPONENT_ARM_DISARM, 0) == C.MAV_RESULT_DENIED   # disarm in the air
        a.mav.set_position_target_local_ned_send(0, 1, 1, C.MAV_FRAME_LOCAL_NED, 0, math.nan, math.inf, 1e30,
                                                 0, 0, 0, 0, 0, 0, 0, 0)
        a.mav.set_attitude_target_send(0, 1, 1, 0, [0, 0, 0, 0], 0, 0, 0, 0.5)
        a.mav.set_mode_send(1, 1, 0x0B0B0000)                                      # no such PX4 mode
        time.sleep(0.2)
        assert _hovering(a)
        hb = wait_msg(a, "HEARTBEAT", lambda m: m.get_srcComponent() == 1)
        assert hb.custom_mode == 0x03040000                                        # still Hold
        assert sitl.stop() == 0
    st = sitl.stats
    assert st["rx_bad"] > 100 and st["rx_unknown"] >= 25
    assert st.get("handler_errors", 0) == 0 and st.get("pack_errors", 0) == 0
    assert st["reason"] == "SIGTERM"
