"""The landed detector and ``MAV_LANDED_STATE``.

The vehicle is *airborne* once armed and more than :data:`TAKEOFF_DETECT_M` above the ground; it has *landed* when
the model reports ground contact (or it is within 5 cm of the ground, still) for :data:`LAND_DETECT_S` of simulated
time. ``landed_state``: ON_GROUND when not airborne, TAKEOFF while climbing in a takeoff, LANDING while descending
to land, IN_AIR otherwise (the flight task in charge says which).
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from .events import EventLog, LandedChanged, VehicleState

__all__ = ["LandDetector", "TAKEOFF_DETECT_M", "LAND_DETECT_S"]

M = mavlink
TAKEOFF_DETECT_M = 0.3    # m above ground: airborne
LAND_DETECT_S = 0.3       # s of ground contact (simulated): landed
_STILL_AGL_M, _STILL_VZ = 0.05, 0.1   # m, m/s: "on the ground" without a contact report


class LandDetector:
    """Airborne / landed, the time of the last landing and whether the vehicle took off since it was armed."""

    def __init__(self, events: EventLog):
        self._events = events
        self.airborne = False
        self.landed_state = M.MAV_LANDED_STATE_ON_GROUND
        self.landed_at: float | None = None     # simulated time of the last landing (auto-disarm), None: consumed
        self.took_off = False                   # since the last arm
        self._ground_since: float | None = None

    def armed_now(self) -> None:
        """The vehicle was just armed."""
        self.took_off = False
        self.landed_at = None

    def update(self, st: VehicleState, armed: bool) -> None:
        """Advance with the state of this update."""
        agl = -float(st.pos_ned[2])
        if not self.airborne:
            if armed and agl > TAKEOFF_DETECT_M and not st.on_ground:
                self.airborne = True
                self.took_off = True
                self._ground_since = None
                self.landed_at = None
            return
        still = agl < _STILL_AGL_M and abs(float(st.vel_ned[2])) < _STILL_VZ
        if st.on_ground or still:
            if self._ground_since is None:
                self._ground_since = st.t
            elif st.t - self._ground_since >= LAND_DETECT_S:
                self.airborne = False
                self.landed_at = st.t
                self._events.say("Landing detected")
        else:
            self._ground_since = None

    def update_state(self, taking_off: bool, landing: bool) -> None:
        """``landed_state`` from the detector and what the task in charge is doing; an EXTENDED_SYS_STATE event when
        it changed."""
        if not self.airborne:
            s = M.MAV_LANDED_STATE_ON_GROUND
        elif taking_off:
            s = M.MAV_LANDED_STATE_TAKEOFF
        elif landing:
            s = M.MAV_LANDED_STATE_LANDING
        else:
            s = M.MAV_LANDED_STATE_IN_AIR
        if s != self.landed_state:
            self.landed_state = s
            self._events.emit(LandedChanged(s))
