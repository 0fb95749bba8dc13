"""Orbit (PX4 POSCTL.ORBIT, ``FlightTaskOrbit``) and ``MAV_CMD_DO_ORBIT`` (docs/mavlink.md, "Orbit").

``MAV_CMD_DO_ORBIT``: param1 radius (m; its sign sets the direction: > 0 clockwise seen from above; clipped to
1 m … ``MC_ORBIT_RAD_MAX``; NaN keeps the current one), param2 tangential speed (m/s; NaN keeps it, 1 m/s at first;
refused unless |v| < ``MPC_XY_VEL_MAX`` and v² < ``MPC_ACC_HOR`` · r, as PX4's ``setVelocity``), param3 yaw behaviour
(``ORBIT_YAW_BEHAVIOUR``; NaN: ``MC_ORBIT_YAW_MOD``), param4 (orbits) ignored as by PX4, param5/6 the centre (NaN:
the current centre when orbiting, else the vehicle's position), param7 the altitude, **AMSL in every frame** (PX4:
``_global_local_alt0 - param7``, whatever the frame of a COMMAND_INT; MAVSDK's ``do_orbit`` sends an AMSL altitude
in a frame named relative), NaN keeps the height; at most the ceiling of :mod:`.envelope` (else DENIED).

The vehicle first flies straight to the nearest point of the circle at ``MPC_XY_CRUISE`` (PX4's circle approach),
then orbits: the tangential velocity plus a radial correction ``(r − |d|)`` per second, as PX4 does. Yaw: 0 front to
the centre, 1 the heading at the command, 2 uncontrolled (the yaw rate is held at zero), 3 front along the tangent,
4 yaw stick (MANUAL_CONTROL; without sticks the heading is held). ``ORBIT_EXECUTION_STATUS`` is sent at 2 Hz while
in Orbit (frame 0: AMSL, centre in degrees · 1e7, signed radius).
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from ...mavlink.px4_modes import FlightMode
from .envelope import altitude_refusal
from .events import Verdict
from .task import FlightTask

__all__ = ["OrbitTask", "RADIUS_MIN_M", "STATUS_PERIOD_S"]

M = mavlink
RADIUS_MIN_M = 1.0
STATUS_PERIOD_S = 0.5         # wall s: ORBIT_EXECUTION_STATUS at 2 Hz
APPROACH_DONE_M = 0.5         # m from the nearest circle point: on the circle


class OrbitTask(FlightTask):
    """The Orbit mode's state: centre, signed speed (> 0 clockwise), radius, height, yaw behaviour."""

    hold_on_disarm = True

    def __init__(self, ap):
        self.ap = ap
        self.center: np.ndarray | None = None
        self.radius = RADIUS_MIN_M
        self.v = 1.0
        self.z = 0.0
        self.yaw_mode = 0
        self.initial_heading = 0.0
        self.approach = True
        self._next_status = -math.inf

    # ---- the command ---------------------------------------------------------------------------------------------
    def command(self, radius: float, speed: float, yaw_mode: float, lat: float, lon: float,
                alt_amsl: float) -> Verdict:
        """MAV_CMD_DO_ORBIT (module docstring); switches to Orbit when accepted."""
        ap = self.ap
        if not (ap.armed and ap.airborne):
            return Verdict(M.MAV_RESULT_TEMPORARILY_REJECTED, "Orbit: not flying")
        p = ap.params
        orbiting = ap.mode == FlightMode.ORBIT and self.center is not None
        r = self.radius if orbiting else RADIUS_MIN_M
        v = abs(self.v) if orbiting else 1.0
        clockwise = self.v > 0 if orbiting else True
        if math.isfinite(radius):
            if radius == 0.0:
                return Verdict(M.MAV_RESULT_DENIED, "Orbit: radius 0")
            clockwise = radius > 0
            r = min(max(abs(radius), RADIUS_MIN_M), float(p["MC_ORBIT_RAD_MAX"]))
        if math.isfinite(speed):
            v = abs(speed)
        a = max(float(p["MPC_ACC_HOR"]), 0.1)
        if v * v >= a * r:
            v_max = math.sqrt(a * r)
            if math.isfinite(speed):
                return Verdict(M.MAV_RESULT_DENIED, f"Orbit: {v:.1f} m/s too fast for a {r:.1f} m radius "
                                                    f"(at most {v_max:.1f} m/s with MPC_ACC_HOR {a:.1f})")
            v = 0.99 * v_max           # PX4's setRadius: a small radius matters more than the speed
        if v >= float(p["MPC_XY_VEL_MAX"]):
            return Verdict(M.MAV_RESULT_DENIED, f"Orbit: {v:.1f} m/s above MPC_XY_VEL_MAX")
        ym = int(yaw_mode) if math.isfinite(yaw_mode) else int(p["MC_ORBIT_YAW_MOD"])
        if not 0 <= ym <= 4:
            return Verdict(M.MAV_RESULT_DENIED, f"Orbit: yaw behaviour {ym} unknown")
        st = ap.state
        if math.isfinite(lat) and math.isfinite(lon):
            if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
                return Verdict(M.MAV_RESULT_DENIED, "Orbit: centre out of range")
            center = ap.frame.to_ned(lat, lon, ap.frame.origin.alt_m)[:2]
        elif orbiting:
            center = self.center
        else:
            center = st.pos_ned[:2].copy()
        if math.isfinite(alt_amsl):
            z = float(-(alt_amsl - ap.frame.origin.alt_m))
            refusal = altitude_refusal("Orbit", alt_amsl, ap.frame.origin.alt_m)
            if refusal is not None:
                return Verdict(M.MAV_RESULT_DENIED, refusal)
            if z > ap.home_ned[2] - 1.0:
                return Verdict(M.MAV_RESULT_DENIED, f"Orbit: altitude {alt_amsl:.1f} m AMSL is less than 1 m "
                                                    "above home")
        else:
            z = self.z if orbiting else float(st.pos_ned[2])
        self.center, self.radius, self.v, self.z, self.yaw_mode = center, r, v if clockwise else -v, z, ym
        self.initial_heading = st.yaw
        self.approach = True
        if ap.mode != FlightMode.ORBIT:
            ap.commander.switch(FlightMode.ORBIT)
        ap.events.say(f"Orbit: radius {r:.1f} m, {v:.1f} m/s {'clockwise' if clockwise else 'counter-clockwise'}")
        return Verdict(M.MAV_RESULT_ACCEPTED)

    # ---- the mode ------------------------------------------------------------------------------------------------
    def can_enter(self) -> str | None:
        return None if self.ap.airborne else "Orbit: not flying"

    def enter(self) -> None:
        ap = self.ap
        if self.center is None or not ap.airborne:   # entered as a mode (PX4: centre one minimum radius south)
            st = ap.state
            self.radius, self.v, self.yaw_mode = RADIUS_MIN_M, 1.0, int(ap.params["MC_ORBIT_YAW_MOD"])
            self.center = st.pos_ned[:2] - np.array([RADIUS_MIN_M, 0.0])
            self.z = float(st.pos_ned[2])
            self.initial_heading = st.yaw
            self.approach = True
        self._next_status = -math.inf

    def leave(self) -> None:
        self.center = None
        self.ap.setpoints.set_speed(float(self.ap.params["MPC_XY_CRUISE"]))

    def update(self, dt: float) -> None:
        ap = self.ap
        if not (ap.armed and ap.airborne) or self.center is None:
            return
        st = ap.state
        rel = st.pos_ned[:2] - self.center
        d = float(np.linalg.norm(rel))
        u = rel / d if d > 1e-6 else np.array([1.0, 0.0])
        if self.approach:
            target = self.center + u * self.radius
            ap.setpoints.set_speed(float(ap.params["MPC_XY_CRUISE"]))
            ap.setpoints.command(pos_xy=target, pos_z=self.z, yaw=math.atan2(-u[1], -u[0]) if d > 1e-6 else st.yaw)
            if abs(d - self.radius) < APPROACH_DONE_M:
                self.approach = False
            return
        vel = np.array([-u[1], u[0]]) * self.v + (self.radius - d) * u
        ap.setpoints.set_speed(max(abs(self.v) * 1.5, 0.5))
        ap.setpoints.command(vel_xy=vel, pos_z=self.z)
        self._yaw(u)

    def _yaw(self, u: np.ndarray) -> None:
        ap = self.ap
        m = self.yaw_mode
        if m == 1:
            ap.setpoints.command(yaw=self.initial_heading)
        elif m == 2:
            ap.setpoints.command(yaw_rate=0.0)
        elif m == 3:
            s = 1.0 if self.v > 0 else -1.0
            ap.setpoints.command(yaw=math.atan2(s * u[0], -s * u[1]))
        elif m == 4:
            yaw = ap.manual.values()[3]
            ap.setpoints.command(yaw_rate=yaw * math.radians(float(ap.params["MPC_MAN_Y_MAX"])))
        else:
            ap.setpoints.command(yaw=math.atan2(-u[1], -u[0]))

    # ---- telemetry -----------------------------------------------------------------------------------------------
    def status(self, now: float, time_usec: int):
        """ORBIT_EXECUTION_STATUS when in Orbit and due (2 Hz wall), else None."""
        ap = self.ap
        if ap.mode != FlightMode.ORBIT or self.center is None or now < self._next_status:
            return None
        self._next_status = now + STATUS_PERIOD_S
        lat, lon, _ = ap.frame.to_geo((float(self.center[0]), float(self.center[1]), self.z))
        radius = math.copysign(self.radius, self.v)
        return M.MAVLink_orbit_execution_status_message(int(time_usec), float(radius), M.MAV_FRAME_GLOBAL,
                                                        int(round(lat * 1e7)), int(round(lon * 1e7)),
                                                        float(ap.frame.origin.alt_m - self.z))
