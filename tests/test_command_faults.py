"""Commands a buggy or hostile ground station sends to a flying vehicle, over real UDP (docs/mavlink.md,
"Commands"), and MAVFTP on a file name that is not UTF-8 ("FTP"). Each is refused with its MAV_RESULT and a
STATUSTEXT saying why, and the vehicle keeps hovering where it was:

- altitude targets above the ceiling (NAV_TAKEOFF, DO_REPOSITION, DO_ORBIT at 1e9 m);
- COMMAND_INT positions in a local frame (DO_REPOSITION, DO_ORBIT, NAV_LAND in MAV_FRAME_LOCAL_NED);
- a SET_MESSAGE_INTERVAL beyond what MESSAGE_INTERVAL can carry (3e9 µs), after which GET_MESSAGE_INTERVAL still
  answers;
- COMMAND_INT y = INT32_MIN (−214.7°) with x = INT32_MAX, and ±inf parameters, which are not "not given".

The SITL runs in server mode (``--listen``), one flying vehicle for the module (take-off to 5 m, Hold).
"""

from __future__ import annotations

import math
import os
import struct

import pytest
from pymavlink.dialects.v20 import common as C

from sitl_helpers import Sitl, command, connect, drain, free_udp_port, wait_heartbeat, wait_msg, warm_numba_cache

pytestmark = pytest.mark.slow

INT32_MAX, INT32_MIN = 2**31 - 1, -(2**31)
HOVER_M = 5.0


@pytest.fixture(scope="module")
def flying(tmp_path_factory):
    """(sitl, conn): a vehicle hovering at 5 m in Hold, and a ground station on its --listen link."""
    warm_numba_cache()
    port = free_udp_port()
    tmp = tmp_path_factory.mktemp("command_faults")
    with Sitl("--no-gcs", "--no-api", "--listen", f"127.0.0.1:{port}", "--param", f"MIS_TAKEOFF_ALT={HOVER_M}",
              "--param", "COM_DISARM_PRFLT=-1", tmp=tmp) as sitl:
        conn = connect(f"udpout:127.0.0.1:{port}")
        wait_heartbeat(conn)
        assert command(conn, C.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan) == 0
        assert command(conn, C.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
        wait_msg(conn, "HEARTBEAT", lambda m: m.custom_mode == 0x03040000 and m.base_mode & 128, timeout=60.0,
                 keepalive=True)
        yield sitl, conn
        assert sitl.stop() == 0
        assert sitl.stats.get("handler_errors", 0) == 0 and sitl.stats.get("pack_errors", 0) == 0


def _answer(conn, send, cmd: int) -> tuple[int, str]:
    """Send one command (``send()``), return its ACK result and, for a refusal, the STATUSTEXT that follows it."""
    drain(conn)
    send()
    ack = wait_msg(conn, "COMMAND_ACK", lambda m: m.command == cmd and m.target_system == conn.mav.srcSystem,
                   timeout=10.0)
    if ack.result == C.MAV_RESULT_ACCEPTED:
        return ack.result, ""
    return ack.result, wait_msg(conn, "STATUSTEXT", timeout=10.0).text


def _long(conn, cmd: int, *p: float) -> tuple[int, str]:
    p = list(p) + [0.0] * (7 - len(p))
    return _answer(conn, lambda: conn.mav.command_long_send(1, 1, cmd, 0, *p), cmd)


def _int(conn, cmd: int, frame: int, x: int, y: int, z: float, p=(0.0, 0.0, 0.0, math.nan)) -> tuple[int, str]:
    return _answer(conn, lambda: conn.mav.command_int_send(1, 1, frame, cmd, 0, 0, *p, x, y, z), cmd)


def _hovering(conn) -> None:
    """Still in Hold at 5 m over the take-off point, not climbing or flying off."""
    drain(conn)
    hb = wait_msg(conn, "HEARTBEAT", lambda m: m.get_srcComponent() == 1, timeout=10.0)
    assert hb.custom_mode == 0x03040000 and hb.base_mode & C.MAV_MODE_FLAG_SAFETY_ARMED
    g = wait_msg(conn, "GLOBAL_POSITION_INT", timeout=10.0)
    # 0.5 m and 0.5 m/s: the hover's own spread is a few cm (the cascade's steady state), a target taken would move
    # the vehicle by metres
    assert abs(g.relative_alt / 1000.0 - HOVER_M) < 0.5 and math.hypot(g.vx, g.vy, g.vz) < 50, g
    assert abs(g.lat - 473977420) < 50 and abs(g.lon - 85455940) < 80, g


def test_altitude_targets_above_the_ceiling_are_denied(flying):
    _, conn = flying
    nan = math.nan
    cases = [
        (C.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, nan, nan, nan, 1e9)),
        (C.MAV_CMD_DO_REPOSITION, (-1, 1, 0, nan, nan, nan, 1e9)),
        (C.MAV_CMD_DO_ORBIT, (5.0, 1.0, nan, nan, nan, nan, 1e9)),
    ]
    for cmd, p in cases:
        result, text = _long(conn, cmd, *p)
        assert result == C.MAV_RESULT_DENIED, (cmd, result, text)
        assert "ceiling" in text, text
    result, text = _int(conn, C.MAV_CMD_DO_REPOSITION, C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, INT32_MAX, INT32_MAX,
                        600.0, (-1, 1, 0, nan))
    assert result == C.MAV_RESULT_DENIED and "ceiling" in text
    _hovering(conn)


def test_command_int_positions_in_a_local_frame_are_unsupported(flying):
    _, conn = flying
    for cmd in (C.MAV_CMD_DO_REPOSITION, C.MAV_CMD_DO_ORBIT, C.MAV_CMD_NAV_LAND):
        p = (5.0, 1.0, math.nan, math.nan) if cmd == C.MAV_CMD_DO_ORBIT else (-1, 1, 0, math.nan)
        result, text = _int(conn, cmd, C.MAV_FRAME_LOCAL_NED, 100000, 100000, -HOVER_M, p)
        assert result == C.MAV_RESULT_UNSUPPORTED, (cmd, result, text)
        assert text.endswith("frame LOCAL_NED unsupported"), text
    _hovering(conn)


def test_message_interval_beyond_int32_is_denied_and_intervals_still_read(flying):
    _, conn = flying
    mid = C.MAVLINK_MSG_ID_ATTITUDE
    result, text = _long(conn, C.MAV_CMD_SET_MESSAGE_INTERVAL, mid, 3e9)
    assert result == C.MAV_RESULT_DENIED and "INT32_MAX" in text, text
    drain(conn)
    conn.mav.command_long_send(1, 1, C.MAV_CMD_GET_MESSAGE_INTERVAL, 0, mid, 0, 0, 0, 0, 0, 0)
    reply = wait_msg(conn, "MESSAGE_INTERVAL", lambda m: m.message_id == mid, timeout=10.0)
    assert reply.interval_us == 50_000          # ATTITUDE's default, 20 Hz, as before the refused request
    result, _ = _long(conn, C.MAV_CMD_SET_MESSAGE_INTERVAL, mid, float(INT32_MAX))   # the longest that fits
    assert result == C.MAV_RESULT_ACCEPTED
    drain(conn)
    conn.mav.command_long_send(1, 1, C.MAV_CMD_GET_MESSAGE_INTERVAL, 0, mid, 0, 0, 0, 0, 0, 0)
    assert wait_msg(conn, "MESSAGE_INTERVAL", lambda m: m.message_id == mid, timeout=10.0).interval_us == INT32_MAX
    assert _long(conn, C.MAV_CMD_SET_MESSAGE_INTERVAL, mid, 0)[0] == C.MAV_RESULT_ACCEPTED   # back to the default


def test_int32_min_and_infinite_parameters_are_not_taken_as_not_given(flying):
    _, conn = flying
    result, text = _int(conn, C.MAV_CMD_DO_REPOSITION, C.MAV_FRAME_GLOBAL_INT, INT32_MAX, INT32_MIN, math.nan,
                        (-1, 1, 0, math.nan))
    assert result == C.MAV_RESULT_DENIED and "out of range" in text, text
    for cmd, p, which in [(C.MAV_CMD_DO_REPOSITION, (-1, 1, 0, math.nan, math.inf, 8.5, 500.0), "param5"),
                          (C.MAV_CMD_DO_REPOSITION, (-1, 1, 0, math.nan, math.nan, math.nan, -math.inf), "param7"),
                          (C.MAV_CMD_NAV_LAND, (0, 0, 0, -math.inf, math.nan, math.nan, 0), "param4"),
                          (C.MAV_CMD_DO_ORBIT, (math.inf, 1, math.nan, math.nan, math.nan, math.nan, 500), "param1")]:
        result, text = _long(conn, cmd, *p)
        assert result == C.MAV_RESULT_DENIED and text.endswith(f"{which} is infinite"), (cmd, result, text)
    result, text = _int(conn, C.MAV_CMD_DO_REPOSITION, C.MAV_FRAME_GLOBAL_INT, 473977420, 85455940, math.inf,
                        (-1, 1, 0, math.nan))
    assert result == C.MAV_RESULT_DENIED and text.endswith("param7 is infinite"), text
    _hovering(conn)


def _ftp(conn, opcode: int, path: bytes, seq: int, offset: int = 0) -> tuple[int, bytes]:
    """One MAVFTP request (PX4's header) and its reply: (opcode of the reply, its data)."""
    hdr = struct.pack("<HBBBBBBI", seq, 0, opcode, len(path), 0, 0, 0, offset)
    drain(conn)
    conn.mav.file_transfer_protocol_send(0, 1, 1, list((hdr + path).ljust(251, b"\0")))
    reply = wait_msg(conn, "FILE_TRANSFER_PROTOCOL", lambda m: m.payload[0] | m.payload[1] << 8 == seq + 1,
                     timeout=10.0)
    payload = bytes(reply.payload)
    return payload[3], payload[12:12 + payload[4]]


def test_ftp_lists_and_opens_a_file_name_that_is_not_utf8(flying):
    sitl, conn = flying
    name = b"flight-\xff\xfe-\xe9t\xe9.ulg"              # Latin-1 bytes: not UTF-8
    log_dir = os.fsencode(sitl.log_dir)
    os.makedirs(log_dir, exist_ok=True)
    with open(os.path.join(log_dir, name), "wb") as f:
        f.write(b"x" * 1234)
    op, data = _ftp(conn, 3, b"/log", seq=10)              # ListDirectory
    assert op == 128, data                                # ACK
    assert b"F" + name + b"\t1234" in data.split(b"\0")
    op, data = _ftp(conn, 4, b"/log/" + name, seq=20)      # OpenFileRO, as listed
    assert op == 128 and struct.unpack("<I", data[:4])[0] == 1234
    assert _ftp(conn, 1, b"", seq=30)[0] == 128            # TerminateSession
