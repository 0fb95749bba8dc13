"""The offboard setpoint messages read as PX4's ``mavlink_receiver`` reads them: SET_POSITION_TARGET_LOCAL_NED,
SET_POSITION_TARGET_GLOBAL_INT and SET_ATTITUDE_TARGET become the typed
:class:`~fahex_sitl.sitl.autopilot.offboard.PositionSetpoint` and
:class:`~fahex_sitl.sitl.autopilot.offboard.AttitudeTarget` the autopilot flies (docs/mavlink.md, "Offboard",
"Attitude offboard"). A setpoint that does not decode is counted (``setpoint_bad``, ``setpoint_bad_frame``) and
dropped.

Position targets
    Frames: LOCAL_NED (1), LOCAL_OFFSET_NED (7, relative to the vehicle), BODY_NED (8: velocities rotated by the
    heading), BODY_OFFSET_NED (9) and BODY_FRD (12, as 9), or global (5 AMSL, 6 and 11 above home), converted to
    local NED first. ``type_mask`` bits 1/2/4 ignore x/y/z position, 8/16/32 the velocity, 64/128/256 the
    acceleration, 1024 the yaw and 2048 the yaw rate; a horizontal position needs both x and y (so does a velocity).
    The result is in absolute local NED.
Attitude targets
    ``type_mask`` bits: 1/2/4 ignore the body roll/pitch/yaw rate, 32 ``thrust_body`` is set, 64 ignore the
    throttle, 128 ignore the attitude. Attitude given: roll and pitch (clipped to ``MPC_TILTMAX_AIR``) and the
    heading become the target. Attitude ignored, roll and pitch rates given: the rates move the roll/pitch target
    (the autopilot integrates them), the yaw rate drives the heading. Thrust: ``thrust`` (0..1, collective, PX4's
    multicopter ``fill_thrust``: body −z) or, with bit 32, ``thrust_body`` (x, y, z in body FRD, −1..1), both
    normalised to the largest collective thrust of the six rotors; being fully actuated, this vehicle turns
    ``thrust_body`` x/y into lateral force directly, level. Throttle ignored and no ``thrust_body``: roll and pitch
    are held *independently of position* while the position targets keep the vehicle where they say (this vehicle's
    hybrid, not a PX4 mode). A target without an attitude keeps the roll and pitch the autopilot flies (None here).
"""

from __future__ import annotations

import math
import struct
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from ...mavlink.command_server import Out
from ...model.rotation import quat_to_euler
from ..autopilot.offboard import NOTHING, AttitudeTarget, PositionSetpoint, clip
from .context import MessageHandler, VehicleContext as Ctx

__all__ = ["decode_position_target", "decode_attitude_target", "thrust_body_of", "MESSAGES", "GLOBAL_FRAMES",
           "TM_IGNORE_ROLL_RATE", "TM_IGNORE_PITCH_RATE", "TM_IGNORE_YAW_RATE", "TM_THRUST_BODY",
           "TM_IGNORE_THROTTLE", "TM_IGNORE_ATTITUDE"]

C = M = mavlink
#: Frames of SET_POSITION_TARGET_GLOBAL_INT, converted to local NED before decoding.
GLOBAL_FRAMES = frozenset({5, 6, 11})
_BODY_FRD = 12
_IGNORE_ACCEL = 64 | 128 | 256
_IGNORE_YAW, _IGNORE_YAW_RATE = 1024, 2048
_FRAME_GLOBAL = 5             # the frame code of a setpoint already converted to local NED from global
#: SET_ATTITUDE_TARGET ``type_mask`` bits
TM_IGNORE_ROLL_RATE, TM_IGNORE_PITCH_RATE, TM_IGNORE_YAW_RATE = 1, 2, 4
TM_THRUST_BODY, TM_IGNORE_THROTTLE, TM_IGNORE_ATTITUDE = 32, 64, 128
_BASE_LEN = 39    # SET_ATTITUDE_TARGET payload without the thrust_body extension (3 floats after it)


# ---- position targets --------------------------------------------------------------------------------------------
def _rotate(v, cy: float, sy: float) -> np.ndarray:
    return np.array([cy * v[0] - sy * v[1], sy * v[0] + cy * v[1], v[2]])


def _resolve(frame: int, pos: np.ndarray, vel: np.ndarray, here: np.ndarray, heading: float):
    """(absolute NED position, NED velocity) of a target in ``frame``; None if the frame is not supported."""
    cy, sy = math.cos(heading), math.sin(heading)
    if frame == M.MAV_FRAME_LOCAL_NED or frame in GLOBAL_FRAMES:
        return pos.copy(), vel.copy()
    if frame == M.MAV_FRAME_LOCAL_OFFSET_NED:
        return here + pos, vel.copy()
    if frame == M.MAV_FRAME_BODY_NED:
        return pos.copy(), _rotate(vel, cy, sy)
    if frame in (M.MAV_FRAME_BODY_OFFSET_NED, _BODY_FRD):
        return here + _rotate(pos, cy, sy), _rotate(vel, cy, sy)
    return None


def decode_position_target(frame: int, type_mask: int, pos, vel, yaw: float, yaw_rate: float, *, here,
                           heading: float, accel=(math.nan, math.nan, math.nan)) -> PositionSetpoint | None:
    """The typed setpoint of one SET_POSITION_TARGET_*; None when the frame is not supported or a used field is not
    finite (the setpoint is dropped).

    Parameters
    ----------
    here, heading : the vehicle's NED position (m) and heading (rad), for the offset and body frames.
    """
    ignore = int(type_mask)
    use_p = [not ignore & b for b in (1, 2, 4)]
    use_v = [not ignore & b for b in (8, 16, 32)]
    resolved = _resolve(int(frame), np.asarray(pos, dtype=float), np.asarray(vel, dtype=float),
                        np.asarray(here, dtype=float), heading)
    if resolved is None:
        return None
    p_abs, v_ned = resolved
    if not (np.all(np.isfinite(p_abs[[i for i, f in enumerate(use_p) if f]]))
            and np.all(np.isfinite(v_ned[[i for i, f in enumerate(use_v) if f]]))):
        return None
    acc = np.asarray(accel, dtype=float)
    return PositionSetpoint(
        pos_xy=(float(p_abs[0]), float(p_abs[1])) if (use_p[0] and use_p[1]) else None,
        pos_z=float(p_abs[2]) if use_p[2] else None,
        vel_xy=(float(v_ned[0]), float(v_ned[1])) if (use_v[0] and use_v[1]) else None,
        vel_z=float(v_ned[2]) if use_v[2] else None,
        accel=tuple(float(a) for a in acc) if not ignore & _IGNORE_ACCEL and np.all(np.isfinite(acc)) else None,
        yaw=float(yaw) if not ignore & _IGNORE_YAW and math.isfinite(yaw) else None,
        yaw_rate=float(yaw_rate) if not ignore & _IGNORE_YAW_RATE and math.isfinite(yaw_rate) else None)


def _global_setpoint_ned(ctx: Ctx, msg: Any) -> np.ndarray | None:
    """NED position of a SET_POSITION_TARGET_GLOBAL_INT (zeros when its position is ignored), None if invalid."""
    if (msg.type_mask & 7) == 7:
        return np.zeros(3)
    ap = ctx.autopilot
    alt = float(msg.alt)
    alt_amsl = alt if int(msg.coordinate_frame) == C.MAV_FRAME_GLOBAL_INT else alt + ap.home.alt_m
    if not (math.isfinite(alt_amsl) and abs(msg.lat_int) <= 900_000_000 and abs(msg.lon_int) <= 1_800_000_000):
        return None
    return ap.frame.to_ned(msg.lat_int * 1e-7, msg.lon_int * 1e-7, alt_amsl)


def _on_position_target(ctx: Ctx, msg: Any, now: float, link: int) -> list[Out]:
    if not ctx.for_us(msg):
        return []
    frame = int(msg.coordinate_frame)
    if msg.get_type() == "SET_POSITION_TARGET_GLOBAL_INT":
        if frame not in GLOBAL_FRAMES:
            ctx.counters["setpoint_bad_frame"] += 1
            return []
        pos = _global_setpoint_ned(ctx, msg)
        if pos is None:
            ctx.counters["setpoint_bad"] += 1
            return []
        frame = _FRAME_GLOBAL
    else:
        pos = (msg.x, msg.y, msg.z)
    st = ctx.autopilot.state
    sp = decode_position_target(frame, msg.type_mask, pos, (msg.vx, msg.vy, msg.vz), msg.yaw, msg.yaw_rate,
                                here=st.pos_ned, heading=st.yaw)
    if sp is None or not ctx.autopilot.offboard_setpoint(now, sp):   # not decoded, or outside the envelope
        ctx.counters["setpoint_bad"] += 1
    return []


# ---- attitude targets --------------------------------------------------------------------------------------------
def thrust_body_of(msg) -> tuple[float, float, float]:
    """The ``thrust_body`` extension of a decoded SET_ATTITUDE_TARGET. pymavlink 2.4's common dialect predates the
    field and drops it, so it is read from the received frame (MAVLink 2 truncates trailing zero bytes: padded)."""
    tb = getattr(msg, "thrust_body", None)
    if tb is not None:
        return tuple(float(v) for v in tb)
    buf = bytes(getattr(msg, "_msgbuf", b"") or b"")
    if len(buf) < 8 or buf[0] != 0xFD:
        return (0.0, 0.0, 0.0)   # MAVLink 1 has no extensions
    sig = 13 if buf[2] & 1 else 0
    payload = buf[10:len(buf) - 2 - sig]
    return struct.unpack("<3f", payload[_BASE_LEN:_BASE_LEN + 12].ljust(12, b"\0"))


def _thrust(type_mask: int, thrust: float, thrust_body) -> np.ndarray | None | bool:
    """The normalised body thrust, None when not given, False when invalid."""
    if type_mask & TM_THRUST_BODY:
        if thrust_body is None:
            return False
        tb = np.asarray(thrust_body, dtype=float)
        if tb.shape != (3,) or not np.all(np.isfinite(tb)) or np.any(np.abs(tb) > 1.0):
            return False
        return tb
    if type_mask & TM_IGNORE_THROTTLE:
        return None
    if not (math.isfinite(thrust) and 0.0 <= thrust <= 1.0):
        return False
    return np.array([0.0, 0.0, -float(thrust)])


def decode_attitude_target(type_mask: int, q, body_rates, body_yaw_rate: float, thrust: float, thrust_body,
                           tilt_max: float) -> AttitudeTarget | None:
    """The target of one SET_ATTITUDE_TARGET; None when invalid, :data:`~fahex_sitl.sitl.autopilot.offboard.NOTHING`
    when everything is ignored. Roll and pitch are None when the message keeps the ones flown (module docstring)."""
    m = int(type_mask)
    tb = _thrust(m, thrust, thrust_body)
    if tb is False:
        return None
    yaw_rate = float(body_yaw_rate) if not m & TM_IGNORE_YAW_RATE and math.isfinite(body_yaw_rate) else None
    if not m & TM_IGNORE_ATTITUDE:
        qa = np.asarray(q, dtype=float)
        nq = float(np.linalg.norm(qa))
        if not (math.isfinite(nq) and nq > 1e-6):
            return None
        qa = qa / nq
        roll, pitch, yaw = quat_to_euler(float(qa[0]), float(qa[1]), float(qa[2]), float(qa[3]))
        return AttitudeTarget(clip(roll, tilt_max), clip(pitch, tilt_max), yaw, 0.0, None, tb)
    if not m & (TM_IGNORE_ROLL_RATE | TM_IGNORE_PITCH_RATE):
        p, r = float(body_rates[0]), float(body_rates[1])
        if not (math.isfinite(p) and math.isfinite(r)):
            return None
        return AttitudeTarget(None, None, None, yaw_rate or 0.0, (p, r), tb)
    if yaw_rate is not None or tb is not None:
        return AttitudeTarget(None, None, None, yaw_rate or 0.0, None, tb)
    return NOTHING


def _on_attitude_target(ctx: Ctx, msg: Any, now: float, link: int) -> list[Out]:
    if not ctx.for_us(msg):
        return []
    tilt = math.radians(float(ctx.params["MPC_TILTMAX_AIR"]))
    tgt = decode_attitude_target(msg.type_mask, msg.q, (msg.body_roll_rate, msg.body_pitch_rate), msg.body_yaw_rate,
                                 msg.thrust, thrust_body_of(msg), tilt)
    if tgt is None:
        ctx.counters["setpoint_bad"] += 1
    elif tgt is not NOTHING:
        ctx.autopilot.offboard_attitude(now, tgt)
    return []


#: Message type → handler (module docstring).
MESSAGES: dict[str, MessageHandler] = {"SET_POSITION_TARGET_LOCAL_NED": _on_position_target,
                                       "SET_POSITION_TARGET_GLOBAL_INT": _on_position_target,
                                       "SET_ATTITUDE_TARGET": _on_attitude_target}
