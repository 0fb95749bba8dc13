"""The PX4 flight-mode codec: HEARTBEAT ``custom_mode`` (``main << 16 | sub << 24``, PX4's ``px4_custom_mode.h``) and
``base_mode`` flags, for the modes this package implements (docs/mavlink.md). Nothing here knows a vehicle: the
codec maps names to numbers and back.
"""

from __future__ import annotations

import enum

from pymavlink.dialects.v20 import common as mavlink

__all__ = ["FlightMode", "MANUAL_MODES", "MODE_CODES", "px4_custom_mode", "mode_from_px4", "mode_from_custom_mode",
           "base_mode_flags"]

M = mavlink
_PX4_MAIN_ALTCTL, _PX4_MAIN_POSCTL, _PX4_MAIN_AUTO, _PX4_MAIN_OFFBOARD, _PX4_MAIN_STABILIZED = 2, 3, 4, 6, 7
_SUB_TAKEOFF, _SUB_LOITER, _SUB_MISSION, _SUB_RTL, _SUB_LAND, _SUB_FOLLOW = 2, 3, 4, 5, 6, 8
_SUB_ORBIT = 1   # POSCTL.ORBIT


class FlightMode(enum.Enum):
    """The PX4 modes we implement (value: the name PX4/QGC show)."""

    HOLD = "Hold"
    TAKEOFF = "Takeoff"
    MISSION = "Mission"
    RTL = "Return"
    LAND = "Land"
    OFFBOARD = "Offboard"
    POSITION = "Position"
    ALTITUDE = "Altitude"
    STABILIZED = "Stabilized"
    ORBIT = "Orbit"
    FOLLOW_TARGET = "Follow target"


#: Modes flown from MANUAL_CONTROL sticks.
MANUAL_MODES = frozenset({FlightMode.POSITION, FlightMode.ALTITUDE, FlightMode.STABILIZED})


#: (main_mode, sub_mode) of each mode (``px4_custom_mode.h``).
MODE_CODES: dict[FlightMode, tuple[int, int]] = {
    FlightMode.HOLD: (_PX4_MAIN_AUTO, _SUB_LOITER),
    FlightMode.TAKEOFF: (_PX4_MAIN_AUTO, _SUB_TAKEOFF),
    FlightMode.MISSION: (_PX4_MAIN_AUTO, _SUB_MISSION),
    FlightMode.RTL: (_PX4_MAIN_AUTO, _SUB_RTL),
    FlightMode.LAND: (_PX4_MAIN_AUTO, _SUB_LAND),
    FlightMode.OFFBOARD: (_PX4_MAIN_OFFBOARD, 0),
    FlightMode.POSITION: (_PX4_MAIN_POSCTL, 0),
    FlightMode.ALTITUDE: (_PX4_MAIN_ALTCTL, 0),
    FlightMode.STABILIZED: (_PX4_MAIN_STABILIZED, 0),
    FlightMode.ORBIT: (_PX4_MAIN_POSCTL, _SUB_ORBIT),
    FlightMode.FOLLOW_TARGET: (_PX4_MAIN_AUTO, _SUB_FOLLOW),
}


def px4_custom_mode(mode: FlightMode) -> int:
    """HEARTBEAT ``custom_mode`` of a mode: ``main << 16 | sub << 24`` (Hold = 0x03040000)."""
    main, sub = MODE_CODES[mode]
    return (main << 16) | (sub << 24)


def mode_from_px4(main: int, sub: int) -> FlightMode | None:
    """The mode for a PX4 (main, sub) pair, or None if we do not implement it (MANUAL, ACRO, AUTO.READY, …)."""
    if main == _PX4_MAIN_OFFBOARD:
        return FlightMode.OFFBOARD
    if main == _PX4_MAIN_POSCTL:
        return {0: FlightMode.POSITION, _SUB_ORBIT: FlightMode.ORBIT}.get(sub)
    if main in (_PX4_MAIN_ALTCTL, _PX4_MAIN_STABILIZED):
        return FlightMode.ALTITUDE if main == _PX4_MAIN_ALTCTL else FlightMode.STABILIZED
    if main == _PX4_MAIN_AUTO:
        for mode, code in MODE_CODES.items():
            if code == (main, sub):
                return mode
    return None


def mode_from_custom_mode(custom_mode: int) -> FlightMode | None:
    """The mode for a 32-bit PX4 ``custom_mode`` (as in HEARTBEAT and the SET_MODE message)."""
    return mode_from_px4((int(custom_mode) >> 16) & 0xFF, (int(custom_mode) >> 24) & 0xFF)


def base_mode_flags(mode: FlightMode, armed: bool) -> int:
    """HEARTBEAT ``base_mode`` as PX4 sets it: CUSTOM_MODE_ENABLED always, AUTO|GUIDED|STABILIZE in auto and offboard
    modes, MANUAL_INPUT|GUIDED|STABILIZE in Position, SAFETY_ARMED when armed (disarmed Hold = 0x1D, armed 0x9D)."""
    f = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if mode == FlightMode.POSITION:
        f |= M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED
    elif mode in MANUAL_MODES:
        f |= M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
    else:
        f |= M.MAV_MODE_FLAG_AUTO_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED
    if armed:
        f |= M.MAV_MODE_FLAG_SAFETY_ARMED
    return f
