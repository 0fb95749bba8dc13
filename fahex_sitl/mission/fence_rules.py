"""What a FENCE plan item (``MAV_MISSION_TYPE_FENCE``) must satisfy to be stored: PX4's rules, no more.

PX4 (``MavlinkMissionManager::parse_mavlink_mission_item`` and the FENCE branch of ``handle_mission_item_both``)
stores a fence item when

- its frame is a global one PX4 parses (``GLOBAL``, ``GLOBAL_RELATIVE_ALT`` and their ``_INT`` forms), else
  ``MAV_MISSION_UNSUPPORTED_FRAME`` (``MISSION``-frame items carry no position: a fence command there is
  ``MAV_MISSION_UNSUPPORTED``);
- its command is a fence command (5000–5004), else ``MAV_MISSION_UNSUPPORTED`` (PX4 also stores other navigation
  commands in a fence plan and then ignores them; this vehicle refuses them: docs/mavlink.md, "Geofence");
- a polygon vertex counts at least 3 vertices, ``param1`` rounded as PX4 does (``uint16(param1 + 0.5)``), else
  ``MAV_MISSION_ERROR`` (PX4's "Fence: too few vertices").

Nothing else is checked: a circle of any radius is stored — zero included, which MAVSDK sends — as are the
altitude and the position fields. Which stored zones the breach test uses is :mod:`fahex_sitl.sitl.autopilot.geofence`'s
business (a circle of radius 0 contains no point, as in PX4's ``Geofence::insideCircle``).
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink

__all__ = ["FENCE_FRAMES", "check_fence_item", "vertex_count"]

C = mavlink
#: Frames PX4 parses fence items in.
FENCE_FRAMES = frozenset({C.MAV_FRAME_GLOBAL, C.MAV_FRAME_GLOBAL_RELATIVE_ALT, C.MAV_FRAME_GLOBAL_INT,
                          C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})
_POLYGON = frozenset({C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION})
_FENCE = _POLYGON | {C.MAV_CMD_NAV_FENCE_RETURN_POINT, C.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
                     C.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION}


def vertex_count(param1: float) -> int:
    """A polygon vertex's ``param1`` as PX4 reads it: ``uint16(param1 + 0.5)`` (NaN and negatives: 0)."""
    if not math.isfinite(param1) or param1 + 0.5 < 0.0:
        return 0
    return int(param1 + 0.5) & 0xFFFF


def check_fence_item(frame: int, command: int, param1: float) -> tuple[int, str]:
    """``(MAV_MISSION_RESULT, reason)`` of one fence item (module docstring); ``(MAV_MISSION_ACCEPTED, "")`` if
    PX4 stores it."""
    if frame == C.MAV_FRAME_MISSION:
        return C.MAV_MISSION_UNSUPPORTED, f"command {command} needs a global frame in a fence plan"
    if frame not in FENCE_FRAMES:
        return C.MAV_MISSION_UNSUPPORTED_FRAME, f"frame {frame} not supported for fence items"
    if command not in _FENCE:
        return C.MAV_MISSION_UNSUPPORTED, f"command {command} is not a fence command"
    if command in _POLYGON and vertex_count(param1) < 3:
        return C.MAV_MISSION_ERROR, f"fence polygon of {param1!r} vertices: too few"
    return C.MAV_MISSION_ACCEPTED, ""
