"""Telemetry streams a PX4 SITL serves on request (SET_MESSAGE_INTERVAL / MAV_CMD_SET_MESSAGE_INTERVAL), encoded
from the simulated vehicle: ``HIGHRES_IMU``, ``SCALED_IMU``, ``RAW_IMU``, ``ODOMETRY``, ``ALTITUDE``,
``ESTIMATOR_STATUS`` and ``WIND_COV`` (docs/mavlink.md, "Telemetry streams").

They are off until a ground station asks for them (their default rate is 0), then follow the asked interval on the
link that asked, as every other stream of :class:`~fahex_sitl.sitl.mavlink_vehicle.TelemetryScheduler`.

The sensors are ideal, read from the model (the autopilot's state estimate is the true state):

- acceleration: the specific force in body FRD, ``Rᵀ (dv/dt − g)``, with ``dv/dt`` the change of the NED velocity
  between the last two autopilot updates (so it reads −g on z at rest, as an accelerometer does);
- rates: the body rates; magnetic field: a fixed Earth field in NED (PX4 SITL's at its default home, in gauss)
  rotated into the body frame; pressure: the ISA atmosphere at the AMSL altitude.

Pure: no socket and no clock of its own; :class:`StreamEncoder` reads the autopilot and the boot clock.
"""

from __future__ import annotations

import math
from typing import Any, Callable

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from ..model import layout as L

__all__ = ["ON_REQUEST_RATES_HZ", "StreamEncoder", "EARTH_FIELD_NED_GAUSS", "isa_pressure_hpa"]

M = mavlink
#: Streams served on request only (0 Hz by default), as PX4 SITL's GCS link: a rate is set by SET_MESSAGE_INTERVAL.
ON_REQUEST_RATES_HZ: dict[int, float] = {
    M.MAVLINK_MSG_ID_HIGHRES_IMU: 0.0,
    M.MAVLINK_MSG_ID_SCALED_IMU: 0.0,
    M.MAVLINK_MSG_ID_RAW_IMU: 0.0,
    M.MAVLINK_MSG_ID_ODOMETRY: 0.0,
    M.MAVLINK_MSG_ID_ALTITUDE: 0.0,
    M.MAVLINK_MSG_ID_ESTIMATOR_STATUS: 0.0,
    M.MAVLINK_MSG_ID_WIND_COV: 0.0,
}
#: Earth magnetic field at PX4's default SITL home (Zurich), NED, gauss (WMM: 0.216 N, 0.0083 E, 0.424 D).
EARTH_FIELD_NED_GAUSS = np.array([0.216, 0.0083, 0.424])
_G = 9.80665
_HIGHRES_FIELDS = 0x1FFF        # acc, gyro, mag (x y z each), abs and diff pressure, pressure altitude, temperature
_TEMPERATURE_C = 25.0
_EST_FLAGS = (M.ESTIMATOR_ATTITUDE | M.ESTIMATOR_VELOCITY_HORIZ | M.ESTIMATOR_VELOCITY_VERT
              | M.ESTIMATOR_POS_HORIZ_REL | M.ESTIMATOR_POS_HORIZ_ABS | M.ESTIMATOR_POS_VERT_ABS
              | M.ESTIMATOR_POS_VERT_AGL | M.ESTIMATOR_PRED_POS_HORIZ_REL | M.ESTIMATOR_PRED_POS_HORIZ_ABS)
_EST_GPS_FLAGS = (M.ESTIMATOR_POS_HORIZ_ABS | M.ESTIMATOR_PRED_POS_HORIZ_ABS)


def isa_pressure_hpa(alt_amsl_m: float) -> float:
    """Static pressure of the ISA troposphere at an AMSL altitude (hPa)."""
    return 1013.25 * (1.0 - 2.25577e-5 * alt_amsl_m) ** 5.25588


def _rot_nb(q) -> np.ndarray:
    """Rotation matrix body FRD → NED of the unit quaternion (w, x, y, z)."""
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def _i16(v: float) -> int:
    return int(max(-32768, min(32767, round(float(v)))))


class StreamEncoder:
    """Encoders of the on-request streams for one vehicle.

    Parameters
    ----------
    autopilot : the :class:`~fahex_sitl.sitl.vehicle_logic.Autopilot` (its ``state``, ``loop``, ``frame``, ``home``).
    clock : the :class:`~fahex_sitl.sitl.clock.BootClock` of the MAVLink timestamps.
    """

    def __init__(self, autopilot, clock):
        self.ap = autopilot
        self.clock = clock
        self._prev: tuple[float, np.ndarray] | None = None   # (sim t, NED velocity) of an earlier autopilot state
        self._last: tuple[float, np.ndarray] | None = None
        self._accel_ned = np.zeros(3)

    def producers(self) -> dict[int, Callable[[float], Any]]:
        """Message id → encoder ``f(now)``, for the vehicle's table of producers."""
        return {M.MAVLINK_MSG_ID_HIGHRES_IMU: self.highres_imu, M.MAVLINK_MSG_ID_SCALED_IMU: self.scaled_imu,
                M.MAVLINK_MSG_ID_RAW_IMU: self.raw_imu, M.MAVLINK_MSG_ID_ODOMETRY: self.odometry,
                M.MAVLINK_MSG_ID_ALTITUDE: self.altitude, M.MAVLINK_MSG_ID_ESTIMATOR_STATUS: self.estimator_status,
                M.MAVLINK_MSG_ID_WIND_COV: self.wind_cov}

    # ---- sensors -------------------------------------------------------------------------------------------------
    def _acceleration_ned(self) -> np.ndarray:
        """Kinematic acceleration (NED, m/s²) from the last two distinct autopilot states."""
        st = self.ap.state
        if self._last is None or st.t > self._last[0]:
            self._prev, self._last = self._last, (float(st.t), np.array(st.vel_ned, dtype=float))
            if self._prev is not None and self._last[0] > self._prev[0]:
                self._accel_ned = (self._last[1] - self._prev[1]) / (self._last[0] - self._prev[0])
        return self._accel_ned

    def imu(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(specific force m/s², body rates rad/s, magnetic field gauss), body FRD."""
        st = self.ap.state
        r_t = _rot_nb(st.q_nb).T
        f = r_t @ (self._acceleration_ned() - np.array([0.0, 0.0, _G]))
        return f, np.asarray(st.omega_b, dtype=float), r_t @ EARTH_FIELD_NED_GAUSS

    def _alt_amsl(self) -> float:
        return float(self.ap.frame.to_geo(self.ap.state.pos_ned)[2])

    # ---- messages ------------------------------------------------------------------------------------------------
    def highres_imu(self, now: float) -> Any:
        f, w, mag = self.imu()
        alt = self._alt_amsl()
        return M.MAVLink_highres_imu_message(self.clock.time_usec(now), *map(float, f), *map(float, w),
                                             *map(float, mag), isa_pressure_hpa(alt), 0.0, alt, _TEMPERATURE_C,
                                             _HIGHRES_FIELDS, 0)

    def _milli(self) -> list[int]:
        f, w, mag = self.imu()
        return ([_i16(a / _G * 1000.0) for a in f] + [_i16(x * 1000.0) for x in w]
                + [_i16(b * 1000.0) for b in mag])

    def scaled_imu(self, now: float) -> Any:
        """SCALED_IMU: mG, mrad/s, mgauss, c°C."""
        return M.MAVLink_scaled_imu_message(self.clock.time_boot_ms(now), *self._milli(), int(_TEMPERATURE_C * 100))

    def raw_imu(self, now: float) -> Any:
        """RAW_IMU in the units of SCALED_IMU (a simulated sensor has no ADC counts)."""
        return M.MAVLink_raw_imu_message(self.clock.time_usec(now), *self._milli(), 0, int(_TEMPERATURE_C * 100))

    def odometry(self, now: float) -> Any:
        """ODOMETRY as PX4 sends it: pose in local NED, velocity and rates in body FRD."""
        st = self.ap.state
        p = st.pos_ned
        v_body = _rot_nb(st.q_nb).T @ np.asarray(st.vel_ned, dtype=float)
        s = self.ap.loop.vehicle.sensors
        pv, vv, av = max(s.pos_noise, 0.01) ** 2, max(s.vel_noise, 0.01) ** 2, max(s.att_noise, 0.001) ** 2
        pose_cov = [0.0] * 21
        vel_cov = [0.0] * 21
        for k, i in enumerate((0, 6, 11, 15, 18, 20)):      # diagonal of the upper triangle of a 6 × 6
            pose_cov[i] = pv if k < 3 else av
            vel_cov[i] = vv if k < 3 else max(s.rate_noise, 0.001) ** 2
        return M.MAVLink_odometry_message(self.clock.time_usec(now), M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_FRD,
                                          float(p[0]), float(p[1]), float(p[2]), [float(c) for c in st.q_nb],
                                          *map(float, v_body), *map(float, st.omega_b), pose_cov, vel_cov, 0,
                                          M.MAV_ESTIMATOR_TYPE_AUTOPILOT, 100)

    def altitude(self, now: float) -> Any:
        """ALTITUDE: AMSL (also the monotonic one), local (−z), above home, terrain (the flat ground at z = 0) and
        the clearance to it."""
        z = float(self.ap.state.pos_ned[2])
        amsl = self._alt_amsl()
        ground = float(self.ap.frame.origin.alt_m)
        return M.MAVLink_altitude_message(self.clock.time_usec(now), amsl, amsl, -z, amsl - self.ap.home.alt_m,
                                          ground, -z)

    def estimator_status(self, now: float) -> Any:
        flags = _EST_FLAGS & ~_EST_GPS_FLAGS if self.ap.gps_failed else _EST_FLAGS
        s = self.ap.loop.vehicle.sensors
        return M.MAVLink_estimator_status_message(self.clock.time_usec(now), flags, 0.1, 0.1, 0.1, 0.1, 0.0, 0.0,
                                                  max(s.pos_noise, 0.01), max(s.pos_noise, 0.01))

    def wind_cov(self, now: float) -> Any:
        """WIND_COV: the model's wind (mean, gusts, turbulence) at the vehicle, NED."""
        w = self.ap.loop.d[L.D_WIND]
        var_h = var_v = 0.0
        turb = float(self.ap.loop.wind.turbulence)
        if turb > 0.0:
            var_h = var_v = turb * turb
        return M.MAVLink_wind_cov_message(self.clock.time_usec(now), float(w[0]), float(w[1]), float(w[2]), var_h,
                                          var_v, self._alt_amsl(), math.sqrt(var_h), math.sqrt(var_v))
