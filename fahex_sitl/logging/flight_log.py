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
and every text the vehicle broadcast (its STATUSTEXT, as the vehicle announced it) as a logged string (``L``). Only
:mod:`fahex_sitl.sitl.process.daemon` drives this module.
"""

from __future__ import annotations

import math
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from ..control import layout as CL
from ..mavlink.messages import StatusText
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
#: samples buffered before they are packed and written (~5 s of flight at 25 Hz, what the 64 KiB file buffer held
#: before; a flush or a log string writes them sooner)
_ROWS_PER_WRITE = 128
_KEY_STRIDE = 32                   # a record's place in the file: sample row * _KEY_STRIDE + topic index

# Columns of one sample row (FlightLogger._sample): simulated time, then what the topics are made of
_C_T, _C_TS, _C_Q, _C_OMEGA, _C_POS, _C_VEL, _C_YAW, _C_THRUST, _C_SPEED = 0, 1, 2, 6, 9, 12, 15, 16, 22
_C_OUT = 28                        # loop.out[O_WRENCH .. O_REF_YAW]
_C_FORCE = _C_OUT
_C_TORQUE = _C_OUT + 3
_C_ATT_REF = _C_OUT + CL.O_ATT_REF - CL.O_WRENCH
_C_REF_POS = _C_OUT + CL.O_REF_POS - CL.O_WRENCH
_C_REF_YAW = _C_OUT + CL.O_REF_YAW - CL.O_WRENCH
_C_REF_VEL = _C_REF_YAW + 1
_C_HEALTH = _C_REF_VEL + 3
_C_BATT = _C_HEALTH + 6            # voltage, current, discharged mAh, remaining
_C_ARMED = _C_BATT + 4
_C_GPS_FAILED = _C_ARMED + 1
_C_PAY_ON, _C_CABLE_LEN, _C_CABLE_Q, _C_TENSION = _C_GPS_FAILED + 1, _C_GPS_FAILED + 2, _C_GPS_FAILED + 3, \
    _C_GPS_FAILED + 6
_N_COLUMNS = _C_TENSION + 1
_NO_CABLE = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]   # pay_on, length, direction (3), tension
#: periodic topics that are (timestamp, timestamp_sample, one vector of the sample row): (first column, width)
_STAMPED_VECTORS = {"vehicle_attitude": (_C_Q, 4), "vehicle_angular_velocity": (_C_OMEGA, 3),
                    "vehicle_thrust_setpoint": (_C_FORCE, 3), "vehicle_torque_setpoint": (_C_TORQUE, 3)}


def _stamped_vector(first: int, width: int):
    """The columns of a :data:`_STAMPED_VECTORS` topic from a block of sample rows."""
    def columns(a):
        ts = a[:, _C_TS]
        return [ts, ts, a[:, first:first + width]]
    return columns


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
    """Writes a ULog of every armed period of an :class:`~fahex_sitl.sitl.autopilot.Autopilot`.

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
        self._periodic: list[list] = []    # [next due, interval, columns function, topic, topic index]
        self._on_change: list[list] = []   # [next keep-alive, last values, topic, topic index]
        self._rows: list[list] = []        # samples not yet written (_C_* columns)
        self._changed: list[tuple[int, bytes]] = []   # on-change records not yet written: (key, record)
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
        self._periodic, self._on_change, self._rows, self._changed = [], [], [], []
        for k, (name, (interval, _fields)) in enumerate(TOPICS.items()):
            if interval > 0.0:
                columns = (_stamped_vector(*_STAMPED_VECTORS[name]) if name in _STAMPED_VECTORS
                           else getattr(self, "_c_" + name))
                self._periodic.append([-math.inf, interval, columns, self._topics[name], k])
            else:
                self._on_change.append([-math.inf, None, self._topics[name], k])
        f_max = self.ap.loop.vehicle.f_max
        self._k_body, self._k_rotor = 1.0 / (6.0 * f_max), 1.0 / f_max     # thrust as a fraction of the maximum
        self._k_pwm = 1000.0 / self.ap.loop.vehicle.rotors.omega_max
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
            self._drain()
            self._w.close()
            self.finished.append(self.path)
        except OSError:
            self.errors += 1
        self._w, self._closing = None, False

    def _abandon(self) -> None:
        self._rows, self._changed = [], []
        if self._w is not None:
            try:
                self._w.close()
            except OSError:
                pass
        self._w, self._closing = None, False

    def before_send(self, said, t_sim: float) -> None:
        """Called before the vehicle sends a batch, with what it announced in it (typed events: each
        :class:`~fahex_sitl.mavlink.messages.StatusText` goes into the log); once disarmed, the log ends here, before
        any client can hear of the disarm (and list the log)."""
        for ev in said:
            if isinstance(ev, StatusText):
                if self._w is None:
                    self._pending = self._pending[-7:] + [(int(ev.severity), ev.text, t_sim)]
                else:
                    self.statustext(int(ev.severity), ev.text, t_sim)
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
                self._drain()
                self._w.flush()
            except OSError:
                self.errors += 1

    def statustext(self, severity: int, text: str, t_sim: float) -> None:
        """A broadcast STATUSTEXT, logged as PX4 logs its console messages."""
        if self._w is not None:
            try:
                self._drain()          # the samples before it come before it
                self._w.log(int(severity), text, int(t_sim * 1e6))
            except OSError:
                self.errors += 1
                self._abandon()

    # ---- sampling --------------------------------------------------------------------------------------------------
    def _sample(self, t_sim: float) -> None:
        """Record one sample of the vehicle (one row, see ``_C_*``); the on-change topics are decided here, when
        their values (after the timestamp) change, and every second. The periodic topics are packed from the rows
        in :meth:`_drain`, many samples per numpy call instead of one Python call per record."""
        ts = int(t_sim * 1e6)
        ap = self.ap
        st = ap.state
        loop = ap.loop
        out = loop.out.tolist()
        armed = bool(ap.armed)
        b = ap.battery
        p = loop.p
        if p[L.P_PAY_ON] > 0.5:
            cable = [1.0, float(winch(ts * 1e-6, p)[0]), *loop.y[L.CABLE_Q].tolist(), float(loop.diag[L.DG_TENSION])]
        else:
            cable = _NO_CABLE
        self._rows.append([t_sim, ts, *st.q_nb, *st.omega_b.tolist(), *st.pos_ned.tolist(), *st.vel_ned.tolist(),
                           st.yaw, *st.rotor_thrust.tolist(), *st.rotor_speed.tolist(),
                           *out[CL.O_WRENCH:CL.O_REF_YAW + 1], *loop.cst[CL.S_REF_VEL:CL.S_REF_VEL + 3].tolist(),
                           *loop.health.tolist(), b.voltage, b.current_a, b.consumed_mah, b.remaining,
                           armed, bool(ap.gps_failed), *cable])
        row = len(self._rows) - 1
        landed = not ap.airborne
        status, land = self._on_change     # TOPICS order: vehicle_status, vehicle_land_detected
        for entry, values in ((status, (ts, self._armed_at_us if armed else 0, 2 if armed else 1,
                                        NAV_STATE.get(ap.mode.name, 4), 2, bool(ap.failsafe))),
                              (land, (ts, landed, landed, bool(st.on_ground)))):
            key = values[1:]
            if key != entry[1] or t_sim >= entry[0]:
                entry[0], entry[1] = t_sim + _ON_CHANGE_KEEPALIVE_S, key
                topic = entry[2]
                self._changed.append((row * _KEY_STRIDE + entry[3], topic.packer.pack(*topic.header, *values)))
        if len(self._rows) >= _ROWS_PER_WRITE:
            self._drain()

    def _drain(self) -> None:
        """Write what the buffered samples owe: every topic due at each sample, in the order of the samples (and,
        within one, of :data:`TOPICS`), as one file write."""
        if not self._rows or self._w is None:
            self._rows, self._changed = [], []
            return
        a = np.array(self._rows, dtype=np.float64)
        blobs, keys, sizes = [], [], []
        for entry in self._periodic:       # [next, interval, columns function, topic, topic index]
            idx = _due_rows(entry, a[:, _C_T])
            if idx.size:
                topic = entry[3]
                blobs.append(topic.records(entry[2](a[idx])).tobytes())
                keys.append(idx * _KEY_STRIDE + entry[4])
                sizes.append(np.full(idx.size, topic.packer.size))
        for key, data in self._changed:
            blobs.append(data)
            keys.append(np.array([key]))
            sizes.append(np.array([len(data)]))
        self._rows, self._changed = [], []
        if blobs:
            self._w.write_raw(_interleave(b"".join(blobs), np.concatenate(keys), np.concatenate(sizes)))

    # the periodic topics' columns, from a block of sample rows ``a`` (field order of TOPICS)
    def _c_vehicle_attitude_setpoint(self, a):
        q = np.array([euler_to_quat(r[_C_ATT_REF], r[_C_ATT_REF + 1], r[_C_REF_YAW]) for r in a.tolist()])
        return [a[:, _C_TS], q, a[:, _C_FORCE:_C_FORCE + 3] * self._k_body, 0.0]

    def _c_vehicle_local_position(self, a):
        ts, o, ok = a[:, _C_TS], self.ap.frame.origin, a[:, _C_GPS_FAILED] < 0.5
        return [ts, ts, a[:, _C_POS], a[:, _C_POS + 1], a[:, _C_POS + 2], a[:, _C_VEL], a[:, _C_VEL + 1],
                a[:, _C_VEL + 2], a[:, _C_YAW], o.lat_deg, o.lon_deg, o.alt_m, ok, True, ok, True, True, True]

    def _c_vehicle_local_position_setpoint(self, a):
        nan = math.nan
        return [a[:, _C_TS], a[:, _C_REF_POS], a[:, _C_REF_POS + 1], a[:, _C_REF_POS + 2], a[:, _C_REF_YAW], nan,
                a[:, _C_REF_VEL], a[:, _C_REF_VEL + 1], a[:, _C_REF_VEL + 2], nan,
                a[:, _C_FORCE:_C_FORCE + 3] * self._k_body]

    def _geo(self, a):
        to_geo = self.ap.frame.to_geo
        return np.array([to_geo(r) for r in a[:, _C_POS:_C_POS + 3].tolist()]).reshape(-1, 3)

    def _c_vehicle_global_position(self, a):
        ts, g = a[:, _C_TS], self._geo(a)
        return [ts, ts, g[:, 0], g[:, 1], g[:, 2], True, True]

    def _c_vehicle_gps_position(self, a):
        ts, g, ok = a[:, _C_TS], self._geo(a), a[:, _C_GPS_FAILED] < 0.5
        utc = ((self._t0_unix + (ts * 1e-6 - self._t0_sim)) * 1e6).astype(np.int64)   # int(): toward zero
        vn, ve = a[:, _C_VEL], a[:, _C_VEL + 1]
        return [ts, utc, g[:, 0], g[:, 1], g[:, 2], 0.7, 1.0, vn, ve, a[:, _C_VEL + 2], np.hypot(vn, ve),
                np.where(ok, 3, 0), np.where(ok, 12, 0)]

    def _c_actuator_motors(self, a):
        ts, armed = a[:, _C_TS], a[:, _C_ARMED:_C_ARMED + 1] > 0.5
        u = np.where(armed, np.clip(a[:, _C_THRUST:_C_THRUST + 6] * self._k_rotor, 0.0, 1.0), 0.0)
        return [ts, ts, 0, np.hstack([u, np.full((len(a), 6), math.nan)])]

    def _c_actuator_outputs(self, a):
        armed = a[:, _C_ARMED:_C_ARMED + 1] > 0.5
        pwm = np.where(armed, 1000.0 + np.clip(a[:, _C_SPEED:_C_SPEED + 6] * self._k_pwm, 0.0, 1000.0), 900.0)
        return [a[:, _C_TS], 6, np.hstack([pwm, np.zeros((len(a), 10))])]

    def _c_battery_status(self, a):
        return [a[:, _C_TS], *a[:, _C_BATT:_C_BATT + 4].T, True]

    def _c_rotor_status(self, a):
        return [a[:, _C_TS], a[:, _C_THRUST:_C_THRUST + 6], a[:, _C_SPEED:_C_SPEED + 6],
                a[:, _C_HEALTH:_C_HEALTH + 6]]

    def _c_payload_status(self, a):
        on = a[:, _C_PAY_ON] > 0.5
        length, q = a[:, _C_CABLE_LEN], a[:, _C_CABLE_Q:_C_CABLE_Q + 3]
        pos = np.where(on[:, None], a[:, _C_POS:_C_POS + 3] + length[:, None] * q, math.nan)
        return [a[:, _C_TS], on, length, a[:, _C_TENSION], q, pos]


def _due_rows(entry: list, t: np.ndarray) -> np.ndarray:
    """The rows (sample times ``t``) at which a periodic topic is due: at its interval, accumulated (so the mean
    rate is exact on the update grid), never twice at one sample; ``entry[0]`` is its next due time."""
    nxt, interval = entry[0], entry[1]
    rows = []
    for i, ti in enumerate(t.tolist()):
        if ti >= nxt:
            rows.append(i)
            nxt += interval
            if nxt <= ti:
                nxt = ti + interval
    entry[0] = nxt
    return np.array(rows, dtype=np.int64)


def _interleave(data: bytes, keys: np.ndarray, sizes: np.ndarray) -> bytes:
    """The records of ``data`` (back to back, ``sizes`` bytes each) reordered by ``keys``."""
    order = np.argsort(keys, kind="stable")
    starts = np.cumsum(sizes) - sizes
    size_o = sizes[order]
    out_start = np.cumsum(size_o) - size_o
    idx = np.arange(int(size_o.sum())) + np.repeat(starts[order] - out_start, size_o)
    return np.frombuffer(data, dtype=np.uint8)[idx].tobytes()
