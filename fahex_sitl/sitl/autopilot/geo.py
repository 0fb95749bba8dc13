"""Home position and geodetic conversion between the local NED frame and latitude/longitude/altitude.

The simulation's world frame is NED with its origin at the *local origin* (PX4's "EKF origin"): the ``--home``
position at start-up, on the ground. Conversion is a **flat-earth local tangent plane** around the origin, with the
WGS-84 meridian and prime-vertical radii of curvature at the origin's latitude:

    north = Δφ · R_M(φ₀),    east = Δλ · R_N(φ₀) · cos φ₀,    down = −(alt − alt₀)

Its error grows as distance² / R: about 1 cm at 500 m and 0.3 m at 2 km from the origin, and it ignores the
curvature of the surface (altitudes are heights above a flat plane through the origin). That is ample for a SITL
whose missions span a few hundred metres; the reverse conversion is exact inverse of the forward one, so a
position round-trips without drift.

*Home* (where RTL returns to, ``HOME_POSITION``, the reference of relative altitudes) starts at the origin and may
move (``MAV_CMD_DO_SET_HOME``); the origin never moves while running, so ``LOCAL_POSITION_NED`` stays continuous.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["GeoPoint", "LocalFrame", "parse_home", "DEFAULT_HOME", "WGS84_A", "WGS84_F"]

WGS84_A = 6378137.0                 # m, semi-major axis
WGS84_F = 1.0 / 298.257223563       # flattening
_E2 = WGS84_F * (2.0 - WGS84_F)     # first eccentricity squared


@dataclass(frozen=True)
class GeoPoint:
    """A geodetic position: latitude and longitude (deg, WGS-84), altitude AMSL (m) and a heading (deg, from north).

    ``yaw_deg`` is only meaningful for the start position (the vehicle's initial heading).
    """

    lat_deg: float
    lon_deg: float
    alt_m: float
    yaw_deg: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lat_deg) and -90.0 < self.lat_deg < 90.0):
            raise ValueError(f"latitude {self.lat_deg} deg must be in (-90, 90)")
        if not (math.isfinite(self.lon_deg) and -180.0 <= self.lon_deg <= 180.0):
            raise ValueError(f"longitude {self.lon_deg} deg must be in [-180, 180]")
        if not (math.isfinite(self.alt_m) and -1000.0 <= self.alt_m <= 20000.0):
            raise ValueError(f"altitude {self.alt_m} m must be in [-1000, 20000]")
        if not math.isfinite(self.yaw_deg):
            raise ValueError(f"yaw {self.yaw_deg} deg must be finite")

    @property
    def lat_e7(self) -> int:
        return int(round(self.lat_deg * 1e7))

    @property
    def lon_e7(self) -> int:
        return int(round(self.lon_deg * 1e7))


#: PX4 SITL's default home (``PX4_HOME_LAT/LON/ALT``: Zürich Irchel park).
DEFAULT_HOME = GeoPoint(47.397742, 8.545594, 488.0, 0.0)


def parse_home(text: str) -> GeoPoint:
    """Parse ``lat,lon,alt[,yaw]`` (degrees, degrees, metres AMSL, degrees) as ``--home`` takes it.

    Raises
    ------
    ValueError
        One line saying what is wrong.
    """
    parts = [p.strip() for p in str(text).split(",")]
    if len(parts) not in (3, 4):
        raise ValueError(f"expected LAT,LON,ALT[,YAW], got {text!r}")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise ValueError(f"expected numbers LAT,LON,ALT[,YAW], got {text!r}") from None
    return GeoPoint(*values)


class LocalFrame:
    """The flat-earth tangent plane at an origin (see module docstring).

    Parameters
    ----------
    origin : the NED origin (its ``yaw_deg`` is ignored).
    """

    def __init__(self, origin: GeoPoint):
        self.origin = origin
        phi = math.radians(origin.lat_deg)
        s = math.sin(phi)
        w = math.sqrt(1.0 - _E2 * s * s)
        self.r_meridian = WGS84_A * (1.0 - _E2) / (w ** 3)   # m per rad of latitude
        self.r_normal = WGS84_A / w                          # prime vertical radius
        self._m_per_deg_lat = math.radians(1.0) * self.r_meridian
        self._m_per_deg_lon = math.radians(1.0) * self.r_normal * math.cos(phi)

    def to_ned(self, lat_deg: float, lon_deg: float, alt_m: float) -> np.ndarray:
        """NED position (m) of a geodetic point (altitude AMSL)."""
        dlon = (lon_deg - self.origin.lon_deg + 540.0) % 360.0 - 180.0
        return np.array([(lat_deg - self.origin.lat_deg) * self._m_per_deg_lat,
                         dlon * self._m_per_deg_lon,
                         -(alt_m - self.origin.alt_m)])

    def to_geo(self, ned) -> tuple[float, float, float]:
        """(lat deg, lon deg, alt m AMSL) of a NED position (m)."""
        n, e, d = float(ned[0]), float(ned[1]), float(ned[2])
        lat = self.origin.lat_deg + n / self._m_per_deg_lat
        lon = self.origin.lon_deg + e / self._m_per_deg_lon
        lon = (lon + 540.0) % 360.0 - 180.0
        return lat, lon, self.origin.alt_m - d

    def to_geo_e7(self, ned) -> tuple[int, int, float]:
        """(lat·1e7, lon·1e7, alt m AMSL) of a NED position, as MAVLink ``*_INT`` messages carry them."""
        lat, lon, alt = self.to_geo(ned)
        return int(round(lat * 1e7)), int(round(lon * 1e7)), alt
