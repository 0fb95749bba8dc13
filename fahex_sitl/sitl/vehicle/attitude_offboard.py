"""Attitude offboard: ``SET_ATTITUDE_TARGET`` read as PX4's ``mavlink_receiver`` reads it (docs/mavlink.md,
"Attitude offboard").

- ``type_mask`` bits: 1/2/4 ignore the body roll/pitch/yaw rate, 32 ``thrust_body`` is set, 64 ignore the throttle,
  128 ignore the attitude.
- Attitude given: roll and pitch (clipped to ``MPC_TILTMAX_AIR``) and the heading become the attitude target.
- Attitude ignored, roll and pitch rates given: the rates move the roll/pitch target at every autopilot update (the
  cascade's inner loop takes angles, not rates), the yaw rate drives the heading.
- Thrust: ``thrust`` (0..1, collective, PX4's multicopter ``fill_thrust``: body −z) or, with bit 32, ``thrust_body``
  (x, y, z in body FRD, −1..1). Both are normalised to the largest collective thrust the six rotors make
  (:func:`max_thrust`), as PX4 normalises its thrust setpoint; ``MPC_THR_HOVER`` publishes the hover value. Being
  fully actuated, this vehicle turns ``thrust_body`` x/y into lateral force directly, level.
- Throttle ignored and no ``thrust_body``: roll and pitch are held *independently of position* while the position
  targets keep the vehicle where they say (this vehicle's hybrid, not a PX4 mode).

The autopilot's offboard task (:mod:`fahex_sitl.sitl.autopilot.offboard`) writes the target through its setpoints; the
cascade takes the thrust through its direct-force command (:data:`fahex_sitl.control.layout.C_DIRECT`).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import numpy as np

from ...model.rotation import quat_to_euler

__all__ = ["AttitudeTarget", "NOTHING", "parse", "thrust_body_of", "integrate_rates", "max_thrust", "hover_thrust",
           "TM_IGNORE_ROLL_RATE", "TM_IGNORE_PITCH_RATE", "TM_IGNORE_YAW_RATE", "TM_THRUST_BODY",
           "TM_IGNORE_THROTTLE", "TM_IGNORE_ATTITUDE"]

TM_IGNORE_ROLL_RATE, TM_IGNORE_PITCH_RATE, TM_IGNORE_YAW_RATE = 1, 2, 4
TM_THRUST_BODY, TM_IGNORE_THROTTLE, TM_IGNORE_ATTITUDE = 32, 64, 128


@dataclass
class AttitudeTarget:
    """The latest attitude target (mutable: body rates move it)."""

    roll: float                       # rad
    pitch: float                      # rad
    yaw: float | None                 # rad; None: yaw-rate mode
    yaw_rate: float                   # rad/s (yaw-rate mode)
    rates: tuple[float, float] | None = None    # body roll, pitch rates (rad/s) integrated into roll/pitch
    thrust: np.ndarray | None = None  # normalised body thrust FRD; None: the position loops keep the height


#: A target that changes nothing (everything ignored).
NOTHING = AttitudeTarget(0.0, 0.0, None, 0.0)


_BASE_LEN = 39    # SET_ATTITUDE_TARGET payload without the thrust_body extension (3 floats after it)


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


def max_thrust(loop) -> float:
    """Largest collective (body −z) thrust of the healthy rotors at their upper bound, N: thrust 1.0."""
    return float(-(loop.m_nominal[2] * loop.ub).sum())


def hover_thrust(loop) -> float:
    """Normalised collective thrust that carries the vehicle's weight (PX4's ``MPC_THR_HOVER``)."""
    return float(loop.vehicle.mass * loop.vehicle.gravity / max_thrust(loop))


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


def parse(type_mask: int, q, body_rates, body_yaw_rate: float, thrust: float, thrust_body, tilt_max: float,
          prev: AttitudeTarget | None) -> AttitudeTarget | None:
    """The target of one SET_ATTITUDE_TARGET; None when invalid, :data:`NOTHING` when everything is ignored."""
    m = int(type_mask)
    tb = _thrust(m, thrust, thrust_body)
    if tb is False:
        return None
    yaw_rate = float(body_yaw_rate) if not m & TM_IGNORE_YAW_RATE and math.isfinite(body_yaw_rate) else None
    roll0, pitch0 = (prev.roll, prev.pitch) if prev is not None else (0.0, 0.0)
    if not m & TM_IGNORE_ATTITUDE:
        qa = np.asarray(q, dtype=float)
        nq = float(np.linalg.norm(qa))
        if not (math.isfinite(nq) and nq > 1e-6):
            return None
        qa = qa / nq
        roll, pitch, yaw = quat_to_euler(float(qa[0]), float(qa[1]), float(qa[2]), float(qa[3]))
        return AttitudeTarget(_clip(roll, tilt_max), _clip(pitch, tilt_max), yaw, 0.0, None, tb)
    if not m & (TM_IGNORE_ROLL_RATE | TM_IGNORE_PITCH_RATE):
        p, r = float(body_rates[0]), float(body_rates[1])
        if not (math.isfinite(p) and math.isfinite(r)):
            return None
        return AttitudeTarget(roll0, pitch0, None, yaw_rate or 0.0, (p, r), tb)
    if yaw_rate is not None or tb is not None:
        return AttitudeTarget(roll0, pitch0, None, yaw_rate or 0.0, None, tb)
    return NOTHING


def _clip(a: float, lim: float) -> float:
    return min(max(a, -lim), lim)


def integrate_rates(tgt: AttitudeTarget, dt: float, tilt_max: float) -> None:
    """Move the roll/pitch target by the body rates over ``dt`` simulated seconds (near level, body and Euler rates
    agree)."""
    if tgt.rates is None:
        return
    tgt.roll = _clip(tgt.roll + tgt.rates[0] * dt, tilt_max)
    tgt.pitch = _clip(tgt.pitch + tgt.rates[1] * dt, tilt_max)
