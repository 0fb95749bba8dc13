"""The connection's own messages (docs/mavlink.md): a ground station's HEARTBEAT, TIMESYNC and PING.

HEARTBEAT
    One from a ground station (``MAV_TYPE_GCS``) tells the autopilot its operator's link is up (the GCS link-loss
    failsafe, ``NAV_DLL_ACT``).
TIMESYNC, PING
    TIMESYNC (tc1 = 0) is answered with our boot time in ns, PING requests (target 0) are echoed to the sender.
"""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from ...mavlink.command_server import Out
from .context import MessageHandler, VehicleContext as Ctx

__all__ = ["MESSAGES"]

C = M = mavlink


def _on_heartbeat(ctx: Ctx, msg: Any, now: float, link: int) -> list[Out]:
    if msg.type == C.MAV_TYPE_GCS:
        ctx.autopilot.gcs_heartbeat(now)
    return []


def _on_timesync(ctx: Ctx, msg: Any, now: float, link: int) -> list[Out]:
    if msg.tc1 != 0:
        return []   # an answer to a request we never made
    return [Out(link, M.MAVLink_timesync_message(ctx.clock.time_ns(now), msg.ts1))]


def _on_ping(ctx: Ctx, msg: Any, now: float, link: int) -> list[Out]:
    if msg.target_system != 0 or msg.target_component != 0:
        return []   # a reply (to someone else's ping) or not for us
    return [Out(link, M.MAVLink_ping_message(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()))]


#: Message type → handler (module docstring).
MESSAGES: dict[str, MessageHandler] = {"HEARTBEAT": _on_heartbeat, "TIMESYNC": _on_timesync, "PING": _on_ping}
