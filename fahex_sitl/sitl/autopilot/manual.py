"""Manual control from ``MANUAL_CONTROL`` (a MAVLink joystick: QGC's virtual joystick, MAVSDK ManualControl), as PX4
flies it (docs/mavlink.md, "Manual control").

Sticks (PX4 ``mavlink_receiver``): pitch = x / 1000 (forward +), roll = y / 1000 (right +), throttle =
z / 1000 · 2 − 1 (z 0…1000, 500 = centre), yaw = r / 1000 (right +); each clipped to ±1, ``INT16_MAX`` (an axis the
sender does not use) reads as centred. Used only when ``COM_RC_IN_MODE`` accepts a joystick (1, 2, 3).

Modes (PX4 ``FlightTaskManualPosition`` / ``FlightTaskManualAltitude`` / Stabilized):

- **Position** (POSCTL): roll/pitch sticks → horizontal velocity in the heading frame, up to ``MPC_VEL_MANUAL``;
  throttle → climb/descent rate up to ``MPC_Z_VEL_MAX_UP`` / ``MPC_Z_VEL_MAX_DN``; yaw → yaw rate up to
  ``MPC_MAN_Y_MAX``. Centred sticks hold position, altitude and heading. Deadzone ``MPC_HOLD_DZ`` and expo
  ``MPC_XY_MAN_EXPO`` / ``MPC_Z_MAN_EXPO`` / ``MPC_YAW_EXPO`` (PX4's ``expo_deadzone``).
- **Altitude** (ALTCTL): roll/pitch sticks → tilt up to ``MPC_MAN_TILT_MAX``, no lateral force (the vehicle
  accelerates as a classic multicopter does); height and heading as in Position.
- **Stabilized**: tilt as Altitude; throttle → collective thrust rescaled about the hover thrust (PX4
  ``MPC_THR_CURVE`` 0: stick low ``MPC_MANTHR_MIN``, centre ``MPC_THR_HOVER``, full ``MPC_THR_MAX``).

On the ground in Position/Altitude the vehicle sits at idle until the throttle asks for a climb.

RC loss: once MANUAL_CONTROL has been seen, none for ``COM_RC_LOSS_T`` s (wall clock) while armed and flying takes
``NAV_RCL_ACT`` (0 none, 1 Hold, 2 Return, 3 Land, 5 Terminate, 6 Disarm), except in the modes of
``COM_RCL_EXCEPT`` (bit 0 Mission, 1 Hold, 2 Offboard). Stick gestures (``MAN_ARM_GESTURE`` 1): throttle low and yaw
right for ``COM_RC_ARM_HYST`` ms arms (in a manual mode), throttle low and yaw left disarms (landed).
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink

from ...mavlink.px4_modes import MANUAL_MODES, FlightMode
from .failsafe import FailsafeAction
from .offboard import hover_thrust, max_thrust
from .task import FlightTask

__all__ = ["Sticks", "ManualTask", "expo_deadzone"]

M = mavlink
INT16_MAX = 32767
_RCL_TARGETS = {1: FlightMode.HOLD, 2: FlightMode.RTL, 3: FlightMode.LAND}
_RCL_EXCEPT_BITS = {FlightMode.MISSION: 1, FlightMode.HOLD: 2, FlightMode.OFFBOARD: 4}


def expo_deadzone(v: float, expo: float, dz: float) -> float:
    """PX4 ``math::expo_deadzone``: the deadzone removed (and the rest rescaled to ±1), then the cubic expo."""
    v = min(max(v, -1.0), 1.0)
    dz = min(max(dz, 0.0), 0.99)
    x = 0.0 if abs(v) <= dz else (v - math.copysign(dz, v)) / (1.0 - dz)
    e = min(max(expo, 0.0), 1.0)
    return (1.0 - e) * x + e * x * x * x


def _axis(raw: int, scale: float = 1000.0) -> float:
    if raw == INT16_MAX:
        return 0.0
    return min(max(raw / scale, -1.0), 1.0)


class Sticks:
    """The latest MANUAL_CONTROL, RC-loss detection and the arm/disarm gestures."""

    def __init__(self, ap):
        self.ap = ap
        self.pitch = self.roll = self.yaw = 0.0
        self.throttle = -1.0            # PX4 range −1..1 (low)
        self.last_wall = -math.inf
        self.seen = False
        self.lost = False
        self._gesture: str | None = None
        self._gesture_since = 0.0
        self._gesture_done = False

    def fresh(self) -> bool:
        return self.seen and self.ap.wall - self.last_wall <= float(self.ap.params["COM_RC_LOSS_T"])

    def input(self, wall: float, x: int, y: int, z: int, r: int) -> None:
        """One MANUAL_CONTROL (raw fields)."""
        self.pitch, self.roll, self.yaw = _axis(x), _axis(y), _axis(r)
        self.throttle = 0.0 if z == INT16_MAX else min(max(z / 1000.0 * 2.0 - 1.0, -1.0), 1.0)
        self.last_wall = wall
        self.seen = True
        if self.lost:
            self.lost = False
            self.ap.failsafe = False
            self.ap.events.say("Manual control regained")
        self._gestures(wall)

    def centred(self) -> bool:
        return not self.fresh()

    def values(self) -> tuple[float, float, float, float]:
        """(pitch, roll, throttle, yaw) in −1..1, centred (throttle 0) when stale."""
        if not self.fresh():
            return 0.0, 0.0, 0.0, 0.0
        return self.pitch, self.roll, self.throttle, self.yaw

    def _gestures(self, wall: float) -> None:
        ap = self.ap
        if int(ap.params["MAN_ARM_GESTURE"]) != 1:
            return
        g = None
        if self.throttle < -0.8 and self.yaw > 0.9:
            g = "arm"
        elif self.throttle < -0.8 and self.yaw < -0.9:
            g = "disarm"
        if g != self._gesture:
            self._gesture, self._gesture_since, self._gesture_done = g, wall, False
            return
        if g is None or self._gesture_done:
            return
        if (wall - self._gesture_since) * 1000.0 < float(ap.params["COM_RC_ARM_HYST"]):
            return
        self._gesture_done = True
        if g == "arm" and not ap.armed:
            if ap.mode not in MANUAL_MODES:
                ap.events.say("Not arming: switch to a manual mode first", M.MAV_SEVERITY_CRITICAL)
                return
            v = ap.arm()
        elif g == "disarm" and ap.armed:
            v = ap.disarm()
        else:
            return
        if not v.ok:
            ap.events.say(v.text, M.MAV_SEVERITY_CRITICAL)

    def check_loss(self) -> FailsafeAction | None:
        """RC-loss failsafe (at every autopilot update): the action NAV_RCL_ACT asks for, once per loss."""
        ap = self.ap
        if not self.seen or self.lost or self.fresh():
            return None
        self.lost = True
        warn = FailsafeAction("Manual control lost", M.MAV_SEVERITY_WARNING, latch=False)
        if not (ap.armed and ap.airborne):
            return warn
        act = int(ap.params["NAV_RCL_ACT"])
        if int(ap.params["COM_RCL_EXCEPT"]) & _RCL_EXCEPT_BITS.get(ap.mode, 0) or act == 0:
            return warn
        if act in (5, 6):
            what = "Terminate" if act == 5 else "Disarm"
            return FailsafeAction(f"Failsafe: manual control lost, {what}", M.MAV_SEVERITY_EMERGENCY,
                                  terminate="manual control lost")
        target = _RCL_TARGETS.get(act, FlightMode.HOLD)
        return FailsafeAction(f"Failsafe: manual control lost, {target.value}", mode=target,
                              reenter=target == FlightMode.HOLD)


class ManualTask(FlightTask):
    """Position, Altitude or Stabilized flown from the sticks (module docstring)."""

    def __init__(self, ap, mode: FlightMode, sticks: Sticks):
        self.ap = ap
        self.mode = mode
        self.sticks = sticks
        self._xy_moving = False
        self._z_moving = False
        self._yaw_moving = False
        self._on_ground_idle = True

    def can_enter(self) -> str | None:
        mode_in = int(self.ap.params["COM_RC_IN_MODE"])
        if mode_in not in (1, 2, 3):
            return f"{self.mode.value}: joystick input disabled (COM_RC_IN_MODE {mode_in})"
        if not self.sticks.fresh():
            return f"{self.mode.value}: no manual control input"
        return None

    def enter(self) -> None:
        self._xy_moving = self._z_moving = self._yaw_moving = False
        self._on_ground_idle = not self.ap.airborne
        self.ap.setpoints.hold_here(self.ap.state, self.ap.airborne)

    def leave(self) -> None:
        self.ap.setpoints.release()
        self.ap.setpoints.restore_speed()   # Position mode's MPC_VEL_MANUAL ends with it

    def update(self, dt: float) -> None:
        ap = self.ap
        if not ap.armed:
            return
        p = ap.params
        pitch, roll, thr, yaw = self.sticks.values()
        if self.mode == FlightMode.STABILIZED:
            self._tilt(pitch, roll)
            self._thrust(thr)
        else:
            if not self._vertical(expo_deadzone(thr, float(p["MPC_Z_MAN_EXPO"]), float(p["MPC_HOLD_DZ"]))):
                return
            if self.mode == FlightMode.POSITION:
                self._horizontal(pitch, roll)
            else:
                self._tilt(pitch, roll)
        self._yaw(expo_deadzone(yaw, float(p["MPC_YAW_EXPO"]), float(p["MPC_HOLD_DZ"])))

    def _vertical(self, t: float) -> bool:
        """Throttle → climb rate, centred → hold the height. False while sitting on the ground."""
        ap = self.ap
        st = ap.state
        if not ap.airborne and t <= 0.0:
            ap.setpoints.ground_idle(ap.state)
            ap.setpoints.release()
            self._on_ground_idle = True
            return False
        if self._on_ground_idle:
            ap.setpoints.reset_reference()
            self._on_ground_idle = False
        if t != 0.0:
            lim = float(ap.params["MPC_Z_VEL_MAX_UP"] if t > 0 else ap.params["MPC_Z_VEL_MAX_DN"])
            ap.setpoints.command(vel_z=-t * lim)
            self._z_moving = True
        elif self._z_moving:
            ap.setpoints.command(pos_z=float(st.pos_ned[2] + st.vel_ned[2] * abs(st.vel_ned[2]) / 2.0))
            self._z_moving = False
        return True

    def _horizontal(self, pitch: float, roll: float) -> None:
        ap = self.ap
        p = ap.params
        e, dz = float(p["MPC_XY_MAN_EXPO"]), float(p["MPC_HOLD_DZ"])
        sx, sy = expo_deadzone(pitch, e, dz), expo_deadzone(roll, e, dz)
        n = math.hypot(sx, sy)
        if n > 1.0:
            sx, sy = sx / n, sy / n
        ap.setpoints.release()
        if n > 0.0:
            vmax = min(float(p["MPC_VEL_MANUAL"]), float(p["MPC_XY_VEL_MAX"]))
            cy, sn = math.cos(ap.state.yaw), math.sin(ap.state.yaw)
            ap.setpoints.speed_limit(vmax)
            ap.setpoints.command(vel_xy=(vmax * (cy * sx - sn * sy), vmax * (sn * sx + cy * sy)))
            self._xy_moving = True
        elif self._xy_moving:
            ap.setpoints.command(pos_xy=ap.setpoints.braking_point(ap.state))
            self._xy_moving = False

    def _tilt(self, pitch: float, roll: float) -> None:
        """Sticks → roll/pitch (stick forward: nose down), no lateral force (direct body x/y)."""
        ap = self.ap
        tmax = math.radians(min(float(ap.params["MPC_MAN_TILT_MAX"]), float(ap.params["MPC_TILTMAX_AIR"])))
        ap.setpoints.attitude(roll * tmax, -pitch * tmax)
        ap.setpoints.direct_lateral_off()

    def _thrust(self, thr: float) -> None:
        """Stabilized: throttle (−1..1) → collective thrust about the hover thrust (MPC_THR_CURVE 0)."""
        ap = self.ap
        p = ap.params
        s = (thr + 1.0) / 2.0
        lo, hi = float(p["MPC_MANTHR_MIN"]), float(p["MPC_THR_MAX"])
        hover = hover_thrust(ap.loop)
        t = lo + (hover - lo) * 2.0 * s if s < 0.5 else hover + (hi - hover) * 2.0 * (s - 0.5)
        ap.setpoints.direct_force(fz=-t * max_thrust(ap.loop))

    def _yaw(self, y: float) -> None:
        ap = self.ap
        if y != 0.0:
            ap.setpoints.command(yaw_rate=y * math.radians(float(ap.params["MPC_MAN_Y_MAX"])))
            self._yaw_moving = True
        elif self._yaw_moving or not ap.setpoints.yaw_mode_heading:
            ap.setpoints.command(yaw=ap.state.yaw)
            self._yaw_moving = False
