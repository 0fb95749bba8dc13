"""The vehicle's commands: ``MAV_CMD_*`` → autopilot calls and telemetry requests (docs/mavlink.md, "Commands"), and
the messages that are commands in all but name: SET_MODE, MISSION_SET_CURRENT and REQUEST_DATA_STREAM.

:data:`COMMANDS` are the handlers of COMMAND_LONG / COMMAND_INT (the vehicle normalises, de-duplicates and
acknowledges them with :class:`~fahex_sitl.mavlink.command_server.CommandServer`). Each handler is a function of the
:class:`~.context.VehicleContext`: it reads the normalised command's parameters (NaN or out of range: the
documented default or a refusal), calls the autopilot (or the link's telemetry schedule) and returns
``(Verdict, extra messages)``. Implemented: COMPONENT_ARM_DISARM (force 21196, QGC 2989), NAV_TAKEOFF, NAV_LAND,
NAV_RETURN_TO_LAUNCH, MISSION_START, DO_SET_MODE (PX4 layout: p2 main, p3 sub), DO_REPOSITION, DO_CHANGE_SPEED,
DO_SET_HOME, DO_SET_MISSION_CURRENT, SET_MESSAGE_INTERVAL, GET_MESSAGE_INTERVAL, REQUEST_MESSAGE,
REQUEST_AUTOPILOT_CAPABILITIES and GET_HOME_POSITION (INJECT_FAILURE: :mod:`.failure_policy`; DO_ORBIT:
:mod:`.flight_mode_link`).

SET_MODE
    Decoded as PX4 ``custom_mode`` (main << 16 | sub << 24); never acknowledged (there is no ACK for it): the next
    HEARTBEAT shows the mode. A refusal sends a STATUSTEXT with the reason.
MISSION_SET_CURRENT
    The current item of the flight plan, set through the autopilot's executor (which flies to it at once in Mission
    mode); broadcast MISSION_CURRENT, or a STATUSTEXT for an item not in the plan (:func:`mission_set_current`, which
    the vehicle calls with the other mission messages).
REQUEST_DATA_STREAM
    The legacy stream request, mapped to the message groups ArduPilot uses
    (:data:`~.telemetry.DATA_STREAM_GROUPS`), on the link it came on.

NAV_TAKEOFF param7 (docs/mavlink.md): NaN → MIS_TAKEOFF_ALT; COMMAND_INT with a relative frame → relative; a value
above home's AMSL altitude → AMSL (PX4/QGC); otherwise relative (MAVProxy ``takeoff 10``), with a STATUSTEXT saying
so.

Checks, as PX4's Commander and Navigator make them, before anything changes (the command server has already
refused ±inf parameters and COMMAND_INT positions in a frame that is not global): NaN is "not given" (keep the
current value, or the documented default); a latitude outside [−90, 90] or a longitude outside [−180, 180] is
DENIED; altitude targets must lie in the envelope of :mod:`fahex_sitl.sitl.autopilot.envelope` (between the ground
and ``ALT_CEILING_M`` above it); SET_MESSAGE_INTERVAL takes −1, 0 or an interval up to ``INT32_MAX`` µs (what
MESSAGE_INTERVAL can carry). Every refusal says why in its STATUSTEXT, except UNSUPPORTED for a message the vehicle
does not make (ground stations probe with those requests; PX4 answers them silently too).
"""

from __future__ import annotations

import math
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from ...mavlink.command_server import Command, Out, finite
from ...mavlink.px4_modes import mode_from_custom_mode
from ..autopilot import FORCE_ARM_MAGIC, FORCE_ARM_QGC, Verdict, mode_from_px4
from .context import CommandHandler, MessageHandler, VehicleContext as Ctx
from .telemetry import DATA_STREAM_GROUPS

__all__ = ["COMMANDS", "MESSAGES", "mission_set_current", "takeoff_altitude", "INT32_MAX_US"]

C = M = mavlink
_ACCEPTED = Verdict(C.MAV_RESULT_ACCEPTED)
#: Longest SET_MESSAGE_INTERVAL interval (µs): MESSAGE_INTERVAL.interval_us is an int32, and INT32_MAX sent in
#: the float param2 arrives as 2**31 (float32 rounding); it reads back as INT32_MAX.
INT32_MAX_US = float(2**31)
_REPOSITION_CHANGE_MODE = 1     # MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, the only flag PX4 takes


# ---- flight ------------------------------------------------------------------------------------------------------
def _arm(ctx: Ctx, c: Command, now: float, link: int):
    p1, p2 = c.p[0], c.p[1]
    if p1 == 1.0:
        return ctx.autopilot.arm(force=p2 in (FORCE_ARM_MAGIC, FORCE_ARM_QGC)), []
    if p1 == 0.0:
        return ctx.autopilot.disarm(force=p2 == FORCE_ARM_MAGIC), []
    return Verdict(C.MAV_RESULT_DENIED, f"Arm/disarm: param1 {p1} must be 0 or 1"), []


def _latlon_refusal(what: str, lat: float, lon: float) -> str | None:
    """Why a given (finite) latitude/longitude is out of range, or None."""
    if not -90.0 <= lat <= 90.0:
        return f"{what}: latitude {lat:.7g} out of range"
    if not -180.0 <= lon <= 180.0:
        return f"{what}: longitude {lon:.7g} out of range"
    return None


def _given(lat: float, lon: float) -> bool:
    """A position in param5/6: both finite (PX4: one NaN makes both "not given") and not the 0/0 that QGC and
    MAVProxy send for "here"."""
    return finite(lat) and finite(lon) and not (lat == 0.0 and lon == 0.0)


def _position(what: str, c: Command) -> tuple[float, float, Verdict | None]:
    """param5/6 as a position: (lat, lon), (NaN, NaN) when not given, and the refusal of one out of range."""
    lat, lon = float(c.p[4]), float(c.p[5])
    if not _given(lat, lon):
        return math.nan, math.nan, None
    refusal = _latlon_refusal(what, lat, lon)
    return lat, lon, Verdict(C.MAV_RESULT_DENIED, refusal) if refusal else None


def takeoff_altitude(c: Command, home_alt_m: float, default_m: float) -> tuple[float, str]:
    """Relative takeoff altitude from param7 (module docstring) and a note when it was guessed."""
    alt = float(c.p[6])
    if math.isnan(alt):
        return default_m, ""
    if not math.isfinite(alt):
        return alt, ""   # refused by the autopilot
    if c.relative_alt:
        return alt, ""
    if alt > home_alt_m:
        return alt - home_alt_m, ""
    return alt, f"Takeoff: {alt:.1f} m taken as height above home"


def _yaw(c: Command) -> float | None:
    """param4 as a yaw (deg → rad), None when not given."""
    return math.radians(c.p[3]) if finite(c.p[3]) else None


def _takeoff(ctx: Ctx, c: Command, now: float, link: int):
    refused = _position("Takeoff", c)[2]          # a takeoff position: checked, then not used (takeoff is vertical)
    if refused:
        return refused, []
    ap = ctx.autopilot
    rel, note = takeoff_altitude(c, ap.home.alt_m, float(ctx.params["MIS_TAKEOFF_ALT"]))
    v = ap.takeoff(rel, _yaw(c))
    extra = [Out(None, ctx.announce.say(note, C.MAV_SEVERITY_NOTICE))] if note and v.ok else []
    return v, extra


def _land(ctx: Ctx, c: Command, now: float, link: int):
    lat, lon, refused = _position("Land", c)
    if refused:
        return refused, []
    return ctx.autopilot.land(lat, lon, _yaw(c)), []


def _rtl(ctx: Ctx, c: Command, now: float, link: int):
    return ctx.autopilot.rtl(), []


def _mission_start(ctx: Ctx, c: Command, now: float, link: int):
    first = int(c.p[0]) if finite(c.p[0]) and c.p[0] >= 0 else 0
    last = int(c.p[1]) if finite(c.p[1]) and c.p[1] >= 0 else 0
    return ctx.autopilot.start_mission(first, last), []


def _set_mode(ctx: Ctx, c: Command, now: float, link: int):
    base = int(c.p[0]) if finite(c.p[0]) else 0
    if not base & C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return Verdict(C.MAV_RESULT_UNSUPPORTED, "Set mode: only PX4 custom modes are supported"), []
    if not (finite(c.p[1]) and finite(c.p[2])):
        return Verdict(C.MAV_RESULT_UNSUPPORTED, "Set mode: bad mode numbers"), []
    mode = mode_from_px4(int(c.p[1]), int(c.p[2]))
    if mode is None:
        return Verdict(C.MAV_RESULT_UNSUPPORTED, f"Set mode: PX4 mode {int(c.p[1])}.{int(c.p[2])} "
                                                  "not supported"), []
    return ctx.autopilot.set_mode(mode), []


def _alt_z(ap, c: Command, alt: float) -> float | None:
    """NED z of an altitude parameter (AMSL unless a relative COMMAND_INT frame), None for NaN."""
    if not finite(alt):
        return None
    if c.relative_alt:
        return float(ap.home_ned[2] - alt)
    return float(-(alt - ap.frame.origin.alt_m))


def _reposition(ctx: Ctx, c: Command, now: float, link: int):
    if c.p[1] != _REPOSITION_CHANGE_MODE:        # PX4's Commander: the mode-change flag, and no other
        return Verdict(C.MAV_RESULT_UNSUPPORTED, f"Reposition: param2 {c.p[1]:g} unsupported (1)"), []
    lat, lon, refused = _position("Reposition", c)
    if refused:
        return refused, []
    speed = float(c.p[0]) if finite(c.p[0]) else -1.0
    ap = ctx.autopilot
    return ap.reposition(lat, lon, _alt_z(ap, c, float(c.p[6])), _yaw(c), speed), []


def _change_speed(ctx: Ctx, c: Command, now: float, link: int):
    kind = int(c.p[0]) if finite(c.p[0]) else 1
    return ctx.autopilot.change_speed(kind, float(c.p[1])), []


def _set_home(ctx: Ctx, c: Command, now: float, link: int):
    ap = ctx.autopilot
    if c.p[0] > 0.5:                             # PX4: param1 > 0.5 is "use the current position"
        return ap.set_home_here(), []
    lat, lon, alt = float(c.p[4]), float(c.p[5]), float(c.p[6])
    if not (finite(lat) and finite(lon) and finite(alt)):
        return Verdict(C.MAV_RESULT_DENIED, "Set home: position missing"), []
    refusal = _latlon_refusal("Set home", lat, lon)
    if refusal:
        return Verdict(C.MAV_RESULT_DENIED, refusal), []
    if c.relative_alt:
        alt += ap.home.alt_m
    return ap.set_home(lat, lon, alt), []


def _mission_current(ctx: Ctx, now: float) -> Out:
    return Out(None, ctx.produce(C.MAVLINK_MSG_ID_MISSION_CURRENT, now))


def _set_mission_current(ctx: Ctx, c: Command, now: float, link: int):
    seq = int(c.p[0]) if finite(c.p[0]) else -2
    reset = c.p[1] == 1.0
    if seq == -1 and not reset:
        return _ACCEPTED, [_mission_current(ctx, now)]
    v = ctx.autopilot.set_current(seq, reset)
    if not v.ok:
        return v, []
    return v, [_mission_current(ctx, now)]


# ---- telemetry requests --------------------------------------------------------------------------------------------
def _message_id(what: str, v: float, limit: int = 0xFFFFFF) -> tuple[int | None, str]:
    """A message id from a parameter (rounded, as PX4 does), or None and why not."""
    if not finite(v):
        return None, f"{what}: message id missing"
    mid = int(math.floor(v + 0.5))
    if not 0 <= mid <= limit:
        return None, f"{what}: message id {mid} out of range"
    return mid, ""


def _set_message_interval(ctx: Ctx, c: Command, now: float, link: int):
    mid, why = _message_id("Set interval", c.p[0])
    if mid is None:
        return Verdict(C.MAV_RESULT_DENIED, why), []
    interval = float(c.p[1])
    if not finite(interval):
        return Verdict(C.MAV_RESULT_DENIED, "Set interval: interval missing"), []
    if interval > INT32_MAX_US:
        return Verdict(C.MAV_RESULT_DENIED, f"Set interval: {interval:.4g} us > INT32_MAX"), []
    ok = ctx.schedules[link].set_interval(mid, interval, now)
    return Verdict(C.MAV_RESULT_ACCEPTED if ok else C.MAV_RESULT_UNSUPPORTED), []


def _get_message_interval(ctx: Ctx, c: Command, now: float, link: int):
    mid, why = _message_id("Get interval", c.p[0], 0xFFFF)     # MESSAGE_INTERVAL.message_id is a uint16
    if mid is None:
        return Verdict(C.MAV_RESULT_DENIED, why), []
    iv = ctx.schedules[link].interval_us(mid)
    return _ACCEPTED, [Out(link, C.MAVLink_message_interval_message(mid, iv))]


def _request_message(ctx: Ctx, c: Command, now: float, link: int):
    mid, why = _message_id("Request message", c.p[0])
    if mid is None:
        return Verdict(C.MAV_RESULT_DENIED, why), []
    msg = ctx.produce(mid, now)
    if msg is None:
        return Verdict(C.MAV_RESULT_UNSUPPORTED), []
    return _ACCEPTED, [Out(link, msg)]


def _capabilities(ctx: Ctx, c: Command, now: float, link: int):
    return _ACCEPTED, [Out(link, ctx.produce(C.MAVLINK_MSG_ID_AUTOPILOT_VERSION, now))]


def _home_position(ctx: Ctx, c: Command, now: float, link: int):
    return _ACCEPTED, [Out(link, ctx.produce(C.MAVLINK_MSG_ID_HOME_POSITION, now))]


#: ``MAV_CMD → handler`` (module docstring).
COMMANDS: dict[int, CommandHandler] = {
    C.MAV_CMD_COMPONENT_ARM_DISARM: _arm,
    C.MAV_CMD_NAV_TAKEOFF: _takeoff,
    C.MAV_CMD_NAV_LAND: _land,
    C.MAV_CMD_NAV_RETURN_TO_LAUNCH: _rtl,
    C.MAV_CMD_MISSION_START: _mission_start,
    C.MAV_CMD_DO_SET_MODE: _set_mode,
    C.MAV_CMD_DO_REPOSITION: _reposition,
    C.MAV_CMD_DO_CHANGE_SPEED: _change_speed,
    C.MAV_CMD_DO_SET_HOME: _set_home,
    C.MAV_CMD_DO_SET_MISSION_CURRENT: _set_mission_current,
    C.MAV_CMD_SET_MESSAGE_INTERVAL: _set_message_interval,
    C.MAV_CMD_GET_MESSAGE_INTERVAL: _get_message_interval,
    C.MAV_CMD_REQUEST_MESSAGE: _request_message,
    C.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: _capabilities,
    C.MAV_CMD_GET_HOME_POSITION: _home_position,
}


# ---- the messages that are commands --------------------------------------------------------------------------------
def _on_set_mode(ctx: Ctx, msg: Any, now: float, link: int) -> list[Out]:
    if msg.target_system != ctx.sysid:
        return []
    mode = mode_from_custom_mode(msg.custom_mode) if msg.base_mode & C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED else None
    if mode is None:
        return [Out(None, ctx.announce.say(f"Mode 0x{msg.custom_mode:08x} not supported"))]
    v = ctx.autopilot.set_mode(mode)
    return [Out(None, ctx.announce.say(v.text))] if not v.ok else []


def mission_set_current(ctx: Ctx, msg: Any, now: float, link: int) -> list[Out]:
    if not ctx.for_us(msg):
        return []
    seq, n = int(msg.seq), len(ctx.missions.mission)
    if not 0 <= seq < n:
        return [Out(None, ctx.announce.say(f"Set current: item {seq} not in mission ({n} items)"))]
    if seq != ctx.missions.current_seq:
        ctx.autopilot.set_current(seq)
    return [Out(None, ctx.produce(C.MAVLINK_MSG_ID_MISSION_CURRENT, now))]


def _on_request_data_stream(ctx: Ctx, msg: Any, now: float, link: int) -> list[Out]:
    if not ctx.for_us(msg):
        return []
    hz = float(msg.req_message_rate) if msg.start_stop else 0.0
    sched = ctx.schedules[link]
    for mid in DATA_STREAM_GROUPS.get(int(msg.req_stream_id), ()):
        sched.set_rate(mid, hz, now)
    return []


#: Message type → handler (module docstring).
MESSAGES: dict[str, MessageHandler] = {"SET_MODE": _on_set_mode, "REQUEST_DATA_STREAM": _on_request_data_stream}
