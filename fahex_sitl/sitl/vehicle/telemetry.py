"""Telemetry as pure encoders of a frozen snapshot of the vehicle (docs/mavlink.md, "Telemetry").

:class:`SnapshotBuilder` reads the autopilot and its closed loop once per telemetry step into a frozen
:class:`VehicleSnapshot` (plain floats, ints and tuples: nothing in it changes when the vehicle flies on). Each
encoder of :data:`ENCODERS` (and of :data:`~fahex_sitl.sitl.vehicle.telemetry_streams.STREAM_ENCODERS`) is a pure function
``snapshot -> message``: it never reads the autopilot, the loop or a clock. The default rates (:data:`DEFAULT_RATES_HZ`)
and the legacy REQUEST_DATA_STREAM groups (:data:`DATA_STREAM_GROUPS`) live here too.

The snapshot is the autopilot's view (its state estimate is the true state): position, velocity, attitude and rates
from ``Autopilot.state``, the reference from the loop's output, the rotor health and the sensor faults of the loop,
the battery, mode, arming, landed state, home and failsafe flags, and the timestamps of the boot clock at ``now``.
The kinematic acceleration the IMU streams need is the change of the NED velocity between the last two distinct
autopilot states the builder saw (so it reads −g on z at rest, as an accelerometer does).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any, Callable

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from ...control import layout as CL
from ...model import layout as L
from ...model.vehicle import SensorConfig
from ..autopilot.geo import GeoPoint
from ...mavlink.px4_modes import FlightMode, base_mode_flags, px4_custom_mode

if TYPE_CHECKING:
    from ..autopilot import Autopilot
    from .clock import BootClock

__all__ = ["VehicleSnapshot", "BatteryReading", "Airframe", "SnapshotBuilder", "ENCODERS", "DEFAULT_RATES_HZ",
           "DATA_STREAM_GROUPS", "heartbeat", "home_position", "extended_sys_state", "pwm"]

C = M = mavlink
Vec3 = tuple[float, float, float]
_NONE: frozenset[str] = frozenset()


@dataclass(frozen=True, slots=True)
class BatteryReading:
    """The battery at one instant: V, A, state of charge 0…1, mAh and J drawn."""

    voltage: float
    current_a: float
    remaining: float
    consumed_mah: float
    energy_j: float


@dataclass(frozen=True, slots=True)
class Airframe:
    """What telemetry needs of the vehicle's configuration (fixed for a loop's lifetime)."""

    f_max: float                      # N, largest rotor thrust
    omega_max: float                  # rad/s, largest rotor speed
    sensors: SensorConfig             # noise levels of the state estimate
    ground_alt_amsl: float            # the flat ground at z = 0 (the local frame's origin)


@dataclass(frozen=True, slots=True)
class VehicleSnapshot:
    """What telemetry needs of the vehicle at one wall instant (module docstring). Angles in rad, NED frame."""

    time_boot_ms: int
    time_usec: int
    unix_usec: int
    pos_ned: Vec3
    vel_ned: Vec3
    accel_ned: Vec3                   # kinematic acceleration, m/s²
    q_nb: tuple[float, float, float, float]
    roll: float
    pitch: float
    yaw: float
    omega_b: Vec3
    lat_deg: float                    # of pos_ned
    lon_deg: float
    alt_amsl: float
    home: GeoPoint
    home_ned: Vec3
    ref_pos_ned: Vec3                 # the reference the cascade follows
    ref_yaw: float
    ref_geo: tuple[float, float, float]   # (lat deg, lon deg, alt AMSL) of ref_pos_ned
    armed: bool
    mode: FlightMode
    failsafe: bool
    landed_state: int
    prearm_ok: bool
    gps_failed: bool
    fence_ok: bool
    rotors_ok: bool                   # no rotor failed or degraded
    failed_sensors: frozenset[str]    # measurement groups of the loop with an injected fault
    battery: BatteryReading
    rotor_speed: tuple[float, ...]    # rad/s
    rotor_thrust: tuple[float, ...]   # N, commanded
    airframe: Airframe
    wind_ned: Vec3                    # m/s, at the vehicle
    turbulence: float                 # m/s, σ
    rx_errors: int                    # packets received that did not parse


def _maker(cls) -> Callable[..., Any]:
    """A constructor of the frozen, slotted dataclass ``cls`` from its field values in order, that writes the slots
    directly: a frozen dataclass's ``__init__`` goes through ``object.__setattr__`` once per field, several times
    slower, and a snapshot is built at every telemetry step. The instance is as frozen as one ``cls(...)`` makes.
    Generated as ``dataclasses`` generates ``__init__``: one statement per field, no loop."""
    names = [f.name for f in fields(cls)]
    env: dict[str, Any] = {f"_set_{n}": getattr(cls, n).__set__ for n in names}
    env.update(_new=object.__new__, _cls=cls)
    lines = [f"def make({', '.join(names)}):", "    o = _new(_cls)"]
    lines += [f"    _set_{n}(o, {n})" for n in names] + ["    return o"]
    exec("\n".join(lines), env)   # the source is built above from the class's own field names
    return env["make"]


_battery_reading = _maker(BatteryReading)
_vehicle_snapshot = _maker(VehicleSnapshot)


class SnapshotBuilder:
    """Builds :class:`VehicleSnapshot` from an autopilot and a boot clock. Its only state is for the acceleration:
    the newest distinct autopilot state it saw (time, velocity) and the acceleration from the one before.

    Parameters
    ----------
    autopilot : the :class:`~fahex_sitl.sitl.autopilot.Autopilot`.
    clock : the :class:`~fahex_sitl.sitl.vehicle.clock.BootClock` of the MAVLink timestamps.
    """

    def __init__(self, autopilot: Autopilot, clock: BootClock):
        self.ap = autopilot
        self.clock = clock
        self._last: tuple[float, Vec3] | None = None    # (sim t, NED velocity) of the newest state seen
        self._accel: Vec3 = (0.0, 0.0, 0.0)
        v = autopilot.loop.vehicle
        self.airframe = Airframe(v.f_max, v.rotors.omega_max, v.sensors, float(autopilot.frame.origin.alt_m))

    def _acceleration(self, t: float, vel: Vec3) -> Vec3:
        last = self._last
        if last is None or t > last[0]:
            if last is not None:
                dt = t - last[0]
                self._accel = ((vel[0] - last[1][0]) / dt, (vel[1] - last[1][1]) / dt, (vel[2] - last[1][2]) / dt)
            self._last = (t, vel)
        return self._accel

    def build(self, now: float, rx_errors: int = 0) -> VehicleSnapshot:
        """The snapshot at wall time ``now``."""
        ap = self.ap
        st, loop, s = ap.state, ap.loop, ap.status()
        pos, vel = tuple(st.pos_ned.tolist()), tuple(st.vel_ned.tolist())
        out = loop.out
        ref = tuple(out[CL.O_REF_POS:CL.O_REF_POS + 3].tolist())
        faults = loop.faults.tolist()
        failed = frozenset(g for g, f in zip(loop.SENSOR_GROUPS, faults) if f != 0.0) if any(faults) else _NONE
        b = ap.battery
        return _vehicle_snapshot(
            *self.clock.stamps(now), pos, vel,
            self._acceleration(float(st.t), vel), tuple(st.q_nb), st.roll, st.pitch, st.yaw,
            tuple(st.omega_b.tolist()), *ap.frame.to_geo(pos), s.home,
            tuple(s.home_ned.tolist()), ref, float(out[CL.O_REF_YAW]), ap.frame.to_geo(ref), s.armed, s.mode,
            s.failsafe, s.landed_state, s.prearm_ok, s.gps_failed, s.fence_ok,
            min(loop.health.tolist()) >= 1.0, failed,
            _battery_reading(b.voltage, b.current_a, b.remaining, b.consumed_mah, b.energy_j),
            tuple(st.rotor_speed.tolist()), tuple(st.rotor_thrust.tolist()), self.airframe,
            tuple(loop.d[L.D_WIND].tolist()), float(loop.wind.turbulence), rx_errors)


# ---- encoders ----------------------------------------------------------------------------------------------------
#: SYS_STATUS health bits cleared while a measurement group is failed
_SENSOR_HEALTH_BITS = {"rates": C.MAV_SYS_STATUS_SENSOR_3D_GYRO, "velocity": C.MAV_SYS_STATUS_SENSOR_3D_ACCEL,
                       "attitude": C.MAV_SYS_STATUS_SENSOR_3D_MAG | C.MAV_SYS_STATUS_AHRS,
                       "position": C.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE}
_SENSORS = (C.MAV_SYS_STATUS_SENSOR_3D_GYRO | C.MAV_SYS_STATUS_SENSOR_3D_ACCEL | C.MAV_SYS_STATUS_SENSOR_3D_MAG
            | C.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | C.MAV_SYS_STATUS_SENSOR_GPS | C.MAV_SYS_STATUS_AHRS
            | C.MAV_SYS_STATUS_SENSOR_BATTERY | C.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
            | C.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | C.MAV_SYS_STATUS_SENSOR_YAW_POSITION
            | C.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL | C.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
            | C.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)
_PT_MASK = (C.POSITION_TARGET_TYPEMASK_VX_IGNORE | C.POSITION_TARGET_TYPEMASK_VY_IGNORE
            | C.POSITION_TARGET_TYPEMASK_VZ_IGNORE | C.POSITION_TARGET_TYPEMASK_AX_IGNORE
            | C.POSITION_TARGET_TYPEMASK_AY_IGNORE | C.POSITION_TARGET_TYPEMASK_AZ_IGNORE
            | C.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
_PWM_DISARMED, _PWM_MIN, _PWM_SPAN = 900, 1000, 1000      # µs


def i16(v: float) -> int:
    """A value rounded and clamped to int16."""
    return int(max(-32768, min(32767, round(float(v)))))


def cdeg(angle_rad: float) -> int:
    """Heading in centi-degrees, 0…35999."""
    return int(round(math.degrees(angle_rad) * 100.0)) % 36000


def e7(deg: float) -> int:
    return int(round(deg * 1e7))


def heartbeat(s: VehicleSnapshot) -> Any:
    """HEARTBEAT: hexarotor, PX4, custom mode, armed flag, system status (docs/mavlink.md)."""
    if s.failsafe:
        status = C.MAV_STATE_CRITICAL
    elif s.armed:
        status = C.MAV_STATE_ACTIVE
    else:
        status = C.MAV_STATE_STANDBY
    return M.MAVLink_heartbeat_message(C.MAV_TYPE_HEXAROTOR, C.MAV_AUTOPILOT_PX4, base_mode_flags(s.mode, s.armed),
                                       px4_custom_mode(s.mode), status, 3)


def sys_status(s: VehicleSnapshot) -> Any:
    """SYS_STATUS: every sensor present and enabled; health bits drop with a breach, a rotor or sensor failure."""
    health = _SENSORS
    if s.fence_ok:
        health |= C.MAV_SYS_STATUS_GEOFENCE   # MAVProxy says "fence breach" when this bit drops
    if not s.rotors_ok:
        health &= ~C.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    for grp in s.failed_sensors:
        health &= ~_SENSOR_HEALTH_BITS.get(grp, 0)
    if s.gps_failed:
        health &= ~C.MAV_SYS_STATUS_SENSOR_GPS
    if s.prearm_ok:
        health |= C.MAV_SYS_STATUS_PREARM_CHECK
    present = enabled = _SENSORS | C.MAV_SYS_STATUS_PREARM_CHECK
    b = s.battery
    return M.MAVLink_sys_status_message(present, enabled, health, 200, int(b.voltage * 1000), int(b.current_a * 100),
                                        int(round(b.remaining * 100)), 0, min(s.rx_errors, 0xFFFF),
                                        0, 0, 0, 0, 0, 0, 0)


def extended_sys_state(s: VehicleSnapshot) -> Any:
    return M.MAVLink_extended_sys_state_message(C.MAV_VTOL_STATE_UNDEFINED, s.landed_state)


def home_position(s: VehicleSnapshot) -> Any:
    h, hn = s.home, s.home_ned
    return M.MAVLink_home_position_message(h.lat_e7, h.lon_e7, int(round(h.alt_m * 1000)), hn[0], hn[1], hn[2],
                                           [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, s.time_usec)


def global_position_int(s: VehicleSnapshot) -> Any:
    v = s.vel_ned
    return M.MAVLink_global_position_int_message(s.time_boot_ms, e7(s.lat_deg), e7(s.lon_deg),
                                                 int(round(s.alt_amsl * 1000)),
                                                 int(round((s.alt_amsl - s.home.alt_m) * 1000)), i16(v[0] * 100),
                                                 i16(v[1] * 100), i16(v[2] * 100), cdeg(s.yaw))


def local_position_ned(s: VehicleSnapshot) -> Any:
    p, v = s.pos_ned, s.vel_ned
    return M.MAVLink_local_position_ned_message(s.time_boot_ms, p[0], p[1], p[2], v[0], v[1], v[2])


def attitude(s: VehicleSnapshot) -> Any:
    w = s.omega_b
    return M.MAVLink_attitude_message(s.time_boot_ms, s.roll, s.pitch, s.yaw, w[0], w[1], w[2])


def attitude_quaternion(s: VehicleSnapshot) -> Any:
    q, w = s.q_nb, s.omega_b
    return M.MAVLink_attitude_quaternion_message(s.time_boot_ms, q[0], q[1], q[2], q[3], w[0], w[1], w[2],
                                                 [0.0, 0.0, 0.0, 0.0])


def gps_raw_int(s: VehicleSnapshot) -> Any:
    v = s.vel_ned
    gs = math.hypot(v[0], v[1])
    cog = cdeg(math.atan2(v[1], v[0])) if gs > 0.1 else cdeg(s.yaw)
    fix = C.GPS_FIX_TYPE_NO_FIX if s.gps_failed else C.GPS_FIX_TYPE_3D_FIX
    alt_mm = int(round(s.alt_amsl * 1000))
    return M.MAVLink_gps_raw_int_message(s.time_usec, fix, e7(s.lat_deg), e7(s.lon_deg), alt_mm, 70, 100,
                                         min(int(gs * 100), 65534), cog, 12, alt_mm, 300, 500, 100, 0, 0)


def vfr_hud(s: VehicleSnapshot) -> Any:
    v = s.vel_ned
    gs = math.hypot(v[0], v[1])
    f_max = s.airframe.f_max
    thr = int(round(100.0 * float(np.mean(s.rotor_thrust)) / f_max)) if s.armed and f_max > 0 else 0
    return M.MAVLink_vfr_hud_message(gs, gs, cdeg(s.yaw) // 100, max(0, min(thr, 100)), s.alt_amsl, -v[2])


def battery_status(s: VehicleSnapshot) -> Any:
    b = s.battery
    volts = [min(int(b.voltage * 1000), 65534)] + [65535] * 9
    return M.MAVLink_battery_status_message(0, C.MAV_BATTERY_FUNCTION_ALL, C.MAV_BATTERY_TYPE_LIPO, 32767, volts,
                                            int(b.current_a * 100), int(b.consumed_mah), int(b.energy_j / 100),
                                            int(round(b.remaining * 100)), 0, C.MAV_BATTERY_CHARGE_STATE_OK,
                                            [0] * 4, 0, 0)


def pwm(s: VehicleSnapshot) -> list[int]:
    """The six rotor outputs as PWM (µs): 900 disarmed, 1000…2000 with the rotor speed."""
    if not s.armed:
        return [_PWM_DISARMED] * 6
    wmax = s.airframe.omega_max
    return [int(_PWM_MIN + _PWM_SPAN * min(max(w / wmax, 0.0), 1.0)) for w in s.rotor_speed]


def servo_output_raw(s: VehicleSnapshot) -> Any:
    return M.MAVLink_servo_output_raw_message(s.time_usec & 0xFFFFFFFF, 0, *pwm(s), 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)


def actuator_output_status(s: VehicleSnapshot) -> Any:
    return M.MAVLink_actuator_output_status_message(s.time_usec, 0x3F, [float(p) for p in pwm(s)] + [0.0] * 26)


def position_target_local_ned(s: VehicleSnapshot) -> Any:
    r = s.ref_pos_ned
    return M.MAVLink_position_target_local_ned_message(s.time_boot_ms, C.MAV_FRAME_LOCAL_NED, _PT_MASK, r[0], r[1],
                                                       r[2], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, s.ref_yaw, 0.0)


def position_target_global_int(s: VehicleSnapshot) -> Any:
    lat, lon, alt = s.ref_geo
    return M.MAVLink_position_target_global_int_message(s.time_boot_ms, C.MAV_FRAME_GLOBAL_INT, _PT_MASK, e7(lat),
                                                        e7(lon), alt, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, s.ref_yaw, 0.0)


def system_time(s: VehicleSnapshot) -> Any:
    return M.MAVLink_system_time_message(s.unix_usec, s.time_boot_ms)


#: message id → pure encoder of the snapshot
ENCODERS: dict[int, Callable[[VehicleSnapshot], Any]] = {
    C.MAVLINK_MSG_ID_HEARTBEAT: heartbeat,
    C.MAVLINK_MSG_ID_SYS_STATUS: sys_status,
    C.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: extended_sys_state,
    C.MAVLINK_MSG_ID_HOME_POSITION: home_position,
    C.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: global_position_int,
    C.MAVLINK_MSG_ID_LOCAL_POSITION_NED: local_position_ned,
    C.MAVLINK_MSG_ID_ATTITUDE: attitude,
    C.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: attitude_quaternion,
    C.MAVLINK_MSG_ID_GPS_RAW_INT: gps_raw_int,
    C.MAVLINK_MSG_ID_VFR_HUD: vfr_hud,
    C.MAVLINK_MSG_ID_BATTERY_STATUS: battery_status,
    C.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: servo_output_raw,
    C.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: actuator_output_status,
    C.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: position_target_local_ned,
    C.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT: position_target_global_int,
    C.MAVLINK_MSG_ID_SYSTEM_TIME: system_time,
}

#: Default telemetry rates (Hz) of every link; ids absent or 0 are off until requested.
DEFAULT_RATES_HZ: dict[int, float] = {
    C.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    C.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    C.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    C.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    C.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
    C.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0,
    C.MAVLINK_MSG_ID_ATTITUDE: 20.0,
    C.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10.0,
    C.MAVLINK_MSG_ID_GPS_RAW_INT: 2.0,
    C.MAVLINK_MSG_ID_VFR_HUD: 4.0,
    C.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
    C.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    C.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 5.0,
    C.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: 2.0,
    C.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 5.0,
    C.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT: 0.0,
    C.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
}

#: Legacy REQUEST_DATA_STREAM groups → message ids (ArduPilot's mapping, restricted to what we produce).
DATA_STREAM_GROUPS: dict[int, tuple[int, ...]] = {
    C.MAV_DATA_STREAM_RAW_SENSORS: (C.MAVLINK_MSG_ID_GPS_RAW_INT,),
    C.MAV_DATA_STREAM_EXTENDED_STATUS: (C.MAVLINK_MSG_ID_SYS_STATUS, C.MAVLINK_MSG_ID_MISSION_CURRENT,
                                        C.MAVLINK_MSG_ID_GPS_RAW_INT, C.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED),
    C.MAV_DATA_STREAM_RAW_CONTROLLER: (C.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,),
    C.MAV_DATA_STREAM_POSITION: (C.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, C.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
    C.MAV_DATA_STREAM_EXTRA1: (C.MAVLINK_MSG_ID_ATTITUDE, C.MAVLINK_MSG_ID_ATTITUDE_QUATERNION),
    C.MAV_DATA_STREAM_EXTRA2: (C.MAVLINK_MSG_ID_VFR_HUD,),
    C.MAV_DATA_STREAM_EXTRA3: (C.MAVLINK_MSG_ID_BATTERY_STATUS, C.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
                               C.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS, C.MAVLINK_MSG_ID_SYSTEM_TIME),
}
DATA_STREAM_GROUPS[C.MAV_DATA_STREAM_ALL] = tuple(sorted({i for g in DATA_STREAM_GROUPS.values() for i in g}))
