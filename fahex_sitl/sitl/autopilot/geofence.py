"""Geofence geometry: the FENCE plan (``MAV_MISSION_TYPE_FENCE``) as polygons and circles in the
local NED frame, and the breach test. Pure: no MAVLink framing, no clock, no vehicle.

Plan items (MAVLink ``NAV_FENCE_*``, x/y = lat/lon·1e7 in a global frame)
    ``NAV_FENCE_POLYGON_VERTEX_INCLUSION`` (5001) / ``_EXCLUSION`` (5002): one vertex each; ``param1`` = the number
    of vertices of its polygon, which is made of that many *consecutive* items of the same command (QGC/PX4 layout;
    two polygons of the same kind simply follow each other). A group whose vertex counts disagree or that is cut
    short is skipped and reported in :attr:`Geofence.problems`.
    ``NAV_FENCE_CIRCLE_INCLUSION`` (5003) / ``_EXCLUSION`` (5004): centre x/y, ``param1`` = radius (m); a radius
    of 0 (MAVSDK sends it) or NaN contains no point, a negative one counts by its size (PX4's ``d² < r²``).
    ``NAV_FENCE_RETURN_POINT`` (5000) is stored but unused (Return goes home).
Breach rule (PX4 ``Geofence::isInsidePolygonOrCircle``)
    Breached when outside **every** inclusion zone (if there is at least one), or inside **any** exclusion zone.
    Boundaries count as inside their zone. Reasons are short (they go into a 50-character STATUSTEXT). Optional limits relative to home: ``max_hor_m`` (``GF_MAX_HOR_DIST``,
    horizontal distance) and ``max_ver_m`` (``GF_MAX_VER_DIST``, height above home); 0 disables each.
Geometry
    Vertices and centres are converted once to the flat-earth NED plane of :class:`~fahex_sitl.sitl.autopilot.geo.LocalFrame`
    (error ~1 cm at 500 m); points are tested with an even-odd ray cast, circles by distance. Altitudes of fence
    items are ignored (2-D fences, as PX4's).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterable, Sequence

import numpy as np

from ...mission.fence_rules import vertex_count
from .geo import LocalFrame

__all__ = ["Geofence", "Polygon", "Circle", "point_in_polygon", "FENCE_VERTEX_INCL", "FENCE_VERTEX_EXCL",
           "FENCE_CIRCLE_INCL", "FENCE_CIRCLE_EXCL", "FENCE_RETURN_POINT"]

FENCE_RETURN_POINT = 5000
FENCE_VERTEX_INCL = 5001
FENCE_VERTEX_EXCL = 5002
FENCE_CIRCLE_INCL = 5003
FENCE_CIRCLE_EXCL = 5004


def point_in_polygon(n: float, e: float, verts: np.ndarray) -> bool:
    """Even-odd rule; points on an edge count as inside. ``verts``: (k, 2) north/east, k ≥ 3, not closed."""
    k = len(verts)
    inside = False
    j = k - 1
    for i in range(k):
        ni, ei = verts[i]
        nj, ej = verts[j]
        # on the segment (within 1 mm): inside
        dn, de = nj - ni, ej - ei
        seg2 = dn * dn + de * de
        if seg2 > 0.0:
            t = min(1.0, max(0.0, ((n - ni) * dn + (e - ei) * de) / seg2))
            if math.hypot(n - (ni + t * dn), e - (ei + t * de)) < 1e-3:
                return True
        if (ei > e) != (ej > e):
            n_cross = ni + (e - ei) * (nj - ni) / (ej - ei)
            if n < n_cross:
                inside = not inside
        j = i
    return inside


@dataclass(frozen=True)
class Polygon:
    verts: np.ndarray          # (k, 2) north, east (m)
    inclusion: bool

    def contains(self, n: float, e: float) -> bool:
        return point_in_polygon(n, e, self.verts)


@dataclass(frozen=True)
class Circle:
    center: tuple[float, float]   # north, east (m)
    radius: float                 # m
    inclusion: bool

    def contains(self, n: float, e: float) -> bool:
        """Inside or on the circle; PX4 (``Geofence::insideCircle``, ``d² < r²``) reads the radius by its size, so
        a radius of 0 (or NaN) contains no point."""
        r = abs(self.radius)
        return r > 0.0 and math.hypot(n - self.center[0], e - self.center[1]) <= r


@dataclass
class Geofence:
    """Inclusion/exclusion zones in the NED plane of ``frame`` (module docstring)."""

    frame: LocalFrame
    polygons: list[Polygon] = field(default_factory=list)
    circles: list[Circle] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)

    @classmethod
    def from_plan(cls, plan: Iterable, frame: LocalFrame) -> "Geofence":
        """Build from FENCE plan items (anything with ``command``, ``param1``, ``x``, ``y``, ``seq``)."""
        fence = cls(frame)
        items: Sequence = list(plan)
        i = 0
        while i < len(items):
            it = items[i]
            cmd = int(it.command)
            if cmd in (FENCE_VERTEX_INCL, FENCE_VERTEX_EXCL):
                n = vertex_count(it.param1)
                group = items[i:i + n] if n >= 3 else []
                if (len(group) == n and n >= 3
                        and all(int(g.command) == cmd and vertex_count(g.param1) == n for g in group)):
                    verts = np.array([fence._ne(g) for g in group])
                    fence.polygons.append(Polygon(verts, cmd == FENCE_VERTEX_INCL))
                    i += n
                    continue
                fence.problems.append(f"item {it.seq}: polygon of {it.param1:g} vertices is incomplete, skipped")
                # skip the rest of this malformed run
                j = i + 1
                while j < len(items) and int(items[j].command) == cmd and items[j].param1 == it.param1:
                    j += 1
                i = j
                continue
            if cmd in (FENCE_CIRCLE_INCL, FENCE_CIRCLE_EXCL):
                r = float(it.param1)       # stored whatever its radius, as PX4 does (Circle.contains)
                fence.circles.append(Circle(fence._ne(it), r, cmd == FENCE_CIRCLE_INCL))
            i += 1
        return fence

    def _ne(self, item) -> tuple[float, float]:
        ned = self.frame.to_ned(item.x * 1e-7, item.y * 1e-7, self.frame.origin.alt_m)
        return float(ned[0]), float(ned[1])

    @property
    def zones(self) -> list:
        return [*self.polygons, *self.circles]

    @property
    def empty(self) -> bool:
        return not self.polygons and not self.circles

    def breached_ned(self, ned, home_ned=None, *, max_hor_m: float = 0.0, max_ver_m: float = 0.0) -> str | None:
        """Reason of the breach at NED position ``ned`` (m), or None. ``home_ned`` is the reference of the limits
        (default: the frame origin)."""
        if max_hor_m <= 0.0 and max_ver_m <= 0.0 and not self.polygons and not self.circles:
            return None   # nothing to check (the common case, at every autopilot update)
        n, e = float(ned[0]), float(ned[1])
        home = np.zeros(3) if home_ned is None else np.asarray(home_ned, dtype=float)
        incl = [z for z in self.zones if z.inclusion]
        if incl and not any(z.contains(n, e) for z in incl):
            return "outside the fence"
        for z in self.zones:
            if not z.inclusion and z.contains(n, e):
                return "in an exclusion zone"
        if max_hor_m > 0.0:
            d = math.hypot(n - home[0], e - home[1])
            if d > max_hor_m:
                return f"dist {d:.0f} m > {max_hor_m:g} m"
        if max_ver_m > 0.0 and len(ned) > 2:
            h = float(home[2]) - float(ned[2])
            if h > max_ver_m:
                return f"height {h:.0f} m > {max_ver_m:g} m"
        return None

    def breached(self, lat: float, lon: float, alt_m: float | None = None, **limits) -> str | None:
        """As :meth:`breached_ned` at a geodetic point (``alt_m`` AMSL: only for ``max_ver_m``)."""
        ned = self.frame.to_ned(lat, lon, self.frame.origin.alt_m if alt_m is None else alt_m)
        return self.breached_ned(ned, **limits)
