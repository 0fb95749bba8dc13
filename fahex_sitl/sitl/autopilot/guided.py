"""Guided commands outside any one mode: DO_REPOSITION, DO_CHANGE_SPEED (command and mission item) and home."""

from __future__ import annotations

import math

import numpy as np

from ...mavlink.px4_modes import FlightMode
from .envelope import altitude_refusal
from .geo import GeoPoint
from .events import OK, HomeChanged, Verdict, denied, rejected

__all__ = ["Home", "reposition", "change_speed"]


class Home:
    """Home: geodetic and in the local NED frame (starts at the frame's origin)."""

    def __init__(self, frame, events):
        self.frame = frame
        self._events = events
        o = frame.origin
        self.point = GeoPoint(o.lat_deg, o.lon_deg, o.alt_m)
        self.ned = np.zeros(3)

    def set(self, lat: float, lon: float, alt: float) -> Verdict:
        """DO_SET_HOME with a position (AMSL), within the altitude envelope (:mod:`.envelope`)."""
        try:
            point = GeoPoint(lat, lon, alt)
        except ValueError as err:
            return denied(f"Set home: {err}")
        refusal = altitude_refusal("Set home", alt, self.frame.origin.alt_m)
        if refusal is not None:
            return denied(refusal)
        self.point = point
        self.ned = self.frame.to_ned(lat, lon, alt)
        self._events.emit(HomeChanged())
        self._events.say(f"Home set to {lat:.7f}, {lon:.7f}, {alt:.1f} m")
        return OK

    def set_here(self, pos_ned) -> Verdict:
        """DO_SET_HOME p1 = 1: home at the current position."""
        lat, lon, alt = self.frame.to_geo(pos_ned)
        return self.set(lat, lon, alt)


def reposition(ap, lat: float, lon: float, alt_z: float | None, yaw: float | None, speed: float = -1.0) -> Verdict:
    """DO_REPOSITION: hold at a point (NaN lat/lon: here; ``alt_z`` NED z or None: the current target's height),
    refused outside the altitude envelope (:mod:`.envelope`) and on the ground."""
    if alt_z is not None:
        refusal = altitude_refusal("Reposition", ap.frame.origin.alt_m - alt_z, ap.frame.origin.alt_m)
        if refusal is not None:
            return denied(refusal)
    if not (ap.armed and ap.airborne):
        return rejected("Reposition: not flying")
    xy = ap.frame.to_ned(lat, lon, ap.home.alt_m)[:2] if math.isfinite(lat) and math.isfinite(lon) else None
    if ap.mode != FlightMode.HOLD:
        ap.commander.switch(FlightMode.HOLD)
    sp = ap.setpoints
    if speed > 0.0:
        sp.set_speed(speed)
    if xy is None and alt_z is None and yaw is None:
        sp.hold_here(ap.state, ap.airborne)
        return OK
    target = sp.position_target
    tgt_xy = xy if xy is not None else target[:2]
    tgt_z = alt_z if alt_z is not None else float(target[2])
    sp.command(pos_xy=tgt_xy, pos_z=min(tgt_z, 0.0), yaw=yaw)
    return OK


def change_speed(ap, kind: int, speed: float) -> Verdict:
    """DO_CHANGE_SPEED: 0/1 horizontal, 2 climb, 3 descent; −1 unchanged, −2 default."""
    sp = ap.setpoints
    if speed == -1.0:
        return OK
    if speed == -2.0:
        if kind in (0, 1):
            sp.set_speed(float(ap.params["MPC_XY_CRUISE"]))
        return OK
    if not (math.isfinite(speed) and speed > 0.0):
        return denied(f"Change speed: {speed} m/s invalid")
    if kind in (0, 1):
        sp.set_speed(speed)
    elif kind == 2:
        sp.climb_limit(up=speed)
    elif kind == 3:
        sp.climb_limit(down=speed)
    else:
        return denied(f"Change speed: type {kind} unknown")
    return OK
