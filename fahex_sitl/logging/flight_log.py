"""Flight logs: one PX4 ULog file per arm → disarm, as PX4's logger writes them with ``SDLOG_MODE`` 0
(docs/mavlink.md, "Flight logs").

Files go to ``LOG_DIR/YYYY-MM-DD/HH_MM_SS.ulg`` (UTC time of arming), PX4's layout. The topics carry PX4's names
and field names where PX4 has the topic, logged at the intervals of PX4's default logger profile (bounded by the
autopilot's update rate, ``AUTOPILOT_HZ`` of the daemon, 25 Hz of simulated time):

=====================================  =========  =========================================================
topic                                  interval   what
=====================================  =========  =========================================================
vehicle_attitude                       50 ms      quaternion ``q`` (body FRD → NED)
vehicle_angular_velocity               20 ms      body rates ``xyz``
vehicle_attitude_setpoint              50 ms      ``q_d`` (roll/pitch the cascade commands, reference yaw),
                                                  ``thrust_body`` (demanded body force / total maximum thrust)
vehicle_local_position                 100 ms     position, velocity, heading, reference point
vehicle_local_position_setpoint        100 ms     the reference position, velocity and yaw of the cascade
vehicle_global_position                200 ms     latitude, longitude, altitude
vehicle_gps_position                   100 ms     the simulated GPS (fix type, UTC time)
actuator_motors                        100 ms     rotor thrust / maximum thrust (0..1, unused outputs NaN)
actuator_outputs                       100 ms     the PWM SERVO_OUTPUT_RAW reports
vehicle_thrust_setpoint,               20 ms      demanded body force and torque (N, N m: this vehicle's
vehicle_torque_setpoint                           allocation works in physical units)
battery_status                         200 ms     voltage, current, discharged mAh, remaining
vehicle_status                         on change  arming state, PX4 ``nav_state``, failsafe (and every 1 s)
vehicle_land_detected                  on change  landed (and every 1 s)
rotor_status (this vehicle's own)      100 ms     thrust (N) and speed (rad/s) of the six rotors, health
payload_status (this vehicle's own)    100 ms     cable payload: attached, cable length, tension, direction
=====================================  =========  =========================================================

Timestamps are simulated microseconds since the start of the simulation (PX4 SITL's lockstep clock). The file
carries the parameters at arming (``P``), PX4's information keys (``sys_name``, ``ver_sw``, ``time_ref_utc``, ...)
and every broadcast STATUSTEXT as a logged string (``L``). Only :mod:`fahex_sitl.sitl.daemon` drives this module.
"""

from __future__ import annotations

import math
import time
from datetime import datetime, timezone
from pathlib import Path

from ..control import layout as CL
from ..model import layout as L
from ..model.dynamics import winch
from ..model.rotation import euler_to_quat
from . import ulog

__all__ = ["FlightLogger", "NAV_STATE", "TOPICS", "log_path_for"]

#: PX4 ``vehicle_status.nav_state`` per flight-mode name (``NAVIGATION_STATE_*``).
NAV_STATE = {"MANUAL": 0, "ALTCTL": 1, "ALTITUDE": 1, "POSITION": 2, "POSCTL": 2, "MISSION": 3, "HOLD": 4,
             "RTL": 5, "ACRO": 10, "OFFBOARD": 14, "STABILIZED": 15, "TAKEOFF": 17, "LAND": 18,
             "FOLLOW_TARGET": 19, "ORBIT": 21}

_F3 = "float[3]"
#: name -> (interval s (0: on change), fields)
TOPICS: dict[str, tuple[float, list[tuple[str, str]]]] = {
    "vehicle_attitude": (0.05, [("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"), ("float[4]", "q")]),
    "vehicle_angular_velocity": (0.02, [("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"),
                                        (_F3, "xyz")]),
    "vehicle_attitude_setpoint": (0.05, [("uint64_t", "timestamp"), ("float[4]", "q_d"), (_F3, "thrust_body"),
                                         ("float", "yaw_sp_move_rate")]),
    "vehicle_local_position": (0.1, [
        ("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"), ("float", "x"), ("float", "y"), ("float", "z"),
        ("float", "vx"), ("float", "vy"), ("float", "vz"), ("float", "heading"), ("double", "ref_lat"),
        ("double", "ref_lon"), ("float", "ref_alt"), ("bool", "xy_valid"), ("bool", "z_valid"),
        ("bool", "v_xy_valid"), ("bool", "v_z_valid"), ("bool", "xy_global"), ("bool", "z_global")]),
    "vehicle_local_position_setpoint": (0.1, [
        ("uint64_t", "timestamp"), ("float", "x"), ("float", "y"), ("float", "z"), ("float", "yaw"),
        ("float", "yawspeed"), ("float", "vx"), ("float", "vy"), ("float", "vz"), (_F3, "acceleration"),
        (_F3, "thrust")]),
    "vehicle_global_position": (0.2, [("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"),
                                      ("double", "lat"), ("double", "lon"), ("float", "alt"),
                                      ("bool", "lat_lon_valid"), ("bool", "alt_valid")]),
    "vehicle_gps_position": (0.1, [
        ("uint64_t", "timestamp"), ("uint64_t", "time_utc_usec"), ("double", "latitude_deg"),
        ("double", "longitude_deg"), ("double", "altitude_msl_m"), ("float", "eph"), ("float", "epv"),
        ("float", "vel_n_m_s"), ("float", "vel_e_m_s"), ("float", "vel_d_m_s"), ("float", "vel_m_s"),
        ("uint8_t", "fix_type"), ("uint8_t", "satellites_used")]),
    "actuator_motors": (0.1, [("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"),
                              ("uint16_t", "reversible_flags"), ("float[12]", "control")]),
    "actuator_outputs": (0.1, [("uint64_t", "timestamp"), ("uint32_t", "noutputs"), ("float[16]", "output")]),
    "vehicle_thrust_setpoint": (0.02, [("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"),
                                       (_F3, "xyz")]),
    "vehicle_torque_setpoint": (0.02, [("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"),
                                       (_F3, "xyz")]),
    "battery_status": (0.2, [("uint64_t", "timestamp"), ("float", "voltage_v"), ("float", "current_a"),
                             ("float", "discharged_mah"), ("float", "remaining"), ("bool", "connected")]),
    "vehicle_status": (0.0, [("uint64_t", "timestamp"), ("uint64_t", "armed_time"), ("uint8_t", "arming_state"),
                             ("uint8_t", "nav_state"), ("uint8_t", "vehicle_type"), ("bool", "failsafe")]),
    "vehicle_land_detected": (0.0, [("uint64_t", "timestamp"), ("bool", "landed"), ("bool", "maybe_landed"),
                                    ("bool", "ground_contact")]),
    "rotor_status": (0.1, [("uint64_t", "timestamp"), ("float[6]", "thrust_n"), ("float[6]", "speed_rad_s"),
                           ("float[6]", "health")]),
    "payload_status": (0.1, [("uint64_t", "timestamp"), ("bool", "attached"), ("float", "cable_length_m"),
                             ("float", "tension_n"), (_F3, "cable_direction"), (_F3, "payload_position")]),
}
_ON_CHANGE_KEEPALIVE_S = 1.0
_NAN12 = [math.nan] * 12
_ZERO6 = [0.0] * 6


def log_path_for(log_dir: Path, unix_s: float) -> Path:
    """PX4's name of a log started at ``unix_s``: ``LOG_DIR/YYYY-MM-DD/HH_MM_SS.ulg`` (UTC; ``_1``, ``_2`` ... when
    that second is taken)."""
    t = datetime.fromtimestamp(unix_s, tz=timezone.utc)
    day = Path(log_dir) / t.strftime("%Y-%m-%d")
    base = t.strftime("%H_%M_%S")
    path, n = day / f"{base}.ulg", 0
    while path.exists():
        n += 1
        path = day / f"{base}_{n}.ulg"
    return path


class FlightLogger:
    """Writes a ULog of every armed period of an :class:`~fahex_sitl.sitl.vehicle_logic.Autopilot`.

    Parameters
    ----------
    autopilot : the vehicle (its ``state``, ``loop``, ``battery``, ``mode``, ``armed``).
    params : the parameter store (logged at arming; ``SDLOG_MODE`` -1 turns logging off, as in PX4).
    log_dir : where the logs go.
    unix_time : the UTC clock (seconds; tests pass a fake).
    sw_version : the ``ver_sw_release`` info (PX4's packed version).
    sysid : the vehicle's MAVLink system id (in ``sys_uuid``).
    announce : called with a line for the console when a log starts or fails (PX4's ``[logger]`` lines).
    """

    def __init__(self, autopilot, params, log_dir: str | Path, *, unix_time=time.time, sw_version: int = 0,
                 sysid: int = 1, announce=None):
        self.ap = autopilot
        self.announce = announce
        self.sysid = int(sysid)
        self.params = params
        self.log_dir = Path(log_dir)
        self.unix_time = unix_time
        self.sw_version = int(sw_version)
        self._w: ulog.ULogWriter | None = None
        self._topics: dict[str, ulog.Topic] = {}
        self._sched: list[list] = []
        self._t0_unix = 0.0
        self._t0_sim = 0.0
        self._armed_at_us = 0
        self.path: Path | None = None
        self._gave_up = False        # a write failed: no new log before the next arming
        self._closing = False        # disarmed: the log ends at the next update (after the disarm's messages)
        self._pending: list[tuple[int, str, float]] = []   # STATUSTEXT while no log is open (the arming's)
        self.finished: list[Path] = []
        self.errors = 0

    @property
    def active(self) -> bool:
        return self._w is not None

    def enabled(self) -> bool:
        return "SDLOG_MODE" not in self.params or int(self.params["SDLOG_MODE"]) >= 0

    # ---- life cycle ----------------------------------------------------------------------------------------------
    def update(self, t_sim: float) -> None:
        """After an autopilot update: start a log on arming, sample the topics that are due, end it on disarming (at
        the next update, so that the messages sent with the disarm are in it)."""
        try:
            if self._closing:
                self.close()
            armed = bool(self.ap.armed)
            if not armed:
                self._gave_up = False
            if armed and self._w is None and not self._gave_up and self.enabled():
                self._open(t_sim)
            if self._w is not None:
                self._sample(t_sim)
                self._closing = not armed
        except OSError as err:     # a full disk or a removed directory must not stop the vehicle: this log stops
            self.errors += 1
            self._abandon()
            self._gave_up = True       # until the next arming
            if self.announce is not None:
                self.announce(f"[logger] cannot write the log: {err.strerror or err}")

    def _open(self, t_sim: float) -> None:
        now = float(self.unix_time())
        path = log_path_for(self.log_dir, now)
        path.parent.mkdir(parents=True, exist_ok=True)
        w = ulog.ULogWriter(path, int(t_sim * 1e6))
        self._topics = {name: w.add_topic(name, fields) for name, (_iv, fields) in TOPICS.items()}
        for key, value in (("sys_name", "PX4"), ("ver_hw", "FAHEX_SITL"), ("ver_sw", "fahex_sitl"),
                           ("sys_os_name", "Linux"), ("sys_toolchain", "CPython"),
                           ("sys_uuid", f"fahex_sitl_{self.sysid}"),
                           ("sys_mcu", "simulation (fahex_sitl)")):
            w.add_info(key, value)
        w.add_info("ver_sw_release", self.sw_version, "uint32_t")
        # PX4's data-format version 2: vehicle_gps_position carries latitude_deg etc. (what Flight Review expects)
        w.add_info("ver_data_format", 2, "uint32_t")
        # time_ref_utc: UTC offset of the local time (s); 0 = the timestamps' UTC is time_utc_usec
        w.add_info("time_ref_utc", 0, "int32_t")
        for name in self.params:
            value = self.params[name]
            w.add_param(name, value, isinstance(value, int) and not isinstance(value, bool))
        self._w, self.path = w, path
        self._t0_unix, self._t0_sim = now, t_sim
        self._armed_at_us = int(t_sim * 1e6)
        self._sched = [[-math.inf, interval, getattr(self, "_v_" + name), self._topics[name], None]
                       for name, (interval, _fields) in TOPICS.items()]
        w.log("INFO", f"[logger] {path.parent.name}/{path.name}", self._armed_at_us)
        for severity, text, t in self._pending:    # what was said while arming (the command came first)
            if t >= t_sim - 1.0:
                w.log(severity, text, self._armed_at_us)
        self._pending = []
        if self.announce is not None:
            self.announce(f"[logger] {path}")

    def close(self) -> None:
        """End the current log (disarm, or the daemon stops while armed)."""
        if self._w is None:
            return
        try:
            self._w.close()
            self.finished.append(self.path)
        except OSError:
            self.errors += 1
        self._w, self._closing = None, False

    def _abandon(self) -> None:
        if self._w is not None:
            try:
                self._w.close()
            except OSError:
                pass
        self._w, self._closing = None, False

    def outputs(self, outs, t_sim: float) -> None:
        """What the vehicle is about to send, ``(link, message)``: every broadcast STATUSTEXT goes into the log; once
        disarmed, the log ends here, before any client can hear of the disarm (and list the log)."""
        for link, msg in outs:
            if link is None and msg.get_type() == "STATUSTEXT":
                text = msg.text.decode("utf-8", "replace") if isinstance(msg.text, bytes) else str(msg.text)
                if self._w is None:
                    self._pending = self._pending[-7:] + [(int(msg.severity), text.rstrip("\0"), t_sim)]
                else:
                    self.statustext(int(msg.severity), text.rstrip("\0"), t_sim)
        if self._w is not None and not self.ap.armed:
            try:
                self._sample(t_sim)      # the on-change topics record the disarm
            except OSError:
                self.errors += 1
            self.close()

    def flush(self) -> None:
        """Put what is buffered into the file (before the log is listed or read while it is being written)."""
        if self._w is not None:
            try:
                self._w.flush()
            except OSError:
                self.errors += 1

    def statustext(self, severity: int, text: str, t_sim: float) -> None:
        """A broadcast STATUSTEXT, logged as PX4 logs its console messages."""
        if self._w is not None:
            try:
                self._w.log(int(severity), text, int(t_sim * 1e6))
            except OSError:
                self.errors += 1
                self._abandon()

    # ---- sampling --------------------------------------------------------------------------------------------------
    def _sample(self, t_sim: float) -> None:
        """Write the topics that are due: periodic ones at their interval (accumulated, so the mean rate is exact on
        the update grid), on-change ones when their values (after the timestamp) change, and every second."""
        ts = int(t_sim * 1e6)
        ap = self.ap
        st = ap.state
        due = []                           # written together: one file write per sample
        for entry in self._sched:          # [next, interval, values function, topic, last values]
            if entry[1] > 0.0:
                if t_sim < entry[0]:
                    continue
                nxt = entry[0] + entry[1]
                entry[0] = nxt if nxt > t_sim else t_sim + entry[1]
                due.append((entry[3], entry[2](ts, ap, st)))
                continue
            values = entry[2](ts, ap, st)
            key = values[1:]
            if key != entry[4] or t_sim >= entry[0]:
                entry[4] = key
                entry[0] = t_sim + _ON_CHANGE_KEEPALIVE_S
                due.append((entry[3], values))
        if due:
            self._w.write_records(due)

    def _v_vehicle_attitude(self, ts, ap, st):
        return [ts, ts, *st.q_nb]

    def _v_vehicle_angular_velocity(self, ts, ap, st):
        return [ts, ts, *st.omega_b.tolist()]

    def _v_vehicle_attitude_setpoint(self, ts, ap, st):
        out = ap.loop.out.tolist()
        q = euler_to_quat(out[CL.O_ATT_REF], out[CL.O_ATT_REF + 1], out[CL.O_REF_YAW])
        k = 1.0 / (6.0 * ap.loop.vehicle.f_max)
        fx, fy, fz = out[CL.O_WRENCH:CL.O_WRENCH + 3]
        return [ts, *q, fx * k, fy * k, fz * k, 0.0]

    def _v_vehicle_local_position(self, ts, ap, st):
        o = ap.frame.origin
        p, v = st.pos_ned.tolist(), st.vel_ned.tolist()
        ok = not ap.gps_failed
        return [ts, ts, *p, *v, st.yaw, o.lat_deg, o.lon_deg, o.alt_m, ok, True, ok, True, True, True]

    def _v_vehicle_local_position_setpoint(self, ts, ap, st):
        out = ap.loop.out.tolist()
        v = ap.loop.cst[CL.S_REF_VEL:CL.S_REF_VEL + 3].tolist()
        k = 1.0 / (6.0 * ap.loop.vehicle.f_max)
        fx, fy, fz = out[CL.O_WRENCH:CL.O_WRENCH + 3]
        return [ts, *out[CL.O_REF_POS:CL.O_REF_POS + 3], out[CL.O_REF_YAW], math.nan, *v, math.nan, math.nan,
                math.nan, fx * k, fy * k, fz * k]

    def _v_vehicle_global_position(self, ts, ap, st):
        lat, lon, alt = ap.frame.to_geo(st.pos_ned)
        return [ts, ts, lat, lon, alt, True, True]

    def _v_vehicle_gps_position(self, ts, ap, st):
        lat, lon, alt = ap.frame.to_geo(st.pos_ned)
        v = st.vel_ned.tolist()
        utc = int((self._t0_unix + (ts * 1e-6 - self._t0_sim)) * 1e6)
        fix = 0 if ap.gps_failed else 3
        return [ts, utc, lat, lon, alt, 0.7, 1.0, *v, math.hypot(v[0], v[1]), fix, 0 if ap.gps_failed else 12]

    def _v_actuator_motors(self, ts, ap, st):
        if not ap.armed:
            return [ts, ts, 0, *_ZERO6, *_NAN12[6:]]
        k = 1.0 / ap.loop.vehicle.f_max
        u = [min(max(f * k, 0.0), 1.0) for f in st.rotor_thrust.tolist()]
        return [ts, ts, 0, *u, *_NAN12[6:]]

    def _v_actuator_outputs(self, ts, ap, st):
        if ap.armed:
            k = 1000.0 / ap.loop.vehicle.rotors.omega_max
            pwm = [1000.0 + min(max(w * k, 0.0), 1000.0) for w in st.rotor_speed.tolist()]
        else:
            pwm = [900.0] * 6
        return [ts, 6, *pwm, *_ZERO6, 0.0, 0.0, 0.0, 0.0]

    def _v_vehicle_thrust_setpoint(self, ts, ap, st):
        return [ts, ts, *ap.loop.out[CL.O_WRENCH:CL.O_WRENCH + 3].tolist()]

    def _v_vehicle_torque_setpoint(self, ts, ap, st):
        return [ts, ts, *ap.loop.out[CL.O_WRENCH + 3:CL.O_WRENCH + 6].tolist()]

    def _v_battery_status(self, ts, ap, st):
        b = ap.battery
        return [ts, b.voltage, b.current_a, b.consumed_mah, b.remaining, True]

    def _v_vehicle_status(self, ts, ap, st):
        nav = NAV_STATE.get(ap.mode.name, 4)
        return [ts, self._armed_at_us if ap.armed else 0, 2 if ap.armed else 1, nav, 2, bool(ap.failsafe)]

    def _v_vehicle_land_detected(self, ts, ap, st):
        landed = not ap.airborne
        return [ts, landed, landed, bool(st.on_ground)]

    def _v_rotor_status(self, ts, ap, st):
        return [ts, *st.rotor_thrust.tolist(), *st.rotor_speed.tolist(), *ap.loop.health.tolist()]

    def _v_payload_status(self, ts, ap, st):
        loop = ap.loop
        p, y = loop.p, loop.y
        attached = bool(p[L.P_PAY_ON] > 0.5)
        if not attached:
            return [ts, False, 0.0, 0.0, 0.0, 0.0, 0.0, math.nan, math.nan, math.nan]
        length = float(winch(ts * 1e-6, p)[0])
        q = y[L.CABLE_Q].tolist()
        pos = [float(a) + length * b for a, b in zip(st.pos_ned.tolist(), q)]
        tension = float(loop.diag[L.DG_TENSION])
        return [ts, True, length, tension, *q, *pos]
