"""The commander: flight modes, arming and disarming, pre-arm checks, auto-disarm and applying failsafe actions.

Arming
    Refused in Return and Land (TEMPORARILY_REJECTED), in Mission without a mission, in Offboard without setpoints,
    when pre-arm checks fail and when not on the ground (DENIED); ``force`` (21196 / 2989) skips every check.
    Arming in Takeoff or Mission starts the climb (QGC: "Takeoff" = NAV_TAKEOFF then arm; "Start Mission" = Mission
    mode then arm). Disarming in the air needs ``force`` (a kill: the motors stop). After a disarm in an auto mode
    the vehicle is in Hold (PX4 refuses to arm in Return/Land; Hold is the mode MAVSDK switches to before arming).
Auto-disarm
    ``COM_DISARM_LAND`` (2 s, simulated time) after landing; ``COM_DISARM_PRFLT`` (10 s, *wall* time: it waits for an
    operator, whatever the speed-up) after arming without taking off.
"""

from __future__ import annotations

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from ...mavlink.px4_modes import FlightMode
from .events import OK, ArmedChanged, ModeChanged, Verdict, denied
from .failsafe import FailsafeAction
from .land_detector import TAKEOFF_DETECT_M

__all__ = ["Commander", "FORCE_ARM_MAGIC", "FORCE_ARM_QGC"]

M = mavlink
FORCE_ARM_MAGIC = 21196   # MAV_CMD_COMPONENT_ARM_DISARM param2: force (arm or disarm, also in the air)
FORCE_ARM_QGC = 2989      # QGC "force arm"


class Commander:
    """Mode and arming state of the autopilot ``ap`` (its tasks, setpoints, detector and event log)."""

    def __init__(self, ap):
        self.ap = ap
        self.mode = FlightMode.HOLD
        self.failsafe = False        # a failsafe acted (cleared when the operator is back)
        self._arm_wall = 0.0

    # ---- modes ---------------------------------------------------------------------------------------------------
    def switch(self, mode: FlightMode, announce: bool = True) -> None:
        """Enter a mode (no checks: callers check)."""
        tasks = self.ap.tasks
        prev = self.mode
        if mode != prev:
            tasks[prev].leave()
        self.mode = mode
        if mode != prev:
            self.ap.events.emit(ModeChanged(mode))
            if announce:
                self.ap.events.say(f"Mode: {mode.value}")
        tasks[mode].enter()

    def set_mode(self, mode: FlightMode) -> Verdict:
        """DO_SET_MODE / SET_MODE: enter ``mode`` if allowed (DENIED with a reason otherwise)."""
        if mode == self.mode:
            return OK
        task = self.ap.tasks[mode]
        refused = task.can_enter()
        if refused:
            return denied(refused)
        task.prepare()
        self.switch(mode)
        return OK

    # ---- arming --------------------------------------------------------------------------------------------------
    @property
    def prearm_ok(self) -> bool:
        """Pre-arm check: the loop has not diverged and its state (position, velocity, attitude) is finite. Nothing
        else is checked here: the controllers are validated when they are loaded, before the vehicle starts."""
        loop = self.ap.loop
        return not loop.diverged and bool(np.all(np.isfinite(loop.y[:13])))

    def arm(self, force: bool = False) -> Verdict:
        """Arm (MAV_CMD_COMPONENT_ARM_DISARM p1 = 1). See the module docstring for the rules."""
        ap = self.ap
        if ap.armed:
            return OK
        task = ap.tasks[self.mode]
        if not force:
            refusal = task.arm_refusal()
            if refusal is not None and refusal.result == M.MAV_RESULT_TEMPORARILY_REJECTED:
                return refusal
            if not self.prearm_ok:
                return denied("PreArm: vehicle state not valid")
            if refusal is not None:
                return refusal
            if not ap.state.on_ground and ap.agl > TAKEOFF_DETECT_M:
                return denied("Arming denied: not on the ground")
        ap.setpoints.arm(True)
        self._arm_wall = ap.wall
        ap.detector.armed_now()
        ap.events.emit(ArmedChanged(True))
        ap.events.say("Armed" + (" (forced)" if force else ""))
        ap.setpoints.reset_reference()
        task.on_armed()
        return OK

    def disarm(self, force: bool = False, reason: str = "") -> Verdict:
        """Disarm (p1 = 0); in the air only with ``force`` (the motors stop)."""
        ap = self.ap
        if not ap.armed:
            return OK
        if ap.airborne and not force:
            return denied("Disarming denied: not landed")
        ap.setpoints.arm(False)
        ap.events.emit(ArmedChanged(False))
        ap.events.say("Disarmed" + (f": {reason}" if reason else (" (forced)" if force else "")))
        if ap.tasks[self.mode].hold_on_disarm:
            self.switch(FlightMode.HOLD)
        return OK

    def auto_disarm(self) -> None:
        """COM_DISARM_LAND after landing, COM_DISARM_PRFLT after arming without a takeoff."""
        ap = self.ap
        if not ap.armed:
            return
        det, p = ap.detector, ap.params
        t_land = float(p["COM_DISARM_LAND"])
        if not det.airborne and det.landed_at is not None and t_land >= 0.0 and ap.t - det.landed_at >= t_land:
            det.landed_at = None
            self.disarm(reason="landed")
            return
        t_pre = float(p["COM_DISARM_PRFLT"])
        if not det.took_off and t_pre > 0.0 and ap.wall - self._arm_wall >= t_pre:
            self.disarm(reason="no takeoff")

    # ---- failsafes -----------------------------------------------------------------------------------------------
    def apply(self, action: FailsafeAction | None) -> None:
        """Carry out what a failsafe check returned: say it, then switch mode or terminate the flight."""
        if action is None:
            return
        self.ap.events.say(action.text, action.severity)
        if action.latch:
            self.failsafe = True
        if action.terminate:
            self.disarm(force=True, reason=action.terminate)
        elif action.mode is not None and (self.mode != action.mode or action.reenter):
            self.switch(action.mode)
