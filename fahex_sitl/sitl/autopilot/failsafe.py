"""Failsafes: each check looks at the vehicle and returns a :class:`FailsafeAction` (or None); the commander applies
it (:meth:`~.commander.Commander.apply`).

GCS link loss (docs/mavlink.md)
    Off by default (``NAV_DLL_ACT`` 0). With 1/2/3, once a GCS heartbeat has been seen, losing them for
    ``COM_DL_LOSS_T`` s (wall) while flying switches to Hold/Return/Land, once per loss, with a STATUSTEXT.
Geofence (:mod:`fahex_sitl.sitl.autopilot.geofence`)
    The accepted FENCE plan plus ``GF_MAX_HOR_DIST``/``GF_MAX_VER_DIST`` (from home; 0 off) are checked at every
    update (not predictive: the position, not the braking point). ``breach`` is the reason while breached (SYS_STATUS
    clears the GEOFENCE health bit). Armed and airborne, a new breach says "Geofence breach: <reason>" once and takes
    the ``GF_ACTION`` (0 none: silent, 1 warning only, 2 Hold (default, as PX4), 3 Return, 4 Terminate: motors off,
    5 Land); it re-arms once the vehicle is back inside.
Battery
    PX4-style: a warning at BAT_LOW_THR; at BAT_CRIT_THR the action of COM_LOW_BAT_ACT (1 Return, 2 Land, 3 Return
    then Land at BAT_EMERGEN_THR); each level announced once.
Rotor failure
    Five rotors cannot make every wrench (full actuation is lost, yaw goes first): below half thrust, land now.
GPS loss
    No position to hold: in the air, land (PX4 falls back to a descent too).
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from ...mavlink.px4_modes import FlightMode
from .geofence import Geofence

__all__ = ["FailsafeAction", "LinkLossMonitor", "GeofenceMonitor", "BatteryMonitor", "rotor_failure", "gps_loss"]

M = mavlink
_ROTOR_LAND_BELOW = 0.5   # thrust multiplier of a failed rotor under which the vehicle lands


@dataclass(frozen=True)
class FailsafeAction:
    """What a failsafe wants: a STATUSTEXT, then a mode (or a flight termination).

    ``latch`` raises the autopilot's failsafe flag; ``reenter`` enters ``mode`` even when already in it (Hold brakes
    again at the current braking point).
    """

    text: str
    severity: int = M.MAV_SEVERITY_CRITICAL
    mode: FlightMode | None = None
    latch: bool = True
    reenter: bool = False
    terminate: str = ""          # disarm in the air with this reason (motors off)


class LinkLossMonitor:
    """GCS heartbeats (wall time) and NAV_DLL_ACT."""

    _TARGETS = {1: FlightMode.HOLD, 2: FlightMode.RTL, 3: FlightMode.LAND}

    def __init__(self):
        self.seen: float | None = None
        self.lost = False

    def heartbeat(self, wall: float) -> bool:
        """A GCS heartbeat arrived; True if it ends a loss."""
        self.seen = wall
        if self.lost:
            self.lost = False
            return True
        return False

    def check(self, params, wall: float, flying: bool) -> FailsafeAction | None:
        act = int(params["NAV_DLL_ACT"])
        if act == 0 or self.seen is None or self.lost:
            return None
        if wall - self.seen <= float(params["COM_DL_LOSS_T"]) or not flying:
            return None
        self.lost = True
        target = self._TARGETS.get(act, FlightMode.HOLD)
        return FailsafeAction(f"Failsafe: GCS connection lost, {target.value}", mode=target)


class GeofenceMonitor:
    """The fence and GF_ACTION."""

    _TARGETS = {2: FlightMode.HOLD, 3: FlightMode.RTL, 5: FlightMode.LAND}

    def __init__(self, frame):
        self.frame = frame
        self.fence = Geofence(frame)
        self.breach: str | None = None
        self._acted = False

    def set_plan(self, plan) -> list[str]:
        """A FENCE plan was accepted (or cleared); returns the problems found building it (skipped items)."""
        self.fence = Geofence.from_plan(plan, self.frame)
        self._acted = False
        return self.fence.problems

    def check(self, params, pos_ned, home_ned, flying: bool) -> FailsafeAction | None:
        self.breach = reason = self.fence.breached_ned(
            pos_ned, home_ned, max_hor_m=float(params["GF_MAX_HOR_DIST"]), max_ver_m=float(params["GF_MAX_VER_DIST"]))
        if reason is None:
            self._acted = False
            return None
        if self._acted or not flying:
            return None
        self._acted = True
        act = int(params["GF_ACTION"])
        if act == 0:
            return None
        if act == 4:
            return FailsafeAction(f"Geofence breach: {reason}, Terminate", M.MAV_SEVERITY_EMERGENCY,
                                  terminate="flight termination (geofence)")
        target = self._TARGETS.get(act)
        what = f", {target.value}" if target is not None else ""
        return FailsafeAction(f"Geofence breach: {reason}{what}", mode=target, latch=target is not None,
                              reenter=target == FlightMode.HOLD)


class BatteryMonitor:
    """BAT_*_THR levels and COM_LOW_BAT_ACT."""

    _LEVELS = ((1, "BAT_LOW_THR"), (2, "BAT_CRIT_THR"), (3, "BAT_EMERGEN_THR"))
    _LABELS = {1: "low", 2: "critical", 3: "emergency"}

    def __init__(self):
        self.level = 0

    def check(self, params, battery, flying: bool, mode: FlightMode) -> FailsafeAction | None:
        cap = float(params["SIM_BATT_CAP_AH"]) * 1000.0
        if cap != battery.capacity_mah:
            battery.capacity_mah = cap
        soc = battery.remaining
        level = 0
        for lvl, name in self._LEVELS:
            if soc <= float(params[name]):
                level = lvl
        if level <= self.level:
            if soc > float(params["BAT_LOW_THR"]):
                self.level = 0  # recharged (reset or a new pack)
            return None
        self.level = level
        act = int(params["COM_LOW_BAT_ACT"])
        target = None
        if flying and level >= 2:
            if act == 1 or (act == 3 and level == 2):
                target = FlightMode.RTL
            elif act == 2 or (act == 3 and level == 3):
                target = FlightMode.LAND
        what = f", {target.value}" if target is not None else ""
        return FailsafeAction(f"Battery {self._LABELS[level]}: {soc:.0%} remaining{what}",
                              M.MAV_SEVERITY_WARNING if level == 1 else M.MAV_SEVERITY_CRITICAL,
                              mode=target, latch=target is not None and mode != target)


def rotor_failure(failed: list[int], mul: float, flying: bool, mode: FlightMode) -> FailsafeAction | None:
    """Rotors ``failed`` (1-based) now make ``mul`` of their thrust."""
    if failed and mul < _ROTOR_LAND_BELOW and flying and mode != FlightMode.LAND:
        return FailsafeAction(f"Failsafe: rotor {failed} failure, landing", mode=FlightMode.LAND)
    return None


def gps_loss(flying: bool, mode: FlightMode) -> FailsafeAction | None:
    """The GPS failed."""
    if flying and mode != FlightMode.LAND:
        return FailsafeAction("Failsafe: no position, landing", mode=FlightMode.LAND)
    return None
