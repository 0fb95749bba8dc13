"""The generic MAVLink command protocol (:mod:`fahex_sitl.mavlink.command_server`) on its own: a handler table of plain
functions, no vehicle. One ACK per command to its sender, UNSUPPORTED without a handler, DENIED (and a STATUSTEXT)
when the parameters break the handler, retries answered from the cache and not executed again, request commands
always served, COMMAND_INT x/y decoded, the refusals made before any handler (±inf, frames, PX4's sentinels), and
the result code passed through as the handler gave it."""

from __future__ import annotations

import math
import os
from types import SimpleNamespace

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as M  # noqa: E402

from fahex_sitl.mavlink.command_server import (  # noqa: E402
    DUPLICATE_WINDOW_INT_S, DUPLICATE_WINDOW_S, GLOBAL_FRAMES, CommandServer, Out,
)
from fahex_sitl.mission.items import INT32_MAX  # noqa: E402

GCS = (245, 190)
_TX = M.MAVLink(None, srcSystem=GCS[0], srcComponent=GCS[1])
_RX = M.MAVLink(None)


def _wire(msg):
    """The message as the server receives it: packed by a ground station and parsed back."""
    (back,) = _RX.parse_buffer(msg.pack(_TX))
    return back


def _long(cmd: int, *p: float, confirmation: int = 0):
    p = list(p) + [0.0] * (7 - len(p))
    return _wire(M.MAVLink_command_long_message(1, 1, cmd, confirmation, *p))


def _server():
    calls = []

    def record(result, text=""):
        def handler(c, now, link):
            calls.append(c)
            return SimpleNamespace(result=result, text=text), [Out(link, M.MAVLink_system_time_message(0, 0))]
        return handler

    def broken(c, now, link):
        raise ValueError("cannot convert float NaN to integer")

    handlers = {M.MAV_CMD_NAV_LAND: record(M.MAV_RESULT_ACCEPTED),
                M.MAV_CMD_NAV_TAKEOFF: record(M.MAV_RESULT_TEMPORARILY_REJECTED, "Takeoff: not armed"),
                M.MAV_CMD_DO_WINCH: record(M.MAV_RESULT_IN_PROGRESS),
                M.MAV_CMD_REQUEST_MESSAGE: record(M.MAV_RESULT_ACCEPTED),
                M.MAV_CMD_DO_REPOSITION: record(M.MAV_RESULT_ACCEPTED),
                M.MAV_CMD_DO_SET_HOME: broken}
    return CommandServer(handlers), calls


def _text(msg) -> str:
    t = msg.text
    return t.decode() if isinstance(t, bytes) else t


def _ack(out):
    acks = [o for o in out if o.msg.get_type() == "COMMAND_ACK"]
    assert len(acks) == 1, out
    return acks[0]


def test_ack_unsupported_denied_and_result_codes():
    srv, calls = _server()
    out = srv.handle(_long(M.MAV_CMD_NAV_LAND), 10.0, 2)
    ack = _ack(out)
    assert ack.link == 2 and ack.msg.result == M.MAV_RESULT_ACCEPTED
    assert (ack.msg.command, ack.msg.target_system, ack.msg.target_component) == (M.MAV_CMD_NAV_LAND, *GCS)
    assert out[0] is ack and out[-1].msg.get_type() == "SYSTEM_TIME" and len(out) == 2   # ACK first, then extras
    assert _ack(srv.handle(_long(M.MAV_CMD_DO_WINCH), 10.0, 0)).msg.result == M.MAV_RESULT_IN_PROGRESS
    out = srv.handle(_long(M.MAV_CMD_NAV_TAKEOFF), 10.0, 0)
    assert _ack(out).msg.result == M.MAV_RESULT_TEMPORARILY_REJECTED
    (text,) = [o for o in out if o.msg.get_type() == "STATUSTEXT"]
    assert text.link is None and text.msg.severity == M.MAV_SEVERITY_WARNING and "not armed" in _text(text.msg)
    out = srv.handle(_long(M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, 47.0, 8.0, 500.0), 10.0, 0)
    assert _ack(out).msg.result == M.MAV_RESULT_DENIED
    assert any(o.msg.get_type() == "STATUSTEXT" and "Command 179" in _text(o.msg) for o in out)
    assert _ack(srv.handle(_long(M.MAV_CMD_DO_ORBIT), 10.0, 0)).msg.result == M.MAV_RESULT_UNSUPPORTED
    assert srv.counters["commands"] == 5 and srv.counters["commands_unsupported"] == 1
    assert len(calls) == 3


def test_retries_answered_once_executed_once():
    srv, calls = _server()
    first = _long(M.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, confirmation=0)
    srv.handle(first, 10.0, 0)
    retry = _long(M.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, confirmation=1)   # NaN params: same bits, same command
    assert _ack(srv.handle(retry, 10.0 + 0.5 * DUPLICATE_WINDOW_S, 0)).msg.result == M.MAV_RESULT_ACCEPTED
    assert len(calls) == 1 and srv.counters["commands_duplicate"] == 1
    srv.handle(first, 10.5, 0)                     # confirmation 0: a new command, executed
    assert len(calls) == 2
    srv.handle(retry, 10.5 + 1.01 * DUPLICATE_WINDOW_S, 0)   # too late to be a retry: executed again
    assert len(calls) == 3
    for _ in range(2):                             # a request is always served: its answer may have been lost
        srv.handle(_long(M.MAV_CMD_REQUEST_MESSAGE, 2, confirmation=1), 20.0, 0)
    assert len(calls) == 5


def _int(frame: int, cmd: int, x: int, y: int, z: float = 0.0, p=(0, 0, 0, 0)):
    return _wire(M.MAVLink_command_int_message(1, 1, frame, cmd, 0, 0, *p, x, y, z))


def test_command_int_decoded_and_deduplicated():
    srv, calls = _server()
    msg = _int(M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_DO_REPOSITION, 473977420, 85455940, 12.5,
               (-1, 0, 0, math.nan))
    srv.handle(msg, 10.0, 0)
    (c,) = calls
    assert c.is_int and c.relative_alt and c.global_frame and c.src == GCS
    assert abs(c.p[4] - 47.397742) < 1e-7 and abs(c.p[5] - 8.545594) < 1e-7 and c.p[6] == 12.5   # the e7 quantum
    srv.handle(msg, 10.0 + 0.5 * DUPLICATE_WINDOW_INT_S, 0)     # identical COMMAND_INT this soon: a retry
    assert len(calls) == 1
    srv.handle(msg, 10.0 + 1.5 * DUPLICATE_WINDOW_INT_S, 0)
    assert len(calls) == 2
    # not given: x and y both INT32_MAX (PX4); one alone is a value (214.7°, for the handler to refuse)
    srv.handle(_int(M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_DO_REPOSITION, INT32_MAX, INT32_MAX), 20.0, 0)
    assert math.isnan(calls[-1].p[4]) and math.isnan(calls[-1].p[5])
    srv.handle(_int(M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_DO_REPOSITION, 473977420, INT32_MAX), 21.0, 0)
    assert abs(calls[-1].p[5] - 214.7483647) < 1e-7
    # a command without a position in a local frame: x/y are metres · 1e4
    srv.handle(_int(M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_REQUEST_MESSAGE, 25000, -10000, -3.0), 30.0, 0)
    assert calls[-1].p[4:] == (2.5, -1.0, -3.0) and not calls[-1].relative_alt


def test_refusals_before_the_handler():
    """±inf, COMMAND_INT positions in a frame that is not global, INT32_MAX in a COMMAND_LONG's param5/6 and a NaN
    sent as integer x/y are refused before the handler runs, each with its result and a STATUSTEXT saying why."""
    srv, calls = _server()
    cases = [
        (_long(M.MAV_CMD_NAV_LAND, 0, 0, 0, math.inf), M.MAV_RESULT_DENIED, "NAV_LAND: param4 is infinite"),
        (_long(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, 0, 0, 0, -math.inf), M.MAV_RESULT_DENIED, "param7 is infinite"),
        (_long(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, 0, float(INT32_MAX), float(INT32_MAX), 10), M.MAV_RESULT_DENIED,
         "param5/6 are INT32_MAX"),
        (_int(M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_DO_REPOSITION, 0x7FF80000, 0x7FF80000), M.MAV_RESULT_DENIED,
         "NaN sent as integers"),
        (_int(M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_NAV_LAND, 0, 0, math.inf), M.MAV_RESULT_DENIED, "param7"),
    ]
    for frame in (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_FRAME_BODY_FRD, M.MAV_FRAME_MISSION,
                  M.MAV_FRAME_LOCAL_ENU, 19, 200):
        for cmd in (M.MAV_CMD_DO_REPOSITION, M.MAV_CMD_NAV_LAND, M.MAV_CMD_NAV_TAKEOFF):
            cases.append((_int(frame, cmd, 100000, 100000, 10.0), M.MAV_RESULT_UNSUPPORTED, "unsupported"))
    for i, (msg, result, why) in enumerate(cases):
        out = srv.handle(msg, 100.0 + 10 * i, 0)
        assert _ack(out).msg.result == result, (msg, out)
        (text,) = [o for o in out if o.msg.get_type() == "STATUSTEXT"]
        assert why in _text(text.msg), (why, _text(text.msg))
    assert _text(text.msg) == "NAV_TAKEOFF: frame 200 unsupported"
    assert not calls and srv.counters["commands_refused"] == len(cases)
    for frame in sorted(GLOBAL_FRAMES):                           # every global frame reaches the handler
        srv.handle(_int(frame, M.MAV_CMD_DO_REPOSITION, 473977420, 85455940, 10.0), 1000.0 + frame, 0)
    assert len(calls) == len(GLOBAL_FRAMES)
