"""Hold, Takeoff, Land and Return (PX4 AUTO.LOITER, AUTO.TAKEOFF, AUTO.LAND, AUTO.RTL).

Hold
    Hold the braking point (in air) or sit at idle (on ground); the boot mode.
Takeoff
    Climb vertically to the takeoff altitude when armed, then Hold.
Land
    Descend in place (MPC_LAND_SPEED below MPC_LAND_ALT2), land; the commander disarms after COM_DISARM_LAND.
Return
    Climb to max(RTL_RETURN_ALT, current), at most the ceiling of :mod:`.envelope`, fly home, wait RTL_LAND_DELAY
    (< 0: forever), land.

Land, Return and the mission's NAV_LAND share one descent: :func:`descend_or_landed`.
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from ...mavlink.px4_modes import FlightMode
from .envelope import ALT_CEILING_M
from .events import rejected
from .task import FlightTask

__all__ = ["HoldTask", "TakeoffTask", "LandTask", "RtlTask", "descend_or_landed", "TAKEOFF_DONE_M"]

M = mavlink
TAKEOFF_DONE_M = 0.3      # m: takeoff altitude reached
_RTL_CLIMB_DONE_M = 0.5   # m below the return altitude: climb done
_RTL_HOME_M, _RTL_STILL = 1.0, 0.5   # m from home and m/s: arrived over home


def descend_or_landed(ap, xy) -> bool:
    """One step of a landing: descend over ``xy`` while airborne; once the landed detector has seen the ground, sit
    at ground idle and return True."""
    if ap.airborne:
        ap.setpoints.descend(xy, ap.agl)
        return False
    ap.setpoints.ground_idle(ap.state)
    return True


class HoldTask(FlightTask):
    """AUTO.LOITER."""

    def enter(self) -> None:
        self.ap.setpoints.hold_here(self.ap.state, self.ap.airborne)

    on_armed = enter


class TakeoffTask(FlightTask):
    """AUTO.TAKEOFF: a vertical climb to ``z`` (NED), then Hold."""

    hold_on_disarm = True

    def __init__(self, ap):
        super().__init__(ap)
        self.z = 0.0                    # NED target of the current or last takeoff
        self.yaw: float | None = None   # heading to take off with (None: keep)
        self.phase = ""                 # "" | climb

    def set_target(self, alt_rel_m: float) -> None:
        """Take off to ``alt_rel_m`` above home (already higher in the air: complete where the vehicle is)."""
        ap = self.ap
        self.z = float(ap.home_ned[2] - alt_rel_m)
        if ap.airborne and float(ap.state.pos_ned[2]) < self.z:
            self.z = float(ap.state.pos_ned[2])

    def prepare(self) -> None:
        self.set_target(float(self.ap.params["MIS_TAKEOFF_ALT"]))
        self.yaw = None

    def enter(self) -> None:
        self.phase = ""
        if self.ap.armed:           # else the takeoff starts when the vehicle is armed
            self.on_armed()

    def on_armed(self) -> None:
        ap = self.ap
        st = ap.state
        if not ap.airborne:
            ap.setpoints.reset_reference()
        ap.setpoints.command(pos_xy=st.pos_ned[:2], pos_z=self.z, yaw=st.yaw if self.yaw is None else self.yaw)
        self.phase = "climb"
        ap.events.say(f"Takeoff to {ap.home_ned[2] - self.z:.1f} m")

    def update(self, dt: float) -> None:
        ap = self.ap
        if self.phase == "climb" and abs(ap.state.pos_ned[2] - self.z) < TAKEOFF_DONE_M:
            ap.events.say("Takeoff complete")
            ap.commander.switch(FlightMode.HOLD)
            ap.setpoints.command(pos_z=self.z)

    def leave(self) -> None:
        self.phase = ""

    @property
    def taking_off(self) -> bool:
        return self.phase == "climb"


class LandTask(FlightTask):
    """AUTO.LAND over ``xy`` (NED)."""

    hold_on_disarm = True

    def __init__(self, ap):
        super().__init__(ap)
        self.xy = np.zeros(2)
        self.phase = ""                 # "" | descend | landed

    def can_enter(self) -> str | None:
        return "Land: already landed" if not self.ap.airborne and not self.ap.armed else None

    def arm_refusal(self):
        return rejected("Arming denied: not in Land mode")

    def enter(self) -> None:
        ap = self.ap
        self.xy = ap.state.pos_ned[:2].copy()
        self.phase = "descend"
        self.update(0.0)
        if self.phase == "landed":
            ap.detector.landed_at = ap.t   # armed on the ground: disarm after COM_DISARM_LAND

    def on_armed(self) -> None:
        self.ap.setpoints.hold_here(self.ap.state, self.ap.airborne)

    def update(self, dt: float) -> None:
        if self.phase == "descend" and descend_or_landed(self.ap, self.xy):
            self.phase = "landed"

    def leave(self) -> None:
        self.phase = ""

    @property
    def landing(self) -> bool:
        return self.phase == "descend"


class RtlTask(FlightTask):
    """AUTO.RTL: climb, return, delay, land at home."""

    hold_on_disarm = True

    def __init__(self, ap):
        super().__init__(ap)
        self.z = 0.0                    # NED return altitude
        self.xy = np.zeros(2)           # where it lands
        self.phase = ""                 # "" | climb | return | delay | descend | landed
        self.delay_until = math.nan

    def can_enter(self) -> str | None:
        return None if self.ap.airborne else "Return: not flying"

    def arm_refusal(self):
        return rejected("Arming denied: not in Return mode")

    def enter(self) -> None:
        ap = self.ap
        st = ap.state
        if not ap.airborne:
            self.phase = "landed"
            ap.setpoints.ground_idle(st)
            return
        self.z = min(float(ap.home_ned[2] - float(ap.params["RTL_RETURN_ALT"])), float(st.pos_ned[2]))
        self.z = max(self.z, -ALT_CEILING_M)       # a home set high up: no higher than the envelope's ceiling
        self.phase = "climb"
        ap.setpoints.command(pos_xy=st.pos_ned[:2], pos_z=self.z)
        ap.setpoints.set_speed(float(ap.params["MPC_XY_CRUISE"]))
        ap.events.say(f"RTL: climb to {ap.home_ned[2] - self.z:.1f} m, return")

    def on_armed(self) -> None:
        self.ap.setpoints.hold_here(self.ap.state, self.ap.airborne)

    def update(self, dt: float) -> None:
        ap = self.ap
        st = ap.state
        ph = self.phase
        if ph == "climb":
            if st.pos_ned[2] - self.z < _RTL_CLIMB_DONE_M:
                self.phase = "return"
                ap.setpoints.command(pos_xy=ap.home_ned[:2], pos_z=self.z)
        elif ph == "return":
            if (np.linalg.norm(st.pos_ned[:2] - ap.home_ned[:2]) < _RTL_HOME_M
                    and np.linalg.norm(st.vel_ned[:2]) < _RTL_STILL):
                delay = float(ap.params["RTL_LAND_DELAY"])
                if delay != 0.0:
                    self.phase = "delay"
                    self.delay_until = st.t + (math.inf if delay < 0 else delay)
                else:
                    self._land()
        elif ph == "delay":
            if st.t >= self.delay_until:
                self._land()
        if self.phase == "descend" and descend_or_landed(ap, self.xy):
            self.phase = "landed"

    def _land(self) -> None:
        self.phase = "descend"
        self.xy = self.ap.home_ned[:2].copy()
        self.ap.events.say("RTL: landing")

    def leave(self) -> None:
        self.phase = ""

    @property
    def landing(self) -> bool:
        return self.phase == "descend"
