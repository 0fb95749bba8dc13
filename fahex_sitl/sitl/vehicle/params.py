"""The SITL's parameter table: PX4 names that clients read or write, the simulation's ``SIM_*`` knobs, and the
vehicle/controller values (``FAH_*``), declared once with types, ranges and units.

Who reads what (docs/mavlink.md):

- MAVSDK-PX4 reads/writes ``MIS_TAKEOFF_ALT`` (takeoff altitude) and ``RTL_RETURN_ALT``.
- QGroundControl's PX4 plugin needs ``SYS_AUTOSTART ≠ 0`` (else a "parameters missing" dialog) and reads about thirty
  more when its setup pages open (``CAL_*_ID``, ``RC_MAP_*``, ``COM_FLTMODE1…6``, ``NAV_DLL_ACT``, …); they are
  published with plausible simulator values. ``_HASH_CHECK`` is deliberately absent.
- The autopilot (:mod:`fahex_sitl.sitl.autopilot`) reads the ``MPC_*``, ``NAV_*``, ``RTL_*``, ``COM_*`` and
  ``MIS_*`` values at every update, and applies ``SIM_*``/``FAH_*`` changes to the closed loop when the store's
  revision changes; the daemon applies ``SIM_SPEEDUP``.

Defaults follow PX4 except where our vehicle or a fast SITL asks otherwise, and those say so: speeds are capped by the
vehicle limits of the vehicle YAML (5 m/s horizontal, 2 m/s up, 1 m/s down by default), and ``RTL_RETURN_ALT`` is
30 m (PX4: 60 m) so a return takes less than a minute of simulated time.

Read-only parameters (identity, vehicle properties) refuse changes with a reason (the PARAM_VALUE answer carries the
unchanged value and a STATUSTEXT says why).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

from ...mavlink.param_server import INT32, REAL32, ParamStore
from ...model.geometry import effectiveness_matrix
from ...model.vehicle import LimitsConfig, VehicleConfig
from ...sim.options import EngineOptions

__all__ = ["build_param_store", "CONTROLLER_SOURCES"]

#: ``FAH_CTL_SRC`` values: where the running controllers came from.
CONTROLLER_SOURCES = {"shipped": 0, "directory": 1}


def _read_only(name: str, old, new) -> str:
    return "read-only"


_RO = _read_only   # on_change of the parameters a client may read but not change


@dataclass(frozen=True)
class _Inputs:
    """What the declarations read: the vehicle, its limits and the daemon's settings."""

    vehicle: VehicleConfig
    lim: LimitsConfig
    hover_thrust: float
    sysid: int
    speedup: float
    control_hz: float
    physics_hz: float
    controller_source: str
    max_accel: float
    max_tilt_deg: float
    max_yaw_rate_deg: float
    flat_limit: float


def _declare_identity(d: Callable, c: _Inputs) -> None:
    """Declare identity, airframe and the simulated sensors' ids."""
    # ---- identity and airframe (QGC: SYS_AUTOSTART != 0 means "airframe set up")
    d("SYS_AUTOSTART", INT32, 6001, unit="", description="airframe: 6001 = Hexa X (QGC setup complete)", on_change=_RO)
    d("SYS_AUTOCONFIG", INT32, 0, min=0, max=2, description="reset on next boot (ignored)")
    d("MAV_SYS_ID", INT32, int(c.sysid), min=1, max=254, description="MAVLink system id (set with --instance)",
      on_change=_RO)
    d("MAV_TYPE", INT32, 13, description="MAV_TYPE_HEXAROTOR", on_change=_RO)
    # ---- simulated sensors (QGC sensor setup pages read their ids)
    d("CAL_GYRO0_ID", INT32, 1310988, description="simulated gyro device id", on_change=_RO)
    d("CAL_ACC0_ID", INT32, 1310988, description="simulated accelerometer device id", on_change=_RO)
    d("CAL_MAG0_ID", INT32, 197388, description="simulated magnetometer device id", on_change=_RO)
    d("CAL_MAG1_ID", INT32, 0, description="second magnetometer (none)", on_change=_RO)
    d("CAL_MAG2_ID", INT32, 0, description="third magnetometer (none)", on_change=_RO)


def _declare_manual(d: Callable, c: _Inputs) -> None:
    """Declare RC mapping, manual-control loss and the manual modes."""
    # ---- RC: no radio in the SITL; a MAVLink joystick (MANUAL_CONTROL) flies the manual modes (autopilot/manual.py)
    d("COM_RC_IN_MODE", INT32, 3, min=0, max=4,
      description="stick input: 0 RC only (none here: MANUAL_CONTROL ignored), 1 joystick, 2/3 RC or joystick "
                  "(PX4 default 3), 4 disabled (MANUAL_CONTROL ignored)")
    for name, ch in (("RC_MAP_ROLL", 1), ("RC_MAP_PITCH", 2), ("RC_MAP_THROTTLE", 3), ("RC_MAP_YAW", 4),
                     ("RC_MAP_FLAPS", 0), ("RC_MAP_AUX1", 0), ("RC_MAP_AUX2", 0)):
        d(name, INT32, ch, min=0, max=18, description="RC channel mapping (unused in the SITL)")
    for i in range(1, 7):
        d(f"COM_FLTMODE{i}", INT32, -1, min=-1, max=20, description="RC flight mode slot (unused)")
    d("COM_RC_LOSS_T", REAL32, 0.5, min=0.0, max=35.0, unit="s",
      description="manual control (MANUAL_CONTROL) loss timeout, wall clock")
    d("NAV_RCL_ACT", INT32, 2, min=0, max=6,
      description="manual control loss action: 0 none, 1 Hold, 2 Return, 3 Land, 5 Terminate, 6 Disarm")
    d("COM_RCL_EXCEPT", INT32, 0, min=0, max=7,
      description="modes without the manual control loss action: bit 0 Mission, 1 Hold, 2 Offboard")
    d("MAN_ARM_GESTURE", INT32, 1, min=0, max=1,
      description="1: throttle low + yaw right arms, yaw left disarms (manual modes)")
    d("COM_RC_ARM_HYST", INT32, 1000, min=100, max=1500, unit="ms", description="arm/disarm gesture hold time")
    # ---- manual modes (PX4 FlightTaskManualPosition / ManualAltitude / Stabilized)
    d("MPC_HOLD_DZ", REAL32, 0.1, min=0.0, max=1.0, unit="", description="stick deadzone")
    d("MPC_XY_MAN_EXPO", REAL32, 0.6, min=0.0, max=1.0, unit="", description="roll/pitch stick expo")
    d("MPC_Z_MAN_EXPO", REAL32, 0.6, min=0.0, max=1.0, unit="", description="throttle stick expo")
    d("MPC_YAW_EXPO", REAL32, 0.6, min=0.0, max=1.0, unit="", description="yaw stick expo")
    d("MPC_VEL_MANUAL", REAL32, float(c.lim.max_speed_h), min=0.5, max=float(c.lim.max_speed_h), unit="m/s",
      description="Position mode: full-stick horizontal speed (PX4 10 m/s; capped by the vehicle limit)")
    d("MPC_MAN_TILT_MAX", REAL32, 35.0, min=1.0, max=90.0, unit="deg",
      description="Altitude/Stabilized: full-stick tilt (at most MPC_TILTMAX_AIR)")
    d("MPC_MAN_Y_MAX", REAL32, 150.0, min=0.0, max=400.0, unit="deg/s",
      description="full-stick yaw rate (the cascade limits it to MPC_YAWRAUTO_MAX)")
    d("MPC_MANTHR_MIN", REAL32, 0.08, min=0.0, max=1.0, unit="", description="Stabilized: thrust at low stick")
    d("MPC_THR_MAX", REAL32, 1.0, min=0.0, max=1.0, unit="", description="Stabilized: thrust at full stick")
    d("MPC_THR_HOVER", REAL32, round(c.hover_thrust, 4), min=0.0, max=1.0, unit="", on_change=_RO,
      description="hover thrust, normalised to the largest collective thrust (a vehicle property)")


def _declare_orbit_battery(d: Callable, c: _Inputs) -> None:
    """Declare orbit, follow target and battery."""
    # ---- orbit (PX4 FlightTaskOrbit) and follow target (FlightTaskAutoFollowTarget)
    d("MC_ORBIT_RAD_MAX", REAL32, 1000.0, min=1.0, max=10000.0, unit="m", description="largest orbit radius")
    d("MC_ORBIT_YAW_MOD", INT32, 0, min=0, max=4,
      description="orbit yaw when DO_ORBIT param3 is NaN: 0 to the centre, 1 initial, 2 free, 3 tangent, 4 stick")
    d("FLW_TGT_HT", REAL32, 8.0, min=1.0, max=100.0, unit="m", description="follow target: height")
    d("FLW_TGT_DST", REAL32, 8.0, min=1.0, max=100.0, unit="m", description="follow target: horizontal distance")
    d("FLW_TGT_FA", REAL32, 180.0, min=-180.0, max=180.0, unit="deg",
      description="follow target: angle from the target's course, clockwise (180 behind)")
    d("FLW_TGT_ALT_M", INT32, 0, min=0, max=2,
      description="follow target height: 0 above home, 1 above terrain (flat: as 0), 2 above the target")
    d("FLW_TGT_MAX_VEL", REAL32, 5.0, min=0.0, max=20.0, unit="m/s",
      description="follow target: most the vehicle's speed exceeds the target's")
    d("FLW_TGT_RS", REAL32, 0.1, min=0.0, max=1.0, unit="",
      description="follow target: responsiveness (0 raw target position, near 1 smoothed)")
    # ---- battery
    d("BAT1_SOURCE", INT32, 0, min=-1, max=2, description="battery source: power module (simulated)")
    d("COM_LOW_BAT_ACT", INT32, 0, min=0, max=3,
      description="battery failsafe at BAT_CRIT_THR: 0 warning only, 1 Return, 2 Land, 3 Return (Land at BAT_EMERGEN_THR)")
    d("BAT_LOW_THR", REAL32, 0.15, min=0.05, max=0.5, unit="", description="low-battery warning (state of charge)")
    d("BAT_CRIT_THR", REAL32, 0.07, min=0.03, max=0.3, unit="", description="critical battery (state of charge)")
    d("BAT_EMERGEN_THR", REAL32, 0.05, min=0.0, max=0.2, unit="", description="emergency battery (state of charge)")
    d("SIM_BATT_CAP_AH", REAL32, 5.0, min=0.01, max=100.0, unit="Ah", description="simulated pack capacity")
    d("SDLOG_MODE", INT32, 0, min=-1, max=0,
      description="flight logs: 0 one ULog per arm -> disarm (PX4's default), -1 none (docs/mavlink.md)")


def _declare_flight(d: Callable, c: _Inputs) -> None:
    """Declare takeoff, mission, RTL, landing, and the speed and cascade limits."""
    # ---- takeoff, mission, RTL, landing
    d("MIS_TAKEOFF_ALT", REAL32, 2.5, min=0.5, max=500.0, unit="m",
      description="takeoff altitude above home (NAV_TAKEOFF with NaN altitude, MAVSDK takeoff)")
    d("NAV_ACC_RAD", REAL32, 2.0, min=0.05, max=200.0, unit="m",
      description="default horizontal acceptance radius of waypoints (item param2 = 0)")
    d("NAV_MC_ALT_RAD", REAL32, 0.8, min=0.05, max=10.0, unit="m", description="altitude acceptance of waypoints")
    d("RTL_RETURN_ALT", REAL32, 30.0, min=0.0, max=500.0, unit="m",
      description="RTL climbs to max(this, current) above home before returning (PX4 default 60 m)")
    d("RTL_DESCEND_ALT", REAL32, 10.0, min=0.0, max=500.0, unit="m", description="published for QGC")
    d("RTL_LAND_DELAY", REAL32, 0.0, min=-1.0, max=300.0, unit="s",
      description="hover over home before landing (-1: hover until told otherwise)")
    d("MPC_LAND_SPEED", REAL32, 0.7, min=0.2, max=float(c.lim.max_speed_down), unit="m/s",
      description="descent speed below MPC_LAND_ALT2")
    d("MPC_LAND_ALT2", REAL32, 5.0, min=0.0, max=122.0, unit="m",
      description="below this height the descent slows to MPC_LAND_SPEED")
    d("COM_DISARM_LAND", REAL32, 2.0, min=-1.0, max=20.0, unit="s",
      description="auto-disarm this long after landing (simulated time; -1 disables)")
    d("COM_DISARM_PRFLT", REAL32, 10.0, min=-1.0, max=20.0, unit="s",
      description="auto-disarm when armed without takeoff this long (wall clock; -1 disables)")
    # ---- speeds and cascade settings
    d("MPC_XY_VEL_MAX", REAL32, float(c.lim.max_speed_h), min=0.5, max=float(c.lim.max_speed_h), unit="m/s",
      description="horizontal speed limit (capped by the vehicle limit)")
    d("MPC_XY_CRUISE", REAL32, float(c.lim.max_speed_h), min=0.5, max=float(c.lim.max_speed_h), unit="m/s",
      description="default horizontal speed in missions and RTL")
    d("MPC_Z_VEL_MAX_UP", REAL32, float(c.lim.max_speed_up), min=0.5, max=float(c.lim.max_speed_up), unit="m/s",
      description="climb speed limit")
    d("MPC_Z_VEL_MAX_DN", REAL32, float(c.lim.max_speed_down), min=0.2, max=float(c.lim.max_speed_down), unit="m/s",
      description="descent speed limit")
    d("MPC_ACC_HOR", REAL32, float(c.max_accel), min=0.5, max=10.0, unit="m/s^2",
      description="acceleration limit of the reference generator")
    d("MPC_TILTMAX_AIR", REAL32, float(c.max_tilt_deg), min=5.0, max=60.0, unit="deg",
      description="tilt limit of the guidance loop and of SET_ATTITUDE_TARGET")
    d("MPC_YAWRAUTO_MAX", REAL32, float(c.max_yaw_rate_deg), min=5.0, max=360.0, unit="deg/s",
      description="yaw rate limit of the reference generator")


def _declare_failsafes_sim(d: Callable, c: _Inputs) -> None:
    """Declare geofence, offboard and data-link failsafes, and the simulation knobs."""
    # ---- geofence (fence plan = MAV_MISSION_TYPE_FENCE; see fahex_sitl.sitl.autopilot.geofence)
    d("GF_ACTION", INT32, 2, min=0, max=5,
      description="geofence breach action: 0 none, 1 warning, 2 Hold, 3 Return, 4 Terminate, 5 Land (PX4 default 2)")
    d("GF_MAX_HOR_DIST", REAL32, 0.0, min=0.0, max=10000.0, unit="m",
      description="geofence: max horizontal distance from home (0: off)")
    d("GF_MAX_VER_DIST", REAL32, 0.0, min=0.0, max=10000.0, unit="m",
      description="geofence: max height above home (0: off)")
    # ---- offboard and data-link failsafes
    d("COM_OF_LOSS_T", REAL32, 1.0, min=0.2, max=60.0, unit="s",
      description="offboard setpoint loss timeout (wall clock), then Hold")
    d("NAV_DLL_ACT", INT32, 0, min=0, max=3,
      description="GCS link-loss action: 0 disabled, 1 Hold, 2 Return, 3 Land")
    d("COM_DL_LOSS_T", INT32, 10, min=1, max=300, unit="s",
      description="GCS heartbeat loss timeout (wall clock)")
    # ---- simulation knobs (ArduPilot SITL names and meaning)
    d("SIM_SPEEDUP", REAL32, float(c.speedup), min=0.0, max=1000.0, unit="",
      description="simulated seconds per wall second (0: as fast as possible)")
    d("SIM_WIND_SPD", REAL32, 0.0, min=0.0, max=30.0, unit="m/s", description="mean wind speed")
    d("SIM_WIND_DIR", REAL32, 0.0, min=-360.0, max=360.0, unit="deg", description="direction the wind comes from")
    d("SIM_WIND_TURB", REAL32, 0.0, min=0.0, max=10.0, unit="m/s", description="turbulence standard deviation")
    d("SIM_WIND_TC", REAL32, 2.0, min=0.05, max=60.0, unit="s", description="turbulence correlation time")
    d("SIM_ENGINE_FAIL", INT32, 0, min=0, max=63, description="bitmask of failed rotors (bit 0 = rotor 1)")
    d("SIM_ENGINE_MUL", REAL32, 0.0, min=0.0, max=1.0, unit="",
      description="thrust multiplier of the rotors in SIM_ENGINE_FAIL")
    d("SYS_FAILURE_EN", INT32, 0, min=0, max=1, description="1: accept MAV_CMD_INJECT_FAILURE (PX4)")


def _declare_vehicle(d: Callable, c: _Inputs) -> None:
    """Declare the fully actuated vehicle and its controllers."""
    # ---- vehicle and controller (fully actuated specifics)
    d("FAH_FLAT_LIM", REAL32, float(c.flat_limit), min=0.0, max=2.4, unit="N",
      description="lateral force used before banking (force-first split)")
    d("FAH_LATERAL", INT32, 0, min=0, max=1, description="0 force-first lateral split, 1 paper's raw outputs")
    d("FAH_MASS", REAL32, float(c.vehicle.mass), unit="kg", description="vehicle mass", on_change=_RO)
    d("FAH_TILT", REAL32, float(c.vehicle.geometry.tilt_deg), unit="deg", description="rotor cant", on_change=_RO)
    d("FAH_CTL_HZ", REAL32, float(c.control_hz), unit="Hz", description="control rate", on_change=_RO)
    d("FAH_PHYS_HZ", REAL32, float(c.physics_hz), unit="Hz", description="physics rate", on_change=_RO)
    d("FAH_CTL_SRC", INT32, CONTROLLER_SOURCES[c.controller_source],
      description="controllers: 0 shipped H-inf, 1 --controllers directory",
      on_change=_RO)


def build_param_store(vehicle: VehicleConfig, *, sysid: int, speedup: float, control_hz: float,
                      physics_hz: float, controller_source: str = "shipped",
                      max_accel: float = EngineOptions.max_accel,
                      max_tilt_deg: float = EngineOptions.max_tilt_deg,
                      max_yaw_rate_deg: float = EngineOptions.max_yaw_rate_deg,
                      flat_limit: float = EngineOptions.flat_limit) -> ParamStore:
    """Declare every parameter of the SITL.

    Parameters
    ----------
    vehicle : the simulated vehicle (its limits bound the speed parameters; mass and tilt are published read-only).
    sysid : our MAVLink system id (``MAV_SYS_ID``, read-only: set it with ``--instance``).
    speedup : initial ``SIM_SPEEDUP`` (0: as fast as possible).
    control_hz, physics_hz : published read-only (``FAH_CTL_HZ``, ``FAH_PHYS_HZ``).
    controller_source : key of :data:`CONTROLLER_SOURCES`.
    max_accel, max_tilt_deg, max_yaw_rate_deg, flat_limit : the cascade settings (their defaults are
        :class:`~fahex_sitl.sim.options.EngineOptions`').
    """
    eff = effectiveness_matrix(vehicle)
    hover_thrust = float(vehicle.mass * vehicle.gravity / -(eff[2] * vehicle.f_max).sum())
    c = _Inputs(vehicle, vehicle.limits, hover_thrust, sysid, speedup, control_hz, physics_hz, controller_source,
                max_accel, max_tilt_deg, max_yaw_rate_deg, flat_limit)
    s = ParamStore()
    for declare in (_declare_identity, _declare_manual, _declare_orbit_battery, _declare_flight,
                    _declare_failsafes_sim, _declare_vehicle):
        declare(s.declare, c)
    assert all(math.isfinite(float(s.get(n))) for n in s.names)
    return s
