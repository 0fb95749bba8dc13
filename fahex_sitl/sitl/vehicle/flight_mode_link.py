"""MAVLink side of the task modes (:mod:`fahex_sitl.sitl.autopilot.flight_tasks`): ``MANUAL_CONTROL``,
``FOLLOW_TARGET``, ``MAV_CMD_DO_ORBIT`` and ``ORBIT_EXECUTION_STATUS`` (docs/mavlink.md). The vehicle merges
:data:`MESSAGES` and :data:`COMMANDS` into its tables and sends :func:`extra_telemetry` on every link."""

from __future__ import annotations

import math
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from ...mavlink.command_server import Command, Out
from ..autopilot import FlightMode, Verdict
from .context import CommandHandler, MessageHandler, VehicleContext as Ctx

__all__ = ["MESSAGES", "COMMANDS", "extra_telemetry"]

M = mavlink


def _on_manual_control(ctx: Ctx, msg: Any, now: float, link: int) -> list[Out]:
    if msg.target != ctx.sysid:
        return []
    if int(ctx.params["COM_RC_IN_MODE"]) not in (1, 2, 3):
        ctx.counters["manual_control_ignored"] += 1   # joystick input disabled (PX4 ignores it too)
        return []
    ctx.autopilot.manual.input(now, int(msg.x), int(msg.y), int(msg.z), int(msg.r))
    return []


def _on_follow_target(ctx: Ctx, msg: Any, now: float, link: int) -> list[Out]:
    vel = tuple(float(v) for v in msg.vel)
    task = ctx.autopilot.tasks[FlightMode.FOLLOW_TARGET]
    if not task.target(now, msg.lat * 1e-7, msg.lon * 1e-7, float(msg.alt), vel):
        ctx.counters["follow_target_bad"] += 1
    return []


def _cmd_orbit(ctx: Ctx, c: Command, now: float, link: int) -> tuple[Verdict, list[Out]]:
    """MAV_CMD_DO_ORBIT (COMMAND_LONG or COMMAND_INT): param7 is AMSL in every frame, as PX4 reads it."""
    p = [float(v) for v in c.p]
    lat, lon = p[4], p[5]
    if not (math.isfinite(lat) and math.isfinite(lon)):
        lat = lon = math.nan
    return ctx.autopilot.tasks[FlightMode.ORBIT].command(p[0], p[1], p[2], lat, lon, p[6]), []


#: Message type → handler.
MESSAGES: dict[str, MessageHandler] = {"MANUAL_CONTROL": _on_manual_control, "FOLLOW_TARGET": _on_follow_target}
#: ``MAV_CMD → handler``.
COMMANDS: dict[int, CommandHandler] = {M.MAV_CMD_DO_ORBIT: _cmd_orbit}


def extra_telemetry(ctx: Ctx, now: float) -> list:
    """Messages of the task modes that are due now (ORBIT_EXECUTION_STATUS while orbiting), for every link."""
    m = ctx.autopilot.tasks[FlightMode.ORBIT].status(now, ctx.clock.time_usec(now))
    return [m] if m is not None else []
