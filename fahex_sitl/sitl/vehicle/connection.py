"""The vehicle's handlers of the messages that are neither commands, parameters nor mission items
(docs/mavlink.md): a ground station's HEARTBEAT, SET_MODE, the offboard setpoints, REQUEST_DATA_STREAM, TIMESYNC,
PING and the FTP fallback. :func:`table` binds them to a :class:`~fahex_sitl.sitl.vehicle.mavlink_vehicle.MavlinkVehicle`.

SET_MODE
    Decoded as PX4 ``custom_mode`` (main << 16 | sub << 24); never acknowledged (there is no ACK for it): the next
    HEARTBEAT shows the mode. A refusal sends a STATUSTEXT with the reason.
Setpoints
    SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT and SET_ATTITUDE_TARGET go to the autopilot's offboard input; a bad
    one is counted (``setpoint_bad``, ``setpoint_bad_frame``) and dropped.
REQUEST_DATA_STREAM
    The legacy stream request, mapped to the message groups ArduPilot uses
    (:data:`~fahex_sitl.sitl.vehicle.telemetry.DATA_STREAM_GROUPS`), on the link it came on.
TIMESYNC, PING
    TIMESYNC (tc1 = 0) is answered with our boot time in ns, PING requests (target 0) are echoed to the sender.
FILE_TRANSFER_PROTOCOL
    Without the daemon's file services every request gets a NAK (OpenFileRO: FileNotFound, others:
    UnknownCommand), so MAVProxy falls back to PARAM_REQUEST_LIST at once.
"""

from __future__ import annotations

import math
import struct
from functools import partial
from typing import Any, Callable

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from ...mavlink.command_server import Out
from ...mavlink.mission_server import statustext_msg
from .attitude_offboard import thrust_body_of
from .telemetry import DATA_STREAM_GROUPS
from ...mavlink.px4_modes import mode_from_custom_mode

__all__ = ["table"]

C = M = mavlink
_FTP_OPEN_RO, _FTP_NAK = 4, 129
_FTP_ERR_UNKNOWN, _FTP_ERR_NOT_FOUND = 7, 10
_GLOBAL_SETPOINT_FRAMES = (C.MAV_FRAME_GLOBAL_INT, C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                           C.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT)
_FRAME_GLOBAL = 5             # the autopilot's frame code of a setpoint already converted to local NED from global


def table(mv) -> dict[str, Callable[[Any, float, int], list[Out]]]:
    """Message type → ``handler(msg, now, link)`` for the vehicle ``mv``."""
    handlers = {"HEARTBEAT": _on_heartbeat, "SET_MODE": _on_set_mode,
                "SET_POSITION_TARGET_LOCAL_NED": _on_position_target,
                "SET_POSITION_TARGET_GLOBAL_INT": _on_position_target, "SET_ATTITUDE_TARGET": _on_attitude_target,
                "REQUEST_DATA_STREAM": _on_request_data_stream, "TIMESYNC": _on_timesync, "PING": _on_ping,
                "FILE_TRANSFER_PROTOCOL": _on_ftp}
    return {kind: partial(f, mv) for kind, f in handlers.items()}


def _on_heartbeat(mv, msg: Any, now: float, link: int) -> list[Out]:
    if msg.type == C.MAV_TYPE_GCS:
        mv.ap.gcs_heartbeat(now)
    return []


def _on_set_mode(mv, msg: Any, now: float, link: int) -> list[Out]:
    if msg.target_system != mv.sysid:
        return []
    mode = mode_from_custom_mode(msg.custom_mode) if msg.base_mode & C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED else None
    if mode is None:
        return [Out(None, statustext_msg(f"Mode 0x{msg.custom_mode:08x} not supported"))]
    v = mv.ap.set_mode(mode)
    return [Out(None, statustext_msg(v.text))] if not v.ok else []


def _global_setpoint_ned(mv, msg: Any) -> np.ndarray | None:
    """NED position of a SET_POSITION_TARGET_GLOBAL_INT (zeros when its position is ignored), None if invalid."""
    if (msg.type_mask & 7) == 7:
        return np.zeros(3)
    alt = float(msg.alt)
    alt_amsl = alt if int(msg.coordinate_frame) == C.MAV_FRAME_GLOBAL_INT else alt + mv.ap.home.alt_m
    if not (math.isfinite(alt_amsl) and abs(msg.lat_int) <= 900_000_000 and abs(msg.lon_int) <= 1_800_000_000):
        return None
    return mv.ap.frame.to_ned(msg.lat_int * 1e-7, msg.lon_int * 1e-7, alt_amsl)


def _on_position_target(mv, msg: Any, now: float, link: int) -> list[Out]:
    if not mv.for_us(msg):
        return []
    frame = int(msg.coordinate_frame)
    if msg.get_type() == "SET_POSITION_TARGET_GLOBAL_INT":
        if frame not in _GLOBAL_SETPOINT_FRAMES:
            mv.counters["setpoint_bad_frame"] += 1
            return []
        pos = _global_setpoint_ned(mv, msg)
        if pos is None:
            mv.counters["setpoint_bad"] += 1
            return []
        frame = _FRAME_GLOBAL
    else:
        pos = (msg.x, msg.y, msg.z)
    if not mv.ap.position_target(now, frame, msg.type_mask, pos, (msg.vx, msg.vy, msg.vz), msg.yaw, msg.yaw_rate):
        mv.counters["setpoint_bad"] += 1
    return []


def _on_attitude_target(mv, msg: Any, now: float, link: int) -> list[Out]:
    if not mv.for_us(msg):
        return []
    if not mv.ap.attitude_target(now, msg.type_mask, msg.q, msg.body_yaw_rate, msg.thrust,
                                 (msg.body_roll_rate, msg.body_pitch_rate), thrust_body_of(msg)):
        mv.counters["setpoint_bad"] += 1
    return []


def _on_request_data_stream(mv, msg: Any, now: float, link: int) -> list[Out]:
    if not mv.for_us(msg):
        return []
    hz = float(msg.req_message_rate) if msg.start_stop else 0.0
    sched = mv.links[link].schedule
    for mid in DATA_STREAM_GROUPS.get(int(msg.req_stream_id), ()):
        sched.set_rate(mid, hz, now)
    return []


def _on_timesync(mv, msg: Any, now: float, link: int) -> list[Out]:
    if msg.tc1 != 0:
        return []   # an answer to a request we never made
    return [Out(link, M.MAVLink_timesync_message(mv.clock.time_ns(now), msg.ts1))]


def _on_ping(mv, msg: Any, now: float, link: int) -> list[Out]:
    if msg.target_system != 0 or msg.target_component != 0:
        return []   # a reply (to someone else's ping) or not for us
    return [Out(link, M.MAVLink_ping_message(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()))]


def _on_ftp(mv, msg: Any, now: float, link: int) -> list[Out]:
    if msg.target_system not in (0, mv.sysid) or msg.target_component not in (0, mv.compid):
        return []
    payload = bytes(bytearray(msg.payload))
    if len(payload) < 12:
        return []
    seq, session, opcode = struct.unpack_from("<HBB", payload, 0)
    err = _FTP_ERR_NOT_FOUND if opcode == _FTP_OPEN_RO else _FTP_ERR_UNKNOWN
    hdr = struct.pack("<HBBBBBBI", (seq + 1) & 0xFFFF, session, _FTP_NAK, 1, opcode, 0, 0, 0)
    data = list(hdr + bytes([err])) + [0] * (251 - len(hdr) - 1)
    mv.counters["ftp_nak"] += 1
    return [Out(link, M.MAVLink_file_transfer_protocol_message(0, msg.get_srcSystem(), msg.get_srcComponent(),
                                                               data))]
