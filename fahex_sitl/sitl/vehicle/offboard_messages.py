"""SET_POSITION_TARGET_* read as PX4's ``mavlink_receiver`` reads them: the frame and the ``type_mask`` become a
typed :class:`~fahex_sitl.sitl.autopilot.offboard.PositionSetpoint` in absolute local NED (docs/mavlink.md).

Frames: LOCAL_NED (1), LOCAL_OFFSET_NED (7, relative to the vehicle), BODY_NED (8: velocities rotated by the heading),
BODY_OFFSET_NED (9) and BODY_FRD (12, as 9), or global (5 AMSL, 6 and 11 above home) already converted to local NED
by the caller. ``type_mask`` bits 1/2/4 ignore x/y/z position, 8/16/32 the velocity, 64/128/256 the acceleration,
1024 the yaw and 2048 the yaw rate; a horizontal position needs both x and y (so does a velocity).
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from ..autopilot.offboard import PositionSetpoint

__all__ = ["decode_position_target", "GLOBAL_FRAMES"]

M = mavlink
#: Frames of SET_POSITION_TARGET_GLOBAL_INT, converted to local NED before decoding.
GLOBAL_FRAMES = frozenset({5, 6, 11})
_BODY_FRD = 12
_IGNORE_ACCEL = 64 | 128 | 256
_IGNORE_YAW, _IGNORE_YAW_RATE = 1024, 2048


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
