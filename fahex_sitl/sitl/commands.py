"""The vehicle's commands: ``MAV_CMD_*`` → autopilot calls and telemetry requests (docs/mavlink.md, "Commands").

:func:`command_table` gives the handlers :class:`~fahex_sitl.mavlink.command_server.CommandServer` dispatches to
for a :class:`~fahex_sitl.sitl.mavlink_vehicle.MavlinkVehicle`. Each handler reads the normalised command's
parameters (NaN or out of range: the documented default or a refusal), calls the autopilot (or the link's telemetry
schedule) and returns ``(Verdict, extra messages)``. Implemented: COMPONENT_ARM_DISARM (force 21196, QGC 2989),
NAV_TAKEOFF, NAV_LAND, NAV_RETURN_TO_LAUNCH, MISSION_START, DO_SET_MODE (PX4 layout: p2 main, p3 sub),
DO_REPOSITION, DO_CHANGE_SPEED, DO_SET_HOME, DO_SET_MISSION_CURRENT, INJECT_FAILURE
(:mod:`~fahex_sitl.sitl.failure_policy`), SET_MESSAGE_INTERVAL, GET_MESSAGE_INTERVAL, REQUEST_MESSAGE,
REQUEST_AUTOPILOT_CAPABILITIES and GET_HOME_POSITION.

NAV_TAKEOFF param7 (docs/mavlink.md): NaN → MIS_TAKEOFF_ALT; COMMAND_INT with a relative frame → relative; a value
above home's AMSL altitude → AMSL (PX4/QGC); otherwise relative (MAVProxy ``takeoff 10``), with a STATUSTEXT saying
so.

Checks, as PX4's Commander and Navigator make them, before anything changes (the command server has already
refused ±inf parameters and COMMAND_INT positions in a frame that is not global): NaN is "not given" (keep the
current value, or the documented default); a latitude outside [−90, 90] or a longitude outside [−180, 180] is
DENIED; altitude targets must lie in the envelope of :mod:`.autopilot.envelope` (between the ground and
``ALT_CEILING_M`` above it); SET_MESSAGE_INTERVAL takes −1, 0 or an interval up to ``INT32_MAX`` µs (what
MESSAGE_INTERVAL can carry). Every refusal says why in its STATUSTEXT, except UNSUPPORTED for a message the vehicle
does not make (ground stations probe with those requests; PX4 answers them silently too).
"""

from __future__ import annotations

import math
from functools import partial

from pymavlink.dialects.v20 import common as mavlink

from ..mavlink.command_server import Command, Handler, Out, finite
from ..mavlink.mission_server import statustext_msg
from .autopilot import FORCE_ARM_MAGIC, FORCE_ARM_QGC, Verdict, mode_from_px4

__all__ = ["command_table", "INT32_MAX_US"]

C = mavlink
#: Longest SET_MESSAGE_INTERVAL interval (µs): MESSAGE_INTERVAL.interval_us is an int32, and INT32_MAX sent in
#: the float param2 arrives as 2**31 (float32 rounding); it reads back as INT32_MAX.
INT32_MAX_US = float(2**31)
_REPOSITION_CHANGE_MODE = 1     # MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, the only flag PX4 takes


def command_table(mv) -> dict[int, Handler]:
    """``MAV_CMD → handler`` for the vehicle ``mv`` (a :class:`~fahex_sitl.sitl.mavlink_vehicle.MavlinkVehicle`:
    its ``ap``, ``params``, ``links``, ``failures`` and telemetry producers)."""
    table = {
        C.MAV_CMD_COMPONENT_ARM_DISARM: _arm,
        C.MAV_CMD_NAV_TAKEOFF: _takeoff,
        C.MAV_CMD_NAV_LAND: _land,
        C.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda mv, c, now, ln: (mv.ap.rtl(), []),
        C.MAV_CMD_MISSION_START: _mission_start,
        C.MAV_CMD_DO_SET_MODE: _set_mode,
        C.MAV_CMD_DO_REPOSITION: _reposition,
        C.MAV_CMD_DO_CHANGE_SPEED: _change_speed,
        C.MAV_CMD_DO_SET_HOME: _set_home,
        C.MAV_CMD_DO_SET_MISSION_CURRENT: _set_mission_current,
        C.MAV_CMD_SET_MESSAGE_INTERVAL: _set_message_interval,
        C.MAV_CMD_GET_MESSAGE_INTERVAL: _get_message_interval,
        C.MAV_CMD_REQUEST_MESSAGE: _request_message,
        C.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: lambda mv, c, now, ln: (Verdict(C.MAV_RESULT_ACCEPTED),
                                                                          [Out(ln, mv.autopilot_version(now))]),
        C.MAV_CMD_GET_HOME_POSITION: lambda mv, c, now, ln: (Verdict(C.MAV_RESULT_ACCEPTED),
                                                             [Out(ln, mv.produce(C.MAVLINK_MSG_ID_HOME_POSITION,
                                                                                 now))]),
    }
    handlers: dict[int, Handler] = {cmd: partial(f, mv) for cmd, f in table.items()}
    handlers[C.MAV_CMD_INJECT_FAILURE] = mv.failures.inject
    return handlers


# ---- flight ------------------------------------------------------------------------------------------------------
def _arm(mv, c: Command, now: float, link: int):
    p1, p2 = c.p[0], c.p[1]
    if p1 == 1.0:
        return mv.ap.arm(force=p2 in (FORCE_ARM_MAGIC, FORCE_ARM_QGC)), []
    if p1 == 0.0:
        return mv.ap.disarm(force=p2 == FORCE_ARM_MAGIC), []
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


def _takeoff(mv, c: Command, now: float, link: int):
    refused = _position("Takeoff", c)[2]          # a takeoff position: checked, then not used (takeoff is vertical)
    if refused:
        return refused, []
    rel, note = takeoff_altitude(c, mv.ap.home.alt_m, float(mv.params["MIS_TAKEOFF_ALT"]))
    v = mv.ap.takeoff(rel, _yaw(c))
    extra = [Out(None, statustext_msg(note, C.MAV_SEVERITY_NOTICE))] if note and v.ok else []
    return v, extra


def _land(mv, c: Command, now: float, link: int):
    lat, lon, refused = _position("Land", c)
    if refused:
        return refused, []
    return mv.ap.land(lat, lon, _yaw(c)), []


def _mission_start(mv, c: Command, now: float, link: int):
    first = int(c.p[0]) if finite(c.p[0]) and c.p[0] >= 0 else 0
    last = int(c.p[1]) if finite(c.p[1]) and c.p[1] >= 0 else 0
    return mv.ap.start_mission(first, last), []


def _set_mode(mv, c: Command, now: float, link: int):
    base = int(c.p[0]) if finite(c.p[0]) else 0
    if not base & C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return Verdict(C.MAV_RESULT_UNSUPPORTED, "Set mode: only PX4 custom modes are supported"), []
    if not (finite(c.p[1]) and finite(c.p[2])):
        return Verdict(C.MAV_RESULT_UNSUPPORTED, "Set mode: bad mode numbers"), []
    mode = mode_from_px4(int(c.p[1]), int(c.p[2]))
    if mode is None:
        return Verdict(C.MAV_RESULT_UNSUPPORTED, f"Set mode: PX4 mode {int(c.p[1])}.{int(c.p[2])} "
                                                  "not supported"), []
    return mv.ap.set_mode(mode), []


def _alt_z(ap, c: Command, alt: float) -> float | None:
    """NED z of an altitude parameter (AMSL unless a relative COMMAND_INT frame), None for NaN."""
    if not finite(alt):
        return None
    if c.relative_alt:
        return float(ap.home_ned[2] - alt)
    return float(-(alt - ap.frame.origin.alt_m))


def _reposition(mv, c: Command, now: float, link: int):
    if c.p[1] != _REPOSITION_CHANGE_MODE:        # PX4's Commander: the mode-change flag, and no other
        return Verdict(C.MAV_RESULT_UNSUPPORTED, f"Reposition: param2 {c.p[1]:g} unsupported (1)"), []
    lat, lon, refused = _position("Reposition", c)
    if refused:
        return refused, []
    speed = float(c.p[0]) if finite(c.p[0]) else -1.0
    return mv.ap.reposition(lat, lon, _alt_z(mv.ap, c, float(c.p[6])), _yaw(c), speed), []


def _change_speed(mv, c: Command, now: float, link: int):
    kind = int(c.p[0]) if finite(c.p[0]) else 1
    return mv.ap.change_speed(kind, float(c.p[1])), []


def _set_home(mv, c: Command, now: float, link: int):
    if c.p[0] > 0.5:                             # PX4: param1 > 0.5 is "use the current position"
        return mv.ap.set_home_here(), []
    lat, lon, alt = float(c.p[4]), float(c.p[5]), float(c.p[6])
    if not (finite(lat) and finite(lon) and finite(alt)):
        return Verdict(C.MAV_RESULT_DENIED, "Set home: position missing"), []
    refusal = _latlon_refusal("Set home", lat, lon)
    if refusal:
        return Verdict(C.MAV_RESULT_DENIED, refusal), []
    if c.relative_alt:
        alt += mv.ap.home.alt_m
    return mv.ap.set_home(lat, lon, alt), []


def _set_mission_current(mv, c: Command, now: float, link: int):
    seq = int(c.p[0]) if finite(c.p[0]) else -2
    reset = c.p[1] == 1.0
    if seq == -1 and not reset:
        return Verdict(C.MAV_RESULT_ACCEPTED), [Out(None, mv.mission_server.mission_current())]
    v = mv.ap.set_current(seq, reset)
    if not v.ok:
        return v, []
    return v, [Out(None, mv.mission_server.mission_current())]


# ---- telemetry requests --------------------------------------------------------------------------------------------
def _message_id(what: str, v: float, limit: int = 0xFFFFFF) -> tuple[int | None, str]:
    """A message id from a parameter (rounded, as PX4 does), or None and why not."""
    if not finite(v):
        return None, f"{what}: message id missing"
    mid = int(math.floor(v + 0.5))
    if not 0 <= mid <= limit:
        return None, f"{what}: message id {mid} out of range"
    return mid, ""


def _set_message_interval(mv, c: Command, now: float, link: int):
    mid, why = _message_id("Set interval", c.p[0])
    if mid is None:
        return Verdict(C.MAV_RESULT_DENIED, why), []
    interval = float(c.p[1])
    if not finite(interval):
        return Verdict(C.MAV_RESULT_DENIED, "Set interval: interval missing"), []
    if interval > INT32_MAX_US:
        return Verdict(C.MAV_RESULT_DENIED, f"Set interval: {interval:.4g} us > INT32_MAX"), []
    ok = mv.links[link].schedule.set_interval(mid, interval, now)
    return Verdict(C.MAV_RESULT_ACCEPTED if ok else C.MAV_RESULT_UNSUPPORTED), []


def _get_message_interval(mv, c: Command, now: float, link: int):
    mid, why = _message_id("Get interval", c.p[0], 0xFFFF)     # MESSAGE_INTERVAL.message_id is a uint16
    if mid is None:
        return Verdict(C.MAV_RESULT_DENIED, why), []
    iv = mv.links[link].schedule.interval_us(mid)
    return Verdict(C.MAV_RESULT_ACCEPTED), [Out(link, C.MAVLink_message_interval_message(mid, iv))]


def _request_message(mv, c: Command, now: float, link: int):
    mid, why = _message_id("Request message", c.p[0])
    if mid is None:
        return Verdict(C.MAV_RESULT_DENIED, why), []
    msg = mv.produce(mid, now)
    if msg is None:
        return Verdict(C.MAV_RESULT_UNSUPPORTED), []
    return Verdict(C.MAV_RESULT_ACCEPTED), [Out(link, msg)]
