"""MAVLink side of the task modes (:mod:`fahex_sitl.sitl.autopilot.flight_tasks`): ``MANUAL_CONTROL``,
``FOLLOW_TARGET``, ``MAV_CMD_DO_ORBIT`` and ``ORBIT_EXECUTION_STATUS``, hooked into a
:class:`~fahex_sitl.sitl.vehicle.mavlink_vehicle.MavlinkVehicle` by :func:`install` (docs/mavlink.md)."""

from __future__ import annotations

import math
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from ..autopilot import FlightMode, Verdict

__all__ = ["install", "extra_telemetry"]

M = mavlink


def install(mv) -> None:
    """Register the handlers and the command of the task modes on ``mv``."""
    mv._handlers["MANUAL_CONTROL"] = lambda msg, now, link: _on_manual_control(mv, msg, now)
    mv._handlers["FOLLOW_TARGET"] = lambda msg, now, link: _on_follow_target(mv, msg, now)
    mv._commands[M.MAV_CMD_DO_ORBIT] = lambda c, now, link: (_cmd_orbit(mv, c), [])


def _on_manual_control(mv, msg: Any, now: float) -> list:
    if msg.target != mv.sysid:
        return []
    if int(mv.params["COM_RC_IN_MODE"]) not in (1, 2, 3):
        mv.counters["manual_control_ignored"] += 1   # joystick input disabled (PX4 ignores it too)
        return []
    mv.ap.manual.input(now, int(msg.x), int(msg.y), int(msg.z), int(msg.r))
    return []


def _on_follow_target(mv, msg: Any, now: float) -> list:
    vel = tuple(float(v) for v in msg.vel)
    if not mv.ap.tasks[FlightMode.FOLLOW_TARGET].target(now, msg.lat * 1e-7, msg.lon * 1e-7, float(msg.alt), vel):
        mv.counters["follow_target_bad"] += 1
    return []


def _cmd_orbit(mv, c) -> Verdict:
    """MAV_CMD_DO_ORBIT (COMMAND_LONG or COMMAND_INT): param7 is AMSL in every frame, as PX4 reads it."""
    p = [float(v) for v in c.p]
    lat, lon = p[4], p[5]
    if not (math.isfinite(lat) and math.isfinite(lon)):
        lat = lon = math.nan
    return mv.ap.tasks[FlightMode.ORBIT].command(p[0], p[1], p[2], lat, lon, p[6])


def extra_telemetry(mv, now: float) -> list:
    """Messages of the task modes that are due now (ORBIT_EXECUTION_STATUS while orbiting), for every link."""
    m = mv.ap.tasks[FlightMode.ORBIT].status(now, mv.clock.time_usec(now))
    return [m] if m is not None else []
