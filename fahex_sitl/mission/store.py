"""The vehicle's mission store: the one owner of its plans and of the mission's progress (ArduPilot's AP_Mission).

A :class:`MissionStore` holds the three plans (MISSION, FENCE, RALLY: :data:`~.items.MISSION_TYPES`), the current
item of the flight plan and the ``MISSION_STATE``. The mission protocol server
(:class:`~fahex_sitl.mavlink.mission_server.MissionServer`) writes the plans into it and reads the progress from it
for ``MISSION_CURRENT``; the mission executor (:mod:`fahex_sitl.sitl.autopilot.mission`) reads the flight plan from
it and writes the progress. Nothing else keeps a copy: whoever needs the plan reads it here, and
:attr:`MissionStore.revision` tells a reader that a plan was replaced since it last looked.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from .items import MISSION_TYPES, Mission

__all__ = ["MissionStore", "MISSION_MODE_ACTIVE", "MISSION_MODE_SUSPENDED"]

_MISSION = mavlink.MAV_MISSION_TYPE_MISSION
#: ``MISSION_CURRENT.mission_mode``: 1 = in a mode that executes the mission, 2 = suspended (any other mode).
MISSION_MODE_ACTIVE, MISSION_MODE_SUSPENDED = 1, 2


class MissionStore:
    """Plans and progress of one vehicle (module docstring).

    Attributes
    ----------
    current_seq : the flight plan's current item (0 when it is empty).
    mission_state : ``MISSION_STATE`` of the flight plan (NO_MISSION, NOT_STARTED, ACTIVE, PAUSED, COMPLETE).
    mission_mode : ``MISSION_CURRENT.mission_mode``: 1 while a mode executes the mission, 2 otherwise.
    version : incremented whenever any plan is replaced or cleared.
    revision : per plan type, the :attr:`version` at which that plan was last replaced.
    """

    def __init__(self):
        self._plans: dict[int, Mission] = {t: Mission((), t) for t in MISSION_TYPES}
        self.current_seq = 0
        self.mission_state: int = mavlink.MISSION_STATE_NO_MISSION
        self.mission_mode: int = MISSION_MODE_SUSPENDED
        self.version = 0
        self.revision: dict[int, int] = dict.fromkeys(MISSION_TYPES, 0)

    @property
    def mission(self) -> Mission:
        """The flight plan (``MAV_MISSION_TYPE_MISSION``)."""
        return self._plans[_MISSION]

    def plan(self, mission_type: int) -> Mission:
        """The plan of a type (MISSION, FENCE or RALLY)."""
        return self._plans[mission_type]

    def replace(self, plan: Mission, current_seq: int = 0) -> None:
        """Install ``plan`` (already validated) in place of the stored plan of its type; a new flight plan starts at
        ``current_seq`` (0 when it is not in the plan), NOT_STARTED (NO_MISSION when empty)."""
        mt = plan.mission_type
        self._plans[mt] = plan
        self.version += 1
        self.revision[mt] = self.version
        if mt == _MISSION:
            self.current_seq = current_seq if 0 <= current_seq < len(plan) else 0
            self.mission_state = (mavlink.MISSION_STATE_NOT_STARTED if len(plan)
                                  else mavlink.MISSION_STATE_NO_MISSION)
