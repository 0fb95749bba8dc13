"""Mission items and plans: typed values, MAVLink conversions and validation (PX4 semantics).

A :class:`MissionItem` is one ``MISSION_ITEM_INT`` without the addressing: ``x``/``y`` are integers (latitude and
longitude in degrees·1e7 for global frames, metres·1e4 for local frames, the raw value for ``MAV_FRAME_MISSION``),
``z`` is a float (altitude in metres, AMSL for ``MAV_FRAME_GLOBAL[_INT]``, above home for ``*_RELATIVE_ALT*``).
The four parameters and ``z`` are stored as float32 values, exactly as they travel on the wire, so a plan read
from a file, uploaded and downloaded again compares equal to itself. Two items compare equal when every field is
bitwise equal after that rounding; NaN equals NaN (a NaN yaw means "keep heading" and is common).

A :class:`Mission` is an immutable tuple of items of one ``mission_type`` (MISSION 0, FENCE 1, RALLY 2). Following
PX4 (docs/mavlink.md), sequence number 0 is the first real item; there is no home item.

Validation returns a ``MAV_MISSION_RESULT`` code, the value a vehicle puts in ``MISSION_ACK.type``:

======================================  ==========================================================================
check                                   result
======================================  ==========================================================================
command not supported for the type      ``MAV_MISSION_UNSUPPORTED`` (3)
frame not allowed for the command       ``MAV_MISSION_UNSUPPORTED_FRAME`` (2)
bad param1 … param4                     ``MAV_MISSION_INVALID_PARAM1`` … ``_PARAM4`` (6 … 9)
latitude / longitude / altitude         ``MAV_MISSION_INVALID_PARAM5_X`` / ``_PARAM6_Y`` / ``_PARAM7`` (10-12)
seq ≠ index, DO_JUMP to a missing item  ``MAV_MISSION_INVALID_SEQUENCE`` (13)
more than ``max_items`` items           ``MAV_MISSION_NO_SPACE`` (4)
other malformed field                   ``MAV_MISSION_INVALID`` (5)
======================================  ==========================================================================

Supported flight-plan commands (docs/mavlink.md): NAV_WAYPOINT 16, NAV_LOITER_UNLIM 17, NAV_LOITER_TIME 19,
NAV_RETURN_TO_LAUNCH 20, NAV_LAND 21, NAV_TAKEOFF 22, NAV_DELAY 93, DO_JUMP 177, DO_CHANGE_SPEED 178,
DO_SET_HOME 179. Positional nav items accept the global frames 0/3/5/6; position-free items (RTL, NAV_DELAY, the
DO commands) accept ``MAV_FRAME_MISSION`` (2) and, because ground stations send them that way, 0/3/5/6 too. Local
frames are rejected (PX4 and ArduPilot only fly global frames in missions, devguide mission.md). Fence plans accept
the ``NAV_FENCE_*`` commands 5000–5004, rally plans ``NAV_RALLY_POINT`` 5100; they are checked for positions and
radii only.
"""

from __future__ import annotations

import dataclasses
import math
import struct
from dataclasses import dataclass, field
from typing import Any, Iterable, Iterator

from pymavlink.dialects.v20 import common as mavlink

from .fence_rules import check_fence_item

__all__ = [
    "MissionItem", "Mission", "ValidationResult", "MissionItemError",
    "validate_item", "check_item", "check_plan", "item_from_message", "result_name",
    "SUPPORTED_COMMANDS", "FENCE_COMMANDS", "RALLY_COMMANDS", "GLOBAL_FRAMES", "LOCAL_FRAMES",
    "DEFAULT_MAX_ITEMS", "INT32_MAX", "ALT_MIN_M", "ALT_MAX_M", "MISSION_TYPES",
]

INT32_MAX = 2**31 - 1
INT32_MIN = -(2**31)
#: Default capacity of a plan (PX4 stores up to ~2000 items in dataman; 1000 is plenty for a SITL).
DEFAULT_MAX_ITEMS = 1000
#: Accepted altitude range (m) for positional items, AMSL or relative (a sanity bound, not terrain-aware).
ALT_MIN_M = -1000.0
ALT_MAX_M = 100_000.0

#: Frames whose x/y are latitude/longitude (degrees·1e7 in MISSION_ITEM_INT).
GLOBAL_FRAMES = frozenset({
    mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_INT,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
})
#: Frames whose x/y are local metres (metres·1e4 in MISSION_ITEM_INT).
LOCAL_FRAMES = frozenset({1, 4, 7, 8, 9, 20, 21})
#: Frames in which we fly positional items: AMSL (0, 5) or above home (3, 6).
_NAV_FRAMES = frozenset({0, 3, 5, 6})
#: Frames accepted for items without a position (MISSION, plus what GCSes send in practice).
_FREE_FRAMES = frozenset({mavlink.MAV_FRAME_MISSION}) | _NAV_FRAMES

_C = mavlink
#: Flight-plan commands we execute.
SUPPORTED_COMMANDS = frozenset({
    _C.MAV_CMD_NAV_WAYPOINT, _C.MAV_CMD_NAV_LOITER_UNLIM, _C.MAV_CMD_NAV_LOITER_TIME,
    _C.MAV_CMD_NAV_RETURN_TO_LAUNCH, _C.MAV_CMD_NAV_LAND, _C.MAV_CMD_NAV_TAKEOFF, _C.MAV_CMD_NAV_DELAY,
    _C.MAV_CMD_DO_JUMP, _C.MAV_CMD_DO_CHANGE_SPEED, _C.MAV_CMD_DO_SET_HOME,
})
#: Geofence plan commands (the FENCE plan, enforced by :mod:`fahex_sitl.sitl.autopilot.geofence`).
FENCE_COMMANDS = frozenset({
    _C.MAV_CMD_NAV_FENCE_RETURN_POINT, _C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
    _C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION, _C.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
    _C.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
})
#: Rally plan commands.
RALLY_COMMANDS = frozenset({_C.MAV_CMD_NAV_RALLY_POINT})
#: The plan types we store.
MISSION_TYPES = (_C.MAV_MISSION_TYPE_MISSION, _C.MAV_MISSION_TYPE_FENCE, _C.MAV_MISSION_TYPE_RALLY)
_COMMANDS_BY_TYPE = {
    _C.MAV_MISSION_TYPE_MISSION: SUPPORTED_COMMANDS,
    _C.MAV_MISSION_TYPE_FENCE: FENCE_COMMANDS,
    _C.MAV_MISSION_TYPE_RALLY: RALLY_COMMANDS,
}
#: Items whose x/y/z are a position that must be valid.
_POSITIONAL = frozenset({
    _C.MAV_CMD_NAV_WAYPOINT, _C.MAV_CMD_NAV_LOITER_UNLIM, _C.MAV_CMD_NAV_LOITER_TIME, _C.MAV_CMD_NAV_LAND,
    _C.MAV_CMD_NAV_TAKEOFF,
}) | FENCE_COMMANDS | RALLY_COMMANDS
#: Positional items for which lat/lon (0, 0) or unset mean "the current position" (PX4 behaviour).
_HERE_ALLOWED = frozenset({_C.MAV_CMD_NAV_TAKEOFF, _C.MAV_CMD_NAV_LAND})

_F32 = struct.Struct("<f")
_U32 = struct.Struct("<I")


def _f32(value: Any) -> float:
    """Round to float32 as on the wire; canonical NaN, −0 → +0, out-of-range → ±inf."""
    v = float(value)
    if math.isnan(v):
        return math.nan
    if v == 0.0:
        return 0.0
    try:
        return _F32.unpack(_F32.pack(v))[0]
    except OverflowError:  # beyond float32 even after rounding
        return math.copysign(math.inf, v)


def _bits(v: float) -> int:
    """Bit pattern of a float32 value with all NaNs mapped to one pattern (used for equality and hashing)."""
    if math.isnan(v):
        return 0x7FC00000
    return _U32.unpack(_F32.pack(v))[0]


def _scale(frame: int) -> float:
    if frame in GLOBAL_FRAMES:
        return 1e7
    if frame in LOCAL_FRAMES:
        return 1e4
    return 1.0


def _float_to_int32(value: float, scale: float) -> int:
    """Encode a float x/y; NaN/inf → INT32_MAX ("unset", as COMMAND_INT), saturating at the int32 limits."""
    if not math.isfinite(value):
        return INT32_MAX
    v = round(value * scale)
    return max(INT32_MIN, min(INT32_MAX, v))


def _int32_to_float(value: int, scale: float) -> float:
    if value == INT32_MAX:
        return math.nan
    return value / scale


class MissionItemError(ValueError):
    """A MAVLink message could not be turned into a :class:`MissionItem`; ``result`` is the MAV_MISSION_RESULT."""

    def __init__(self, result: int, message: str):
        self.result = result
        super().__init__(message)


@dataclass(frozen=True, eq=False)
class MissionItem:
    """One mission item (a ``MISSION_ITEM_INT`` without addressing).

    Attributes
    ----------
    seq : index in the plan, from 0 (PX4: seq 0 is a real item).
    frame : ``MAV_FRAME`` of x/y/z.
    command : ``MAV_CMD``.
    current : 1 if this is the current item (meaningful on download only).
    autocontinue : 1 to continue to the next item when this one completes.
    param1, param2, param3, param4 : command parameters (float32).
    x, y : latitude, longitude (degrees·1e7) in global frames; metres·1e4 in local frames; raw param5/param6 in
        ``MAV_FRAME_MISSION``. ``INT32_MAX`` means "unset" (a NaN in a float message).
    z : altitude (m; AMSL or relative to home depending on ``frame``) or raw param7 (float32).
    mission_type : ``MAV_MISSION_TYPE`` (0 mission, 1 fence, 2 rally).
    """

    seq: int
    frame: int
    command: int
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION

    def __post_init__(self) -> None:
        for name in ("seq", "frame", "command", "current", "autocontinue", "x", "y", "mission_type"):
            v = getattr(self, name)
            if isinstance(v, float):
                if not v.is_integer():
                    raise TypeError(f"MissionItem.{name} must be an integer, got {v!r}")
                object.__setattr__(self, name, int(v))
            elif not isinstance(v, int):
                raise TypeError(f"MissionItem.{name} must be an integer, got {type(v).__name__}")
            else:
                object.__setattr__(self, name, int(v))  # bool → int
        for name in ("param1", "param2", "param3", "param4", "z"):
            object.__setattr__(self, name, _f32(getattr(self, name)))

    # --- equality ---------------------------------------------------------------------------------------------
    def _key(self) -> tuple:
        return (self.seq, self.frame, self.command, self.current, self.autocontinue,
                _bits(self.param1), _bits(self.param2), _bits(self.param3), _bits(self.param4),
                self.x, self.y, _bits(self.z), self.mission_type)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, MissionItem):
            return NotImplemented
        return self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    def replace(self, **changes: Any) -> "MissionItem":
        """A copy with some fields changed (``dataclasses.replace``)."""
        return dataclasses.replace(self, **changes)

    # --- positions ----------------------------------------------------------------------------------------------
    @property
    def lat_deg(self) -> float:
        """Latitude (deg) for global frames, NaN if unset."""
        return _int32_to_float(self.x, 1e7)

    @property
    def lon_deg(self) -> float:
        """Longitude (deg) for global frames, NaN if unset."""
        return _int32_to_float(self.y, 1e7)

    @property
    def param5(self) -> float:
        """x as the float a ``MISSION_ITEM`` carries (degrees for global frames, metres for local ones)."""
        return _int32_to_float(self.x, _scale(self.frame))

    @property
    def param6(self) -> float:
        """y as the float a ``MISSION_ITEM`` carries."""
        return _int32_to_float(self.y, _scale(self.frame))

    @classmethod
    def from_floats(cls, seq: int, frame: int, command: int, params: Iterable[float], *, current: int = 0,
                    autocontinue: int = 1, mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION) -> "MissionItem":
        """Build from the seven float parameters of ``MISSION_ITEM`` / QGC files (param5/6 in degrees for global
        frames, metres for local frames, raw otherwise; NaN param5/6 → ``INT32_MAX`` "unset")."""
        p = [float(v) for v in params]
        if len(p) != 7:
            raise ValueError(f"expected 7 parameters, got {len(p)}")
        s = _scale(frame)
        return cls(seq=seq, frame=frame, command=command, current=current, autocontinue=autocontinue,
                   param1=p[0], param2=p[1], param3=p[2], param4=p[3],
                   x=_float_to_int32(p[4], s), y=_float_to_int32(p[5], s), z=p[6], mission_type=mission_type)

    def float_params(self) -> tuple[float, float, float, float, float, float, float]:
        """The seven parameters as floats (param5/6 decoded as in :meth:`from_floats`)."""
        return (self.param1, self.param2, self.param3, self.param4, self.param5, self.param6, self.z)

    # --- MAVLink ------------------------------------------------------------------------------------------------
    @classmethod
    def from_mission_item_int(cls, msg: Any) -> "MissionItem":
        """From a ``MISSION_ITEM_INT`` message (any pymavlink dialect)."""
        return cls(seq=msg.seq, frame=msg.frame, command=msg.command, current=msg.current,
                   autocontinue=msg.autocontinue, param1=msg.param1, param2=msg.param2, param3=msg.param3,
                   param4=msg.param4, x=msg.x, y=msg.y, z=msg.z,
                   mission_type=getattr(msg, "mission_type", mavlink.MAV_MISSION_TYPE_MISSION))

    @classmethod
    def from_mission_item(cls, msg: Any) -> "MissionItem":
        """From a legacy ``MISSION_ITEM`` (float x/y, degrees in global frames)."""
        return cls.from_floats(msg.seq, msg.frame, msg.command,
                               (msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z),
                               current=msg.current, autocontinue=msg.autocontinue,
                               mission_type=getattr(msg, "mission_type", mavlink.MAV_MISSION_TYPE_MISSION))

    def to_mission_item_int(self, target_system: int, target_component: int,
                            current: int | None = None) -> mavlink.MAVLink_mission_item_int_message:
        """As a ``MISSION_ITEM_INT`` addressed to ``target_system:target_component``; ``current`` overrides."""
        return mavlink.MAVLink_mission_item_int_message(
            target_system, target_component, self.seq, self.frame, self.command,
            self.current if current is None else int(current), self.autocontinue,
            self.param1, self.param2, self.param3, self.param4, self.x, self.y, self.z, self.mission_type)

    def to_mission_item(self, target_system: int, target_component: int,
                        current: int | None = None) -> mavlink.MAVLink_mission_item_message:
        """As a legacy ``MISSION_ITEM`` (float x/y; latitude/longitude lose precision to float32, ~1 m)."""
        return mavlink.MAVLink_mission_item_message(
            target_system, target_component, self.seq, self.frame, self.command,
            self.current if current is None else int(current), self.autocontinue,
            self.param1, self.param2, self.param3, self.param4, self.param5, self.param6, self.z,
            self.mission_type)


def item_from_message(msg: Any) -> MissionItem:
    """A :class:`MissionItem` from ``MISSION_ITEM_INT`` or ``MISSION_ITEM``; dispatches on ``msg.get_type()``.

    Raises
    ------
    MissionItemError
        If the message is of another type or a field cannot be represented (result ``MAV_MISSION_INVALID``).
    """
    kind = msg.get_type()
    try:
        if kind == "MISSION_ITEM_INT":
            return MissionItem.from_mission_item_int(msg)
        if kind == "MISSION_ITEM":
            return MissionItem.from_mission_item(msg)
    except (TypeError, ValueError, OverflowError) as err:
        raise MissionItemError(mavlink.MAV_MISSION_INVALID, f"malformed {kind}: {err}") from err
    raise MissionItemError(mavlink.MAV_MISSION_INVALID, f"not a mission item: {kind}")


@dataclass(frozen=True)
class ValidationResult:
    """Outcome of a check: a ``MAV_MISSION_RESULT`` code, a one-line reason and the offending item (if any)."""

    result: int = mavlink.MAV_MISSION_ACCEPTED
    reason: str = ""
    seq: int | None = None

    @property
    def ok(self) -> bool:
        """True when the result is ``MAV_MISSION_ACCEPTED``."""
        return self.result == mavlink.MAV_MISSION_ACCEPTED

    def __str__(self) -> str:
        where = f"item {self.seq}: " if self.seq is not None else ""
        return f"{result_name(self.result)}: {where}{self.reason}" if not self.ok else "accepted"


_OK = ValidationResult()


def result_name(code: int) -> str:
    """Name of a MAV_MISSION_RESULT code, e.g. ``'MAV_MISSION_INVALID_PARAM5_X'``."""
    entry = mavlink.enums["MAV_MISSION_RESULT"].get(code)
    return entry.name if entry is not None else f"MAV_MISSION_RESULT({code})"


def _bad(result: int, item: MissionItem, reason: str) -> ValidationResult:
    return ValidationResult(result, reason, item.seq)


def _nonneg_or_nan(v: float) -> bool:
    return math.isnan(v) or (math.isfinite(v) and v >= 0.0)


def _is_int_valued(v: float) -> bool:
    return math.isfinite(v) and float(v).is_integer()


def _check_position(item: MissionItem) -> ValidationResult:
    x, y = item.x, item.y
    here = (x == 0 and y == 0) or (x == INT32_MAX and y == INT32_MAX)
    if not (here and item.command in _HERE_ALLOWED):
        if not -900_000_000 <= x <= 900_000_000:
            return _bad(mavlink.MAV_MISSION_INVALID_PARAM5_X, item,
                        f"latitude {_int32_to_float(x, 1e7)} out of range")
        if not -1_800_000_000 <= y <= 1_800_000_000:
            return _bad(mavlink.MAV_MISSION_INVALID_PARAM6_Y, item,
                        f"longitude {_int32_to_float(y, 1e7)} out of range")
    z = item.z
    if item.command == mavlink.MAV_CMD_NAV_LAND and math.isnan(z):
        return _OK  # landing altitude is ignored; NaN is fine
    if not (math.isfinite(z) and ALT_MIN_M <= z <= ALT_MAX_M):
        return _bad(mavlink.MAV_MISSION_INVALID_PARAM7, item, f"altitude {z!r} m out of range")
    return _OK


def check_item(item: MissionItem) -> ValidationResult:
    """Check one item on its own (everything except cross-item references such as DO_JUMP targets).

    Returns
    -------
    ValidationResult
        ``result`` is ``MAV_MISSION_ACCEPTED`` or the error code for ``MISSION_ACK`` (see module docstring).
    """
    C = mavlink
    if not (0 <= item.seq <= 0xFFFF and 0 <= item.frame <= 0xFF and 0 <= item.command <= 0xFFFF
            and item.current in (0, 1) and item.autocontinue in (0, 1)):
        return _bad(C.MAV_MISSION_INVALID, item, "seq/frame/command/current/autocontinue out of range")
    if not (INT32_MIN <= item.x <= INT32_MAX):
        return _bad(C.MAV_MISSION_INVALID_PARAM5_X, item, "x outside int32")
    if not (INT32_MIN <= item.y <= INT32_MAX):
        return _bad(C.MAV_MISSION_INVALID_PARAM6_Y, item, "y outside int32")
    if item.mission_type == C.MAV_MISSION_TYPE_FENCE:      # PX4's fence rules (fence_rules module docstring)
        result, reason = check_fence_item(item.frame, item.command, item.param1)
        return _OK if result == C.MAV_MISSION_ACCEPTED else _bad(result, item, reason)
    allowed = _COMMANDS_BY_TYPE.get(item.mission_type)
    if allowed is None:
        return _bad(C.MAV_MISSION_UNSUPPORTED, item, f"mission_type {item.mission_type} not supported")
    cmd = item.command
    if cmd not in allowed:
        return _bad(C.MAV_MISSION_UNSUPPORTED, item, f"command {cmd} not supported")

    positional = cmd in _POSITIONAL or (cmd == C.MAV_CMD_DO_SET_HOME and item.param1 == 0.0)
    frames = _NAV_FRAMES if positional else _FREE_FRAMES
    if item.frame not in frames:
        return _bad(C.MAV_MISSION_UNSUPPORTED_FRAME, item, f"frame {item.frame} not supported for command {cmd}")

    p1, p2 = item.param1, item.param2
    if cmd == C.MAV_CMD_NAV_WAYPOINT:
        if not _nonneg_or_nan(p1):
            return _bad(C.MAV_MISSION_INVALID_PARAM1, item, f"hold time {p1!r} s must be >= 0")
        if not _nonneg_or_nan(p2):
            return _bad(C.MAV_MISSION_INVALID_PARAM2, item, f"acceptance radius {p2!r} m must be >= 0")
    elif cmd == C.MAV_CMD_NAV_LOITER_TIME:
        if not (math.isfinite(p1) and p1 >= 0.0):
            return _bad(C.MAV_MISSION_INVALID_PARAM1, item, f"loiter time {p1!r} s must be >= 0")
    elif cmd == C.MAV_CMD_NAV_DELAY:
        if not (math.isfinite(p1) and (p1 >= 0.0 or p1 == -1.0)):
            return _bad(C.MAV_MISSION_INVALID_PARAM1, item, f"delay {p1!r} s must be >= 0 (or -1: time of day)")
    elif cmd == C.MAV_CMD_DO_JUMP:
        if not (_is_int_valued(p1) and p1 >= 0):
            return _bad(C.MAV_MISSION_INVALID_PARAM1, item, f"jump target {p1!r} must be an item number")
        if not (_is_int_valued(p2) and p2 >= -1):
            return _bad(C.MAV_MISSION_INVALID_PARAM2, item, f"repeat count {p2!r} must be an integer >= -1")
    elif cmd == C.MAV_CMD_DO_CHANGE_SPEED:
        if not (_is_int_valued(p1) and 0 <= p1 <= 3):
            return _bad(C.MAV_MISSION_INVALID_PARAM1, item, f"speed type {p1!r} must be 0..3")
        if not (math.isfinite(p2) and (p2 >= 0.0 or p2 in (-1.0, -2.0))):
            return _bad(C.MAV_MISSION_INVALID_PARAM2, item, f"speed {p2!r} m/s must be >= 0, -1 or -2")
    elif cmd == C.MAV_CMD_DO_SET_HOME:
        if p1 not in (0.0, 1.0):
            return _bad(C.MAV_MISSION_INVALID_PARAM1, item, f"use-current {p1!r} must be 0 or 1")
    elif cmd in (C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION):
        if not (_is_int_valued(p1) and p1 >= 3):
            return _bad(C.MAV_MISSION_INVALID_PARAM1, item, f"vertex count {p1!r} must be >= 3")
    elif cmd in (C.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, C.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION):
        if not (math.isfinite(p1) and p1 > 0.0):
            return _bad(C.MAV_MISSION_INVALID_PARAM1, item, f"radius {p1!r} m must be > 0")

    if positional:
        if cmd in FENCE_COMMANDS and cmd != C.MAV_CMD_NAV_FENCE_RETURN_POINT and math.isnan(item.z):
            item = item.replace(z=0.0)  # fence vertices/circles carry no altitude
        return _check_position(item)
    return _OK


def validate_item(item: MissionItem) -> int:
    """``MAV_MISSION_RESULT`` of :func:`check_item` (0 = ``MAV_MISSION_ACCEPTED``)."""
    return check_item(item).result


def check_plan(items: Iterable[MissionItem], mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION,
               max_items: int = DEFAULT_MAX_ITEMS) -> ValidationResult:
    """Check a whole plan: size, sequence numbers, each item, and DO_JUMP targets.

    Parameters
    ----------
    items : the plan, in order.
    mission_type : the plan's ``MAV_MISSION_TYPE``; every item must carry it.
    max_items : capacity; a longer plan gives ``MAV_MISSION_NO_SPACE``.
    """
    items = tuple(items)
    C = mavlink
    if mission_type not in _COMMANDS_BY_TYPE:
        return ValidationResult(C.MAV_MISSION_UNSUPPORTED, f"mission_type {mission_type} not supported")
    if len(items) > max_items:
        return ValidationResult(C.MAV_MISSION_NO_SPACE, f"{len(items)} items, at most {max_items}")
    for i, item in enumerate(items):
        if item.seq != i:
            return ValidationResult(C.MAV_MISSION_INVALID_SEQUENCE, f"item at index {i} has seq {item.seq}", i)
        if item.mission_type != mission_type:
            return ValidationResult(C.MAV_MISSION_INVALID, f"mission_type {item.mission_type}, plan is "
                                                          f"{mission_type}", i)
        verdict = check_item(item)
        if not verdict.ok:
            return verdict
    for item in items:
        if item.command == C.MAV_CMD_DO_JUMP and mission_type == C.MAV_MISSION_TYPE_MISSION:
            target = int(item.param1)
            if target >= len(items) or target == item.seq:
                return _bad(C.MAV_MISSION_INVALID_SEQUENCE, item,
                            f"DO_JUMP to item {target} (plan has {len(items)} items)")
    return _OK


@dataclass(frozen=True)
class Mission:
    """An immutable plan: a tuple of :class:`MissionItem` with ``seq`` 0..n−1 and one ``mission_type``.

    Construction does not validate (a file reader or the protocol wants the precise error); call
    :meth:`validate`. Iterating, ``len`` and indexing go to ``items``.
    """

    items: tuple[MissionItem, ...] = field(default_factory=tuple)
    mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION

    def __post_init__(self) -> None:
        items = tuple(self.items)
        for it in items:
            if not isinstance(it, MissionItem):
                raise TypeError(f"Mission items must be MissionItem, got {type(it).__name__}")
        object.__setattr__(self, "items", items)

    def __len__(self) -> int:
        return len(self.items)

    def __iter__(self) -> Iterator[MissionItem]:
        return iter(self.items)

    def __getitem__(self, index: int) -> MissionItem:
        return self.items[index]

    def validate(self, max_items: int = DEFAULT_MAX_ITEMS) -> ValidationResult:
        """Check the whole plan (:func:`check_plan`)."""
        return check_plan(self.items, self.mission_type, max_items)

    @classmethod
    def from_items(cls, items: Iterable[MissionItem],
                   mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION) -> "Mission":
        """A plan from items in order, renumbering ``seq`` 0..n−1 and setting ``mission_type`` on each.

        DO_JUMP targets (param1) are left as given: they must already be the 0-based positions in ``items``.
        """
        return cls(tuple(it.replace(seq=i, mission_type=mission_type) for i, it in enumerate(items)), mission_type)
