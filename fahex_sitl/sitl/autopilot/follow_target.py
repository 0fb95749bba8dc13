"""Follow target (PX4 AUTO.FOLLOW_TARGET, ``FlightTaskAutoFollowTarget``) fed by ``FOLLOW_TARGET`` messages
(docs/mavlink.md, "Follow target").

Parameters (PX4 names and defaults): ``FLW_TGT_DST`` (8 m) horizontal distance to the target, ``FLW_TGT_HT`` (8 m)
height, ``FLW_TGT_FA`` (180°) the angle around the target from which it is followed — 0 in front of the target's
course, clockwise: 90 its right, ±180 behind —, ``FLW_TGT_ALT_M`` (0: the height is above home (2D tracking);
1 above the terrain, which is the flat ground at home's altitude here, so as 0; 2 above the target's altitude (3D)),
``FLW_TGT_MAX_VEL`` (5 m/s) the most the vehicle's speed may exceed the target's, ``FLW_TGT_RS`` (0.1)
responsiveness: each FOLLOW_TARGET moves the filtered target position by (1 − RS) of its error, so 0 follows the raw
position and values near 1 smooth a noisy one.

The target's course is the direction of its velocity (the message's ``vel``, or the filtered position's motion when
the velocity is NaN) while it moves faster than 0.5 m/s, else the last one (north at first). The vehicle flies to the
follow point with the target's velocity as feed-forward and faces the target. Without a FOLLOW_TARGET for
``TARGET_TIMEOUT_S`` (wall clock) it holds where it is, and resumes when they return.
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from ...mavlink.px4_modes import FlightMode
from .envelope import ALT_CEILING_M, clamp_z
from .task import FlightTask

__all__ = ["FollowTask", "TARGET_TIMEOUT_S", "COURSE_MIN_SPEED"]

M = mavlink
TARGET_TIMEOUT_S = 2.5     # wall s without FOLLOW_TARGET: the target is lost
COURSE_MIN_SPEED = 0.5     # m/s: slower than this the course is kept
POS_GAIN = 1.0             # 1/s: velocity per metre of position error toward the follow point


class FollowTask(FlightTask):
    """The Follow target mode: the filtered target and the follow point."""

    hold_on_disarm = True

    def __init__(self, ap):
        self.ap = ap
        self.pos: np.ndarray | None = None     # filtered target NED
        self.vel = np.zeros(3)
        self.course = 0.0
        self.last_wall = -math.inf
        self._last_t = None
        self._lost_said = False

    def target(self, wall: float, lat: float, lon: float, alt: float, vel) -> bool:
        """One FOLLOW_TARGET (degrees, AMSL m, NED m/s). Returns False (dropped) when the position is invalid or
        above the ceiling of :mod:`.envelope`."""
        if not (math.isfinite(lat) and math.isfinite(lon) and -90 <= lat <= 90 and -180 <= lon <= 180):
            return False
        frame = self.ap.frame
        alt = float(alt) if math.isfinite(alt) else frame.origin.alt_m
        if alt - frame.origin.alt_m > ALT_CEILING_M:      # above the envelope's ceiling: dropped
            return False
        meas = frame.to_ned(lat, lon, alt)
        v = np.asarray(vel, dtype=float)
        rs = min(max(float(self.ap.params["FLW_TGT_RS"]), 0.0), 0.99)
        stale = self.pos is None or wall - self.last_wall > TARGET_TIMEOUT_S
        if stale:
            self.pos = meas.copy()
            prev = None
        else:
            prev = self.pos.copy()
            self.pos = self.pos + (1.0 - rs) * (meas - self.pos)
        t = self.ap.t
        if v.shape == (3,) and np.all(np.isfinite(v)):
            self.vel = v
        elif prev is not None and self._last_t is not None and t > self._last_t:
            self.vel = (self.pos - prev) / (t - self._last_t)
        else:
            self.vel = np.zeros(3)
        self._last_t = t
        if math.hypot(self.vel[0], self.vel[1]) > COURSE_MIN_SPEED:
            self.course = math.atan2(self.vel[1], self.vel[0])
        self.last_wall = wall
        if self._lost_said and self.ap.mode == FlightMode.FOLLOW_TARGET:
            self.ap.events.say("Follow target: target regained")
        self._lost_said = False
        return True

    def follow_point(self) -> np.ndarray:
        """NED point the vehicle flies to (from the filtered target and the FLW_TGT_* parameters), its height inside
        the envelope of :mod:`.envelope`."""
        p = self.ap.params
        ang = self.course + math.radians(float(p["FLW_TGT_FA"]))
        dst = max(float(p["FLW_TGT_DST"]), 0.0)
        ht = float(p["FLW_TGT_HT"])
        z = (self.pos[2] - ht) if int(p["FLW_TGT_ALT_M"]) == 2 else (self.ap.home_ned[2] - ht)
        return np.array([self.pos[0] + dst * math.cos(ang), self.pos[1] + dst * math.sin(ang), clamp_z(z)])

    def can_enter(self) -> str | None:
        return None if self.ap.airborne else "Follow target: not flying"

    def enter(self) -> None:
        self.ap.setpoints.hold_here(self.ap.state, self.ap.airborne)
        self._lost_said = False

    def leave(self) -> None:
        self.ap.setpoints.set_speed(float(self.ap.params["MPC_XY_CRUISE"]))

    def update(self, dt: float) -> None:
        ap = self.ap
        if not (ap.armed and ap.airborne):
            return
        if self.pos is None or ap.wall - self.last_wall > TARGET_TIMEOUT_S:
            if not self._lost_said:
                self._lost_said = True
                ap.events.say("Follow target: no target, holding", M.MAV_SEVERITY_WARNING)
                ap.setpoints.hold_here(ap.state, ap.airborne)
            return
        st = ap.state
        sp = self.follow_point()
        err = sp[:2] - st.pos_ned[:2]
        tv = self.vel[:2]
        cmd_v = tv + POS_GAIN * err
        vmax = min(float(np.linalg.norm(tv)) + float(ap.params["FLW_TGT_MAX_VEL"]),
                   float(ap.params["MPC_XY_VEL_MAX"]))
        n = float(np.linalg.norm(cmd_v))
        if n > vmax:
            cmd_v *= vmax / n
        ap.setpoints.set_speed(max(vmax, 0.5))
        to_target = self.pos[:2] - st.pos_ned[:2]
        yaw = math.atan2(to_target[1], to_target[0]) if np.linalg.norm(to_target) > 0.5 else None
        ap.setpoints.command(vel_xy=cmd_v, pos_z=float(min(sp[2], ap.home_ned[2] - 1.0)), yaw=yaw)
