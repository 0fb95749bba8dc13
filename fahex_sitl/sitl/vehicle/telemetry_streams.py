"""Telemetry streams a PX4 SITL serves on request (SET_MESSAGE_INTERVAL / MAV_CMD_SET_MESSAGE_INTERVAL), encoded
from the simulated vehicle: ``HIGHRES_IMU``, ``SCALED_IMU``, ``RAW_IMU``, ``ODOMETRY``, ``ALTITUDE``,
``ESTIMATOR_STATUS`` and ``WIND_COV`` (docs/mavlink.md, "Telemetry streams").

They are off until a ground station asks for them (their default rate is 0), then follow the asked interval on the
link that asked, as every other stream of :class:`~fahex_sitl.mavlink.stream_schedule.TelemetryScheduler`.

The sensors are ideal, read from the model (the autopilot's state estimate is the true state):

- acceleration: the specific force in body FRD, ``Rᵀ (dv/dt − g)``, with ``dv/dt`` the snapshot's kinematic
  acceleration (:class:`~fahex_sitl.sitl.vehicle.telemetry.SnapshotBuilder`: it reads −g on z at rest, as an accelerometer
  does);
- rates: the body rates; magnetic field: a fixed Earth field in NED (PX4 SITL's at its default home, in gauss)
  rotated into the body frame; pressure: the ISA atmosphere at the AMSL altitude.

Pure: each encoder of :data:`STREAM_ENCODERS` is a function of a frozen
:class:`~fahex_sitl.sitl.vehicle.telemetry.VehicleSnapshot` only (no autopilot, no loop, no clock).
"""

from __future__ import annotations

import math
from typing import Any, Callable

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from ...model.rotation import quat_to_dcm
from .telemetry import VehicleSnapshot, i16

__all__ = ["ON_REQUEST_RATES_HZ", "STREAM_ENCODERS", "EARTH_FIELD_NED_GAUSS", "isa_pressure_hpa", "imu"]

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


def _rot_t(s: VehicleSnapshot) -> np.ndarray:
    """Rotation NED → body FRD of the snapshot's attitude."""
    return quat_to_dcm(s.q_nb).T


def imu(s: VehicleSnapshot) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(specific force m/s², body rates rad/s, magnetic field gauss), body FRD."""
    r_t = _rot_t(s)
    f = r_t @ (np.array(s.accel_ned) - np.array([0.0, 0.0, _G]))
    return f, np.array(s.omega_b, dtype=float), r_t @ EARTH_FIELD_NED_GAUSS


def highres_imu(s: VehicleSnapshot) -> Any:
    f, w, mag = imu(s)
    alt = s.alt_amsl
    return M.MAVLink_highres_imu_message(s.time_usec, *map(float, f), *map(float, w), *map(float, mag),
                                         isa_pressure_hpa(alt), 0.0, alt, _TEMPERATURE_C, _HIGHRES_FIELDS, 0)


def _milli(s: VehicleSnapshot) -> list[int]:
    f, w, mag = imu(s)
    return [i16(a / _G * 1000.0) for a in f] + [i16(x * 1000.0) for x in w] + [i16(b * 1000.0) for b in mag]


def scaled_imu(s: VehicleSnapshot) -> Any:
    """SCALED_IMU: mG, mrad/s, mgauss, c°C."""
    return M.MAVLink_scaled_imu_message(s.time_boot_ms, *_milli(s), int(_TEMPERATURE_C * 100))


def raw_imu(s: VehicleSnapshot) -> Any:
    """RAW_IMU in the units of SCALED_IMU (a simulated sensor has no ADC counts)."""
    return M.MAVLink_raw_imu_message(s.time_usec, *_milli(s), 0, int(_TEMPERATURE_C * 100))


def odometry(s: VehicleSnapshot) -> Any:
    """ODOMETRY as PX4 sends it: pose in local NED, velocity and rates in body FRD."""
    p = s.pos_ned
    v_body = _rot_t(s) @ np.array(s.vel_ned, dtype=float)
    n = s.airframe.sensors
    pv, vv, av = max(n.pos_noise, 0.01) ** 2, max(n.vel_noise, 0.01) ** 2, max(n.att_noise, 0.001) ** 2
    pose_cov = [0.0] * 21
    vel_cov = [0.0] * 21
    for k, i in enumerate((0, 6, 11, 15, 18, 20)):      # diagonal of the upper triangle of a 6 × 6
        pose_cov[i] = pv if k < 3 else av
        vel_cov[i] = vv if k < 3 else max(n.rate_noise, 0.001) ** 2
    return M.MAVLink_odometry_message(s.time_usec, M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_FRD, p[0], p[1], p[2],
                                      list(s.q_nb), *map(float, v_body), *s.omega_b, pose_cov, vel_cov, 0,
                                      M.MAV_ESTIMATOR_TYPE_AUTOPILOT, 100)


def altitude(s: VehicleSnapshot) -> Any:
    """ALTITUDE: AMSL (also the monotonic one), local (−z), above home, terrain (the flat ground at z = 0) and the
    clearance to it."""
    z = s.pos_ned[2]
    amsl = s.alt_amsl
    return M.MAVLink_altitude_message(s.time_usec, amsl, amsl, -z, amsl - s.home.alt_m, s.airframe.ground_alt_amsl,
                                      -z)


def estimator_status(s: VehicleSnapshot) -> Any:
    flags = _EST_FLAGS & ~_EST_GPS_FLAGS if s.gps_failed else _EST_FLAGS
    pos = max(s.airframe.sensors.pos_noise, 0.01)
    return M.MAVLink_estimator_status_message(s.time_usec, flags, 0.1, 0.1, 0.1, 0.1, 0.0, 0.0, pos, pos)


def wind_cov(s: VehicleSnapshot) -> Any:
    """WIND_COV: the model's wind (mean, gusts, turbulence) at the vehicle, NED."""
    w = s.wind_ned
    var_h = var_v = 0.0
    if s.turbulence > 0.0:
        var_h = var_v = s.turbulence * s.turbulence
    return M.MAVLink_wind_cov_message(s.time_usec, w[0], w[1], w[2], var_h, var_v, s.alt_amsl, math.sqrt(var_h),
                                      math.sqrt(var_v))


#: message id → pure encoder of the snapshot, for the on-request streams
STREAM_ENCODERS: dict[int, Callable[[VehicleSnapshot], Any]] = {
    M.MAVLINK_MSG_ID_HIGHRES_IMU: highres_imu, M.MAVLINK_MSG_ID_SCALED_IMU: scaled_imu,
    M.MAVLINK_MSG_ID_RAW_IMU: raw_imu, M.MAVLINK_MSG_ID_ODOMETRY: odometry, M.MAVLINK_MSG_ID_ALTITUDE: altitude,
    M.MAVLINK_MSG_ID_ESTIMATOR_STATUS: estimator_status, M.MAVLINK_MSG_ID_WIND_COV: wind_cov,
}
