"""The vehicle's MAVLink side as a state machine: messages and the current wall time in, messages to send out.

:class:`MavlinkVehicle` owns no socket (:mod:`fahex_sitl.sitl.daemon` owns them). It presents an
:class:`~fahex_sitl.sitl.vehicle_logic.Autopilot` as a PX4 hexarotor (docs/mavlink.md, docs/vehicle.md §5): sysid N,
compid 1, ``MAV_AUTOPILOT_PX4``, ``MAV_TYPE_HEXAROTOR``, PX4 custom modes, PX4 mission semantics, bytewise parameters.

Links
    A vehicle serves several links (GCS, API, ``--listen``, ``--out``). Each link has its own telemetry schedule
    (``SET_MESSAGE_INTERVAL`` applies to the link it came on, as in PX4) and its own parameter stream; the mission
    plan, the parameters and the autopilot are shared. Output is a list of :class:`Out` ``(link, msg)``: ``link``
    None means "every link". A reply goes to the link the request came on; messages the mission server sends on its
    own (retries) go to the link its peer was last heard on; broadcasts (HEARTBEAT, STATUSTEXT, MISSION_CURRENT,
    MISSION_ITEM_REACHED, PARAM_VALUE changes) go everywhere.
Commands (COMMAND_LONG and COMMAND_INT, docs/mavlink.md)
    Each gets exactly one COMMAND_ACK addressed to the sender, at once. Implemented: COMPONENT_ARM_DISARM (force
    21196, QGC 2989), NAV_TAKEOFF, NAV_LAND, NAV_RETURN_TO_LAUNCH, MISSION_START, DO_SET_MODE (PX4 layout:
    p2 main, p3 sub), DO_REPOSITION, DO_CHANGE_SPEED, DO_SET_HOME, DO_SET_MISSION_CURRENT, SET_MESSAGE_INTERVAL,
    GET_MESSAGE_INTERVAL, REQUEST_MESSAGE, REQUEST_AUTOPILOT_CAPABILITIES, GET_HOME_POSITION, DO_ORBIT
    (:mod:`fahex_sitl.sitl.flight_mode_link`, with MANUAL_CONTROL and FOLLOW_TARGET); anything else is
    answered UNSUPPORTED at once. A refusal also sends a STATUSTEXT with the reason. Retries are idempotent: a
    COMMAND_LONG with ``confirmation > 0`` identical (sender, command, params) to one handled in the last
    :data:`DUPLICATE_WINDOW_S` seconds, or an identical COMMAND_INT within 1 s, is answered with the first ACK and not
    executed again (request-type commands are always served: the answer may have been lost).
    NAV_TAKEOFF param7 (docs/mavlink.md): NaN → MIS_TAKEOFF_ALT; COMMAND_INT with a relative frame → relative;
    a value above home's AMSL altitude → AMSL (PX4/QGC); otherwise relative (MAVProxy ``takeoff 10``), with a
    STATUSTEXT saying so.
SET_MODE message
    Decoded as PX4 ``custom_mode`` (main << 16 | sub << 24); never acknowledged (there is no ACK for it): the next
    HEARTBEAT shows the mode. An extra HEARTBEAT goes out at once on every mode or arming change.
Winch
    With a :class:`~fahex_sitl.sitl.winch.Winch` (``--payload``), commands addressed to compid 169 go to it and are
    answered from 169; its HEARTBEAT and WINCH_STATUS go out from 169 (docs/mavlink.md, "Winch").
Telemetry
    Per-link intervals (defaults :data:`DEFAULT_RATES_HZ`, plus the streams of
    :mod:`~fahex_sitl.sitl.telemetry_streams`, off until asked for), changed by SET_MESSAGE_INTERVAL (−1 off,
    0 default) and by
    the legacy REQUEST_DATA_STREAM (mapped to the message groups ArduPilot uses). Schedules run on the wall clock and
    accumulate (``next += interval``), so a rate is exact on average: after a short stall of the process (another
    program took the CPU) the late messages follow at once, one per loop iteration; after a long one (more than
    0.25 s and more than one interval behind) the debt is dropped instead of bursting.
Other
    TIMESYNC (tc1 = 0) is answered with our boot time in ns, PING requests (target 0) are echoed to the sender.
    Flight logs (LOG_*) and MAVFTP go to :attr:`MavlinkVehicle.file_services` (:mod:`.file_services`) when the
    daemon sets it; without it FILE_TRANSFER_PROTOCOL requests get a NAK (OpenFileRO: FileNotFound, others:
    UnknownCommand), so MAVProxy falls back to PARAM_REQUEST_LIST at once. Messages addressed to another system or
    component are ignored.
"""

from __future__ import annotations

import math
import struct
from collections import Counter
from dataclasses import dataclass
from typing import Any, Callable, NamedTuple

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from ..control import layout as CL
from ..mavlink.mission_server import MISSION_MODE_ACTIVE, MISSION_MODE_SUSPENDED, MissionServer, statustext_msg
from ..mavlink.param_server import ParamServer, ParamStore
from ..mission.items import INT32_MAX, Mission
from . import flight_mode_link
from .attitude_offboard import thrust_body_of
from .clock import BootClock
from .file_services import MESSAGES as FILE_MESSAGES
from .telemetry_streams import ON_REQUEST_RATES_HZ, StreamEncoder
from .winch import STATUS_RATE_HZ as WINCH_STATUS_HZ, WINCH_COMPID, Winch
from .vehicle_logic import (
    FORCE_ARM_MAGIC, FORCE_ARM_QGC, ArmedChanged, Autopilot, CurrentItem, Event, FlightMode, HomeChanged,
    ItemReached, LandedChanged, ModeChanged, StatusText, Verdict, base_mode_flags, mode_from_custom_mode,
    mode_from_px4, px4_custom_mode,
)

__all__ = ["Out", "MavlinkVehicle", "TelemetryScheduler", "DEFAULT_RATES_HZ", "CAPABILITIES",
           "FLIGHT_SW_VERSION", "DUPLICATE_WINDOW_S", "DATA_STREAM_GROUPS"]

M = mavlink
C = mavlink

#: What AUTOPILOT_VERSION advertises (docs/mavlink.md: MISSION_INT is mandatory for MAVSDK; FTP is the read-only
#: subset of mavlink/ftp_server.py).
CAPABILITIES = (C.MAV_PROTOCOL_CAPABILITY_MISSION_INT | C.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | C.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | C.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | C.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | C.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                | C.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | C.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE)   # fence plans upload, download and are enforced
#: PX4-style version 1.15.0, official release (QGC's PX4 plugin wants >= 1.4.1 and a non-zero value).
FLIGHT_SW_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 0xFF
DUPLICATE_WINDOW_S = 3.0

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

_MIN_INTERVAL_S = 0.002      # 500 Hz: the fastest a stream may be asked for
#: SYS_STATUS health bits cleared while a measurement group is failed
_SENSOR_HEALTH_BITS = {"rates": C.MAV_SYS_STATUS_SENSOR_3D_GYRO, "velocity": C.MAV_SYS_STATUS_SENSOR_3D_ACCEL,
                       "attitude": C.MAV_SYS_STATUS_SENSOR_3D_MAG | C.MAV_SYS_STATUS_AHRS,
                       "position": C.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE}

#: failure units of MAV_CMD_INJECT_FAILURE that corrupt a measurement group of the cascade
_SENSOR_FAILURE_GROUPS = {C.FAILURE_UNIT_SENSOR_GYRO: "rates", C.FAILURE_UNIT_SENSOR_ACCEL: "velocity",
                          C.FAILURE_UNIT_SENSOR_MAG: "attitude", C.FAILURE_UNIT_SENSOR_BARO: "position",
                          C.FAILURE_UNIT_SENSOR_GPS: "position"}

_SENSORS = (C.MAV_SYS_STATUS_SENSOR_3D_GYRO | C.MAV_SYS_STATUS_SENSOR_3D_ACCEL | C.MAV_SYS_STATUS_SENSOR_3D_MAG
            | C.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | C.MAV_SYS_STATUS_SENSOR_GPS | C.MAV_SYS_STATUS_AHRS
            | C.MAV_SYS_STATUS_SENSOR_BATTERY | C.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
            | C.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | C.MAV_SYS_STATUS_SENSOR_YAW_POSITION
            | C.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL | C.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
            | C.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)
_RELATIVE_FRAMES = frozenset({C.MAV_FRAME_GLOBAL_RELATIVE_ALT, C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                              C.MAV_FRAME_GLOBAL_TERRAIN_ALT, C.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT})
_GLOBAL_FRAMES = frozenset({C.MAV_FRAME_GLOBAL, C.MAV_FRAME_GLOBAL_INT}) | _RELATIVE_FRAMES
#: Commands that ask for data: always served, never answered from the duplicate cache.
_REQUEST_COMMANDS = frozenset({C.MAV_CMD_REQUEST_MESSAGE, C.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                               C.MAV_CMD_GET_HOME_POSITION, C.MAV_CMD_SET_MESSAGE_INTERVAL,
                               C.MAV_CMD_GET_MESSAGE_INTERVAL})
_FTP_OPEN_RO, _FTP_NAK = 4, 129
_FTP_ERR_UNKNOWN, _FTP_ERR_NOT_FOUND = 7, 10


class Out(NamedTuple):
    """A message to send: on link ``link`` (index), or on every link when ``link`` is None."""

    link: int | None
    msg: Any


class TelemetryScheduler:
    """Per-message intervals on the wall clock.

    Parameters
    ----------
    defaults : Hz per message id (0: off by default); the ids are the messages this link can stream.
    max_debt_s : lateness (s) still made up for; beyond it (and beyond one interval) the schedule restarts from now.
    """

    def __init__(self, defaults: dict[int, float], max_debt_s: float = 0.25):
        self.defaults = {int(k): float(v) for k, v in defaults.items()}
        self.max_debt_s = float(max_debt_s)
        self._interval: dict[int, float] = {}   # s; absent = off
        self._next: dict[int, float] = {}
        for mid, hz in self.defaults.items():
            if hz > 0:
                self._interval[mid] = 1.0 / hz
        self._earliest = -math.inf

    def knows(self, msg_id: int) -> bool:
        return msg_id in self.defaults

    def set_interval(self, msg_id: int, interval_us: float, now: float) -> bool:
        """SET_MESSAGE_INTERVAL semantics: −1 off, 0 default, > 0 µs. False for a message we cannot stream."""
        msg_id = int(msg_id)
        if msg_id not in self.defaults or not math.isfinite(interval_us):
            return False
        if interval_us < 0:
            self._interval.pop(msg_id, None)
            self._next.pop(msg_id, None)
        else:
            if interval_us == 0:
                hz = self.defaults[msg_id]
                if hz <= 0:
                    self._interval.pop(msg_id, None)
                    self._next.pop(msg_id, None)
                    return True
                interval = 1.0 / hz
            else:
                interval = max(interval_us * 1e-6, _MIN_INTERVAL_S)
            self._interval[msg_id] = interval
            self._next[msg_id] = now  # first one at once, then every interval
        self._earliest = -math.inf
        return True

    def set_rate(self, msg_id: int, hz: float, now: float) -> bool:
        """Convenience: rate in Hz (≤ 0: off)."""
        return self.set_interval(msg_id, 1e6 / hz if hz > 0 else -1, now)

    def interval_us(self, msg_id: int) -> int:
        """GET_MESSAGE_INTERVAL semantics: µs, −1 if off, 0 if we cannot stream it."""
        if int(msg_id) not in self.defaults:
            return 0
        iv = self._interval.get(int(msg_id))
        return -1 if iv is None else int(round(iv * 1e6))

    def due(self, now: float) -> list[int]:
        """Message ids due at ``now`` (their schedules advance)."""
        if now < self._earliest:
            return []
        out = []
        earliest = math.inf
        for mid, iv in self._interval.items():
            nxt = self._next.get(mid)
            if nxt is None:
                nxt = now
            if now >= nxt:
                out.append(mid)
                nxt += iv
                if now - nxt > max(iv, self.max_debt_s):   # far behind (a long stall): drop the debt
                    nxt = now + iv
            self._next[mid] = nxt
            earliest = min(earliest, nxt)
        self._earliest = earliest
        return out

    def next_due(self) -> float:
        """Wall time of the next due message (−inf if unknown, +inf if nothing is scheduled)."""
        return self._earliest


@dataclass
class _Link:
    params: ParamServer
    schedule: TelemetryScheduler


@dataclass(frozen=True)
class _Cmd:
    """COMMAND_LONG or COMMAND_INT, normalised: seven float params (INT x/y decoded), the frame (INT only)."""

    command: int
    p: tuple[float, float, float, float, float, float, float]
    frame: int | None
    src: tuple[int, int]
    confirmation: int

    @property
    def is_int(self) -> bool:
        return self.frame is not None


def _finite(v: float) -> bool:
    return isinstance(v, (int, float)) and math.isfinite(v)


class MavlinkVehicle:
    """MAVLink endpoint of one vehicle (module docstring).

    Parameters
    ----------
    autopilot : the vehicle behaviour.
    params : the parameter store (shared by every link's parameter server).
    clock : boot clock for timestamps (``time_boot_ms``, ``time_usec``, TIMESYNC).
    sysid, compid : our address (PX4 SITL instance N: sysid N + 1, compid 1).
    n_links : number of links to create (more with :meth:`add_link`).
    rates : default telemetry rates per message id (Hz).
    uid : AUTOPILOT_VERSION uid (non-zero; default derived from sysid).
    """

    def __init__(self, autopilot: Autopilot, params: ParamStore, clock: BootClock, *, sysid: int = 1,
                 compid: int = 1, n_links: int = 1, rates: dict[int, float] | None = None, uid: int | None = None,
                 winch: Winch | None = None):
        self.ap = autopilot
        self.winch = winch      # the payload winch, its own component (compid 169), or None
        self.params = params
        self.clock = clock
        self.sysid = int(sysid)
        self.compid = int(compid)
        self.rates = dict(DEFAULT_RATES_HZ if rates is None else rates)
        for mid, hz in ON_REQUEST_RATES_HZ.items():     # served on request (telemetry_streams)
            self.rates.setdefault(mid, hz)
        if winch is not None:
            self.rates.setdefault(C.MAVLINK_MSG_ID_WINCH_STATUS, WINCH_STATUS_HZ)
        self.uid = int(uid) if uid else (0x4641484558000000 | self.sysid)   # "FAHEX" + sysid
        self.mission_server = MissionServer(self.sysid, self.compid, on_change=self._on_plan,
                                            on_current=self._on_current)
        autopilot.attach_mission_server(self.mission_server)   # the executor reads its plan, owns current_seq
        self.links: list[_Link] = []
        for _ in range(n_links):
            self.add_link()
        self.counters: Counter = Counter()
        self.signal_lost = False  # MAV_CMD_INJECT_FAILURE of the MAVLink signal
        self.on_dropped: Callable[[list], None] | None = None   # sees what the lost signal drops (a console)
        self._peer_link: dict[tuple[int, int], int] = {}
        self._cmd_cache: dict[tuple, tuple[float, int]] = {}
        self._mc_key: tuple | None = None
        self.file_services = None   # FileServices (flight logs, MAVFTP), set by the daemon
        self._producers: dict[int, Callable[[float], Any]] = {
            C.MAVLINK_MSG_ID_HEARTBEAT: self.heartbeat,
            C.MAVLINK_MSG_ID_SYS_STATUS: self._sys_status,
            C.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._extended_sys_state,
            C.MAVLINK_MSG_ID_HOME_POSITION: self._home_position,
            C.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._global_position_int,
            C.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._local_position_ned,
            C.MAVLINK_MSG_ID_ATTITUDE: self._attitude,
            C.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self._attitude_quaternion,
            C.MAVLINK_MSG_ID_GPS_RAW_INT: self._gps_raw_int,
            C.MAVLINK_MSG_ID_VFR_HUD: self._vfr_hud,
            C.MAVLINK_MSG_ID_BATTERY_STATUS: self._battery_status,
            C.MAVLINK_MSG_ID_MISSION_CURRENT: lambda now: self.mission_server.mission_current(),
            C.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: self._servo_output_raw,
            C.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: self._actuator_output_status,
            C.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: self._position_target_local_ned,
            C.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT: self._position_target_global_int,
            C.MAVLINK_MSG_ID_SYSTEM_TIME: self._system_time,
            C.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self.autopilot_version,
        }
        self._producers.update(StreamEncoder(autopilot, clock).producers())
        if winch is not None:
            self._producers[C.MAVLINK_MSG_ID_WINCH_STATUS] = winch.status
        self._handlers: dict[str, Callable[[Any, float, int], list[Out]]] = {
            "HEARTBEAT": self._on_heartbeat,
            "COMMAND_LONG": self._on_command,
            "COMMAND_INT": self._on_command,
            "SET_MODE": self._on_set_mode,
            "SET_POSITION_TARGET_LOCAL_NED": self._on_position_target,
            "SET_POSITION_TARGET_GLOBAL_INT": self._on_position_target,
            "SET_ATTITUDE_TARGET": self._on_attitude_target,
            "REQUEST_DATA_STREAM": self._on_request_data_stream,
            "TIMESYNC": self._on_timesync,
            "PING": self._on_ping,
            "FILE_TRANSFER_PROTOCOL": self._on_ftp,
        }
        self._commands = self._command_handlers()
        for name in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
            self._handlers[name] = self._on_param
        for name in ("MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_LIST",
                     "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK", "MISSION_CLEAR_ALL",
                     "MISSION_SET_CURRENT", "MISSION_WRITE_PARTIAL_LIST", "MISSION_REQUEST_PARTIAL_LIST"):
            self._handlers[name] = self._on_mission
        flight_mode_link.install(self)   # MANUAL_CONTROL, FOLLOW_TARGET, DO_ORBIT

    # ---- setup ---------------------------------------------------------------------------------------------------
    def add_link(self) -> int:
        """Create a link (its own telemetry schedule and parameter stream); returns its index."""
        self.links.append(_Link(ParamServer(self.params, self.sysid, self.compid),
                                TelemetryScheduler(self.rates)))
        return len(self.links) - 1

    def preload(self, mission: Mission) -> tuple[bool, str]:
        """Install a mission read from a file (as if uploaded). Returns (ok, reason)."""
        verdict, _ = self.mission_server.set_plan(mission)
        return verdict.ok, verdict.reason

    # ---- I/O -----------------------------------------------------------------------------------------------------
    def handle(self, msg: Any, now: float, link: int = 0) -> list[Out]:
        """Process one received message from link ``link``; returns what to send."""
        kind = msg.get_type()
        src = (int(msg.get_srcSystem()), int(msg.get_srcComponent()))
        if src == (self.sysid, self.compid):
            self.counters["rx_own"] += 1     # our own messages looped back (e.g. a broadcast address)
            return []
        if self.signal_lost and not (kind in ("COMMAND_LONG", "COMMAND_INT")
                                     and msg.command == C.MAV_CMD_INJECT_FAILURE
                                     and int(msg.param1) == C.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL):
            self.counters["rx_dropped_signal_lost"] += 1
            return []
        self._peer_link[src] = link
        self.counters["rx"] += 1
        if self.file_services is not None and kind in FILE_MESSAGES:
            return [Out(ln, m) for ln, m in self.file_services.handle(msg, now, link)]
        handler = self._handlers.get(kind)
        if handler is None:
            self.counters["rx_ignored"] += 1
            return []
        out = handler(msg, now, link)
        out += self._convert(self.ap.drain_events(), now)
        return out

    def tick(self, now: float, events: list[Event] = ()) -> list[Out]:
        """Periodic work: the autopilot's ``events``, mission/parameter timers, MISSION_CURRENT on change and the
        telemetry that is due."""
        out = self._convert(list(events) + self.ap.drain_events(), now)
        if self.winch is not None:      # its sequences run on, whatever the link does
            out += [Out(None, m) for m in self.winch.tick(now)]
        if self.signal_lost:  # nothing goes out (the timers still run, so retries resume on restore)
            self.counters["tx_dropped_signal_lost"] += len(out)
            if self.on_dropped is not None:
                self.on_dropped(out)
            self.mission_server.tick(now)
            return []
        for m in self.mission_server.tick(now):
            out.append(Out(self._route(m), m))
        out += self._sync_mission(now)
        out += [Out(None, m) for m in flight_mode_link.extra_telemetry(self, now)]
        for i, ln in enumerate(self.links):
            for m in ln.params.tick(now):
                out.append(Out(i, m))
            for mid in ln.schedule.due(now):
                try:
                    out.append(Out(i, self._producers[mid](now)))
                except (ValueError, OverflowError):   # a non-finite state (diverged): skip, never crash
                    self.counters["telemetry_errors"] += 1
        if self.file_services is not None:
            out += [Out(ln, m) for ln, m in self.file_services.tick(now)]
        return out

    def next_due(self) -> float:
        """Wall time of the next scheduled telemetry message on any link (soon, while a file transfer streams)."""
        due = min((ln.schedule.next_due() for ln in self.links), default=math.inf)
        if self.file_services is not None and self.file_services.busy():
            due = min(due, self.clock.now() + 0.002)
        return due

    def _route(self, msg: Any) -> int | None:
        ts = getattr(msg, "target_system", None)
        if ts is None or ts == 0:
            return None
        tc = getattr(msg, "target_component", 0)
        link = self._peer_link.get((ts, tc))
        if link is None:
            link = next((ln for (s, _c), ln in self._peer_link.items() if s == ts), None)
        return link

    # ---- events --------------------------------------------------------------------------------------------------
    def _convert(self, events: list[Event], now: float) -> list[Out]:
        out: list[Out] = []
        hb = False
        for ev in events:
            if isinstance(ev, StatusText):
                out.append(Out(None, statustext_msg(ev.text, ev.severity)))
            elif isinstance(ev, ItemReached):
                out.append(Out(None, M.MAVLink_mission_item_reached_message(ev.seq)))
            elif isinstance(ev, CurrentItem):
                if ev.seq < len(self.mission_server.mission):
                    out.append(Out(None, self.mission_server.mission_current(ev.seq)))
                self.mission_server.mission_state = self.ap.mission_state
                self.mission_server.mission_mode = self._mission_mode()
            elif isinstance(ev, (ModeChanged, ArmedChanged)):
                hb = True
            elif isinstance(ev, HomeChanged):
                out.append(Out(None, self._home_position(now)))
            elif isinstance(ev, LandedChanged):
                out.append(Out(None, self._extended_sys_state(now)))
        if hb:
            out.append(Out(None, self.heartbeat(now)))
        return out

    def _sync_mission(self, now: float) -> list[Out]:
        ms = self.mission_server
        ms.mission_state = self.ap.mission_state
        ms.mission_mode = self._mission_mode()
        key = (ms.current_seq, len(ms.mission), ms.mission_state, ms.mission_mode)
        if key != self._mc_key:
            self._mc_key = key
            return [Out(None, ms.mission_current())]
        return []

    def _mission_mode(self) -> int:
        """``MISSION_CURRENT.mission_mode``: 1 in mission mode, 2 (suspended) in any other."""
        return MISSION_MODE_ACTIVE if self.ap.mode == FlightMode.MISSION else MISSION_MODE_SUSPENDED

    def _on_plan(self, mission_type: int, plan: Mission) -> None:
        if mission_type == C.MAV_MISSION_TYPE_MISSION:
            self.ap.set_mission(plan)
        elif mission_type == C.MAV_MISSION_TYPE_FENCE:
            self.ap.set_fence(plan)

    def _on_current(self, seq: int) -> None:
        self.ap.set_current(seq)

    # ---- handlers ------------------------------------------------------------------------------------------------
    def _for_us(self, msg: Any) -> bool:
        return (getattr(msg, "target_system", 0) in (0, self.sysid)
                and getattr(msg, "target_component", 0) in (0, self.compid))

    def _on_heartbeat(self, msg: Any, now: float, link: int) -> list[Out]:
        if msg.type == C.MAV_TYPE_GCS:
            self.ap.gcs_heartbeat(now)
        return []

    def _on_param(self, msg: Any, now: float, link: int) -> list[Out]:
        return [Out(link, m) for m in self.links[link].params.handle(msg, now)]

    def _on_mission(self, msg: Any, now: float, link: int) -> list[Out]:
        out = []
        for m in self.mission_server.handle(msg, now):
            out.append(Out(link if getattr(m, "target_system", None) is not None else None, m))
        out += self._sync_mission(now)
        return out

    def _on_set_mode(self, msg: Any, now: float, link: int) -> list[Out]:
        if msg.target_system != self.sysid:
            return []
        mode = mode_from_custom_mode(msg.custom_mode) if msg.base_mode & C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED \
            else None
        if mode is None:
            return [Out(None, statustext_msg(f"Mode 0x{msg.custom_mode:08x} not supported"))]
        v = self.ap.set_mode(mode)
        return [Out(None, statustext_msg(v.text))] if not v.ok else []

    def _on_position_target(self, msg: Any, now: float, link: int) -> list[Out]:
        if not self._for_us(msg):
            return []
        frame = int(msg.coordinate_frame)
        if msg.get_type() == "SET_POSITION_TARGET_GLOBAL_INT":
            if frame not in (C.MAV_FRAME_GLOBAL_INT, C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                             C.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT):
                self.counters["setpoint_bad_frame"] += 1
                return []
            ignore_pos = (msg.type_mask & 7) == 7
            if ignore_pos:
                pos = np.zeros(3)
            else:
                alt = float(msg.alt)
                alt_amsl = alt if frame == C.MAV_FRAME_GLOBAL_INT else alt + self.ap.home.alt_m
                if not (math.isfinite(alt_amsl) and abs(msg.lat_int) <= 900_000_000
                        and abs(msg.lon_int) <= 1_800_000_000):
                    self.counters["setpoint_bad"] += 1
                    return []
                pos = self.ap.frame.to_ned(msg.lat_int * 1e-7, msg.lon_int * 1e-7, alt_amsl)
            frame = 5
        else:
            pos = (msg.x, msg.y, msg.z)
        ok = self.ap.position_target(now, frame, msg.type_mask, pos, (msg.vx, msg.vy, msg.vz), msg.yaw,
                                     msg.yaw_rate)
        if not ok:
            self.counters["setpoint_bad"] += 1
        return []

    def _on_attitude_target(self, msg: Any, now: float, link: int) -> list[Out]:
        if not self._for_us(msg):
            return []
        if not self.ap.attitude_target(now, msg.type_mask, msg.q, msg.body_yaw_rate, msg.thrust,
                                       (msg.body_roll_rate, msg.body_pitch_rate), thrust_body_of(msg)):
            self.counters["setpoint_bad"] += 1
        return []

    def _on_request_data_stream(self, msg: Any, now: float, link: int) -> list[Out]:
        if not self._for_us(msg):
            return []
        ids = DATA_STREAM_GROUPS.get(int(msg.req_stream_id), ())
        hz = float(msg.req_message_rate) if msg.start_stop else 0.0
        sched = self.links[link].schedule
        for mid in ids:
            sched.set_rate(mid, hz, now)
        return []

    def _on_timesync(self, msg: Any, now: float, link: int) -> list[Out]:
        if msg.tc1 != 0:
            return []   # an answer to a request we never made
        return [Out(link, M.MAVLink_timesync_message(self.clock.time_ns(now), msg.ts1))]

    def _on_ping(self, msg: Any, now: float, link: int) -> list[Out]:
        if msg.target_system != 0 or msg.target_component != 0:
            return []   # a reply (to someone else's ping) or not for us
        return [Out(link, M.MAVLink_ping_message(msg.time_usec, msg.seq, msg.get_srcSystem(),
                                                 msg.get_srcComponent()))]

    def _on_ftp(self, msg: Any, now: float, link: int) -> list[Out]:
        if msg.target_system not in (0, self.sysid) or msg.target_component not in (0, self.compid):
            return []
        payload = bytes(bytearray(msg.payload))
        if len(payload) < 12:
            return []
        seq, session, opcode = struct.unpack_from("<HBB", payload, 0)
        err = _FTP_ERR_NOT_FOUND if opcode == _FTP_OPEN_RO else _FTP_ERR_UNKNOWN
        hdr = struct.pack("<HBBBBBBI", (seq + 1) & 0xFFFF, session, _FTP_NAK, 1, opcode, 0, 0, 0)
        data = list(hdr + bytes([err])) + [0] * (251 - len(hdr) - 1)
        self.counters["ftp_nak"] += 1
        return [Out(link, M.MAVLink_file_transfer_protocol_message(0, msg.get_srcSystem(), msg.get_srcComponent(),
                                                                   data))]

    # ---- commands ------------------------------------------------------------------------------------------------
    def _on_command(self, msg: Any, now: float, link: int) -> list[Out]:
        if self.winch is not None and msg.target_component == WINCH_COMPID and msg.target_system in (0, self.sysid):
            direct, bcast = self.winch.handle_command(msg, now)
            return [Out(link, m) for m in direct] + [Out(None, m) for m in bcast]
        if not self._for_us(msg):
            return []
        src = (int(msg.get_srcSystem()), int(msg.get_srcComponent()))
        if msg.get_type() == "COMMAND_INT":
            frame = int(msg.frame)
            scale = 1e-7 if frame in _GLOBAL_FRAMES else 1e-4
            x = math.nan if msg.x == INT32_MAX else msg.x * scale
            y = math.nan if msg.y == INT32_MAX else msg.y * scale
            cmd = _Cmd(int(msg.command), (msg.param1, msg.param2, msg.param3, msg.param4, x, y, msg.z), frame, src, 0)
        else:
            cmd = _Cmd(int(msg.command), (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                                          msg.param7), None, src, int(msg.confirmation))
        self.counters["commands"] += 1
        key = (src, cmd.command, cmd.frame, tuple(_bits(v) for v in cmd.p))
        cached = self._cmd_cache.get(key)
        is_dup = cached is not None and cmd.command not in _REQUEST_COMMANDS and (
            (not cmd.is_int and cmd.confirmation > 0 and now - cached[0] <= DUPLICATE_WINDOW_S)
            or (cmd.is_int and now - cached[0] <= 1.0))
        if is_dup:
            self.counters["commands_duplicate"] += 1
            return [Out(link, self._ack(cmd, cached[1]))]
        handler = self._commands.get(cmd.command)
        if handler is None:
            self.counters["commands_unsupported"] += 1
            return [Out(link, self._ack(cmd, C.MAV_RESULT_UNSUPPORTED))]
        try:
            verdict, extra = handler(cmd, now, link)
        except (ValueError, OverflowError, TypeError) as err:   # malformed parameters: refuse, never crash
            verdict, extra = Verdict(C.MAV_RESULT_DENIED, f"Command {cmd.command}: {err}"), []
        if len(self._cmd_cache) > 256:
            self._cmd_cache = {k: v for k, v in self._cmd_cache.items() if now - v[0] <= DUPLICATE_WINDOW_S}
        self._cmd_cache[key] = (now, verdict.result)
        out = [Out(link, self._ack(cmd, verdict.result))]
        if verdict.text:
            out.append(Out(None, statustext_msg(verdict.text, C.MAV_SEVERITY_WARNING if not verdict.ok
                                                else C.MAV_SEVERITY_INFO)))
        out += extra
        return out

    def _ack(self, cmd: _Cmd, result: int) -> Any:
        return M.MAVLink_command_ack_message(cmd.command, result, 0, 0, cmd.src[0], cmd.src[1])

    def _command_handlers(self) -> dict[int, Callable]:
        return {
            C.MAV_CMD_COMPONENT_ARM_DISARM: self._cmd_arm,
            C.MAV_CMD_NAV_TAKEOFF: self._cmd_takeoff,
            C.MAV_CMD_NAV_LAND: self._cmd_land,
            C.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda c, now, ln: (self.ap.rtl(), []),
            C.MAV_CMD_MISSION_START: self._cmd_mission_start,
            C.MAV_CMD_DO_SET_MODE: self._cmd_set_mode,
            C.MAV_CMD_DO_REPOSITION: self._cmd_reposition,
            C.MAV_CMD_DO_CHANGE_SPEED: self._cmd_change_speed,
            C.MAV_CMD_DO_SET_HOME: self._cmd_set_home,
            C.MAV_CMD_INJECT_FAILURE: self._cmd_inject_failure,
            C.MAV_CMD_DO_SET_MISSION_CURRENT: self._cmd_set_mission_current,
            C.MAV_CMD_SET_MESSAGE_INTERVAL: self._cmd_set_message_interval,
            C.MAV_CMD_GET_MESSAGE_INTERVAL: self._cmd_get_message_interval,
            C.MAV_CMD_REQUEST_MESSAGE: self._cmd_request_message,
            C.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._cmd_request_capabilities,
            C.MAV_CMD_GET_HOME_POSITION: lambda c, now, ln: (Verdict(C.MAV_RESULT_ACCEPTED),
                                                             [Out(ln, self._home_position(now))]),
        }

    def _cmd_arm(self, c: _Cmd, now: float, link: int):
        p1, p2 = c.p[0], c.p[1]
        if p1 == 1.0:
            return self.ap.arm(force=p2 in (FORCE_ARM_MAGIC, FORCE_ARM_QGC)), []
        if p1 == 0.0:
            return self.ap.disarm(force=p2 == FORCE_ARM_MAGIC), []
        return Verdict(C.MAV_RESULT_DENIED, f"Arm/disarm: param1 {p1} must be 0 or 1"), []

    def _takeoff_altitude(self, c: _Cmd) -> tuple[float, str]:
        """Relative takeoff altitude from param7 (docs/mavlink.md) and a note when it was guessed."""
        alt = float(c.p[6])
        if math.isnan(alt):
            return float(self.params["MIS_TAKEOFF_ALT"]), ""
        if not math.isfinite(alt):
            return alt, ""   # refused by the autopilot
        if c.is_int and c.frame in _RELATIVE_FRAMES:
            return alt, ""
        home = self.ap.home.alt_m
        if alt > home:
            return alt - home, ""
        return alt, f"Takeoff: {alt:.1f} m taken as height above home"

    def _cmd_takeoff(self, c: _Cmd, now: float, link: int):
        rel, note = self._takeoff_altitude(c)
        yaw = math.radians(c.p[3]) if _finite(c.p[3]) else None
        v = self.ap.takeoff(rel, yaw)
        extra = [Out(None, statustext_msg(note, C.MAV_SEVERITY_NOTICE))] if note and v.ok else []
        return v, extra

    def _cmd_land(self, c: _Cmd, now: float, link: int):
        yaw = math.radians(c.p[3]) if _finite(c.p[3]) else None
        return self.ap.land(float(c.p[4]), float(c.p[5]), yaw), []

    def _cmd_mission_start(self, c: _Cmd, now: float, link: int):
        first = int(c.p[0]) if _finite(c.p[0]) and c.p[0] >= 0 else 0
        last = int(c.p[1]) if _finite(c.p[1]) and c.p[1] >= 0 else 0
        return self.ap.start_mission(first, last), []

    def _cmd_set_mode(self, c: _Cmd, now: float, link: int):
        base = int(c.p[0]) if _finite(c.p[0]) else 0
        if not base & C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return Verdict(C.MAV_RESULT_UNSUPPORTED, "Set mode: only PX4 custom modes are supported"), []
        if not (_finite(c.p[1]) and _finite(c.p[2])):
            return Verdict(C.MAV_RESULT_UNSUPPORTED, "Set mode: bad mode numbers"), []
        mode = mode_from_px4(int(c.p[1]), int(c.p[2]))
        if mode is None:
            return Verdict(C.MAV_RESULT_UNSUPPORTED, f"Set mode: PX4 mode {int(c.p[1])}.{int(c.p[2])} "
                                                      "not supported"), []
        return self.ap.set_mode(mode), []

    def _alt_z(self, c: _Cmd, alt: float, default_amsl: bool = True) -> float | None:
        """NED z of an altitude parameter (AMSL unless a relative COMMAND_INT frame), None for NaN."""
        if not _finite(alt):
            return None
        if c.is_int and c.frame in _RELATIVE_FRAMES or not default_amsl:
            return float(self.ap.home_ned[2] - alt)
        return float(-(alt - self.ap.frame.origin.alt_m))

    def _cmd_reposition(self, c: _Cmd, now: float, link: int):
        lat, lon = float(c.p[4]), float(c.p[5])
        if not (_finite(lat) and _finite(lon)) or (lat == 0.0 and lon == 0.0):
            lat = lon = math.nan
        elif not (-90.0 < lat < 90.0 and -180.0 <= lon <= 180.0):
            return Verdict(C.MAV_RESULT_DENIED, "Reposition: position out of range"), []
        yaw = math.radians(c.p[3]) if _finite(c.p[3]) else None
        speed = float(c.p[0]) if _finite(c.p[0]) else -1.0
        return self.ap.reposition(lat, lon, self._alt_z(c, float(c.p[6])), yaw, speed), []

    def _cmd_change_speed(self, c: _Cmd, now: float, link: int):
        kind = int(c.p[0]) if _finite(c.p[0]) else 1
        return self.ap.change_speed(kind, float(c.p[1])), []

    def _cmd_set_home(self, c: _Cmd, now: float, link: int):
        if c.p[0] == 1.0:
            return self.ap.set_home_here(), []
        lat, lon, alt = float(c.p[4]), float(c.p[5]), float(c.p[6])
        if not (_finite(lat) and _finite(lon) and _finite(alt)):
            return Verdict(C.MAV_RESULT_DENIED, "Set home: position missing"), []
        if c.is_int and c.frame in _RELATIVE_FRAMES:
            alt += self.ap.home.alt_m
        return self.ap.set_home(lat, lon, alt), []

    def _cmd_inject_failure(self, c: _Cmd, now: float, link: int):
        """MAV_CMD_INJECT_FAILURE (PX4 failure injection; needs SYS_FAILURE_EN = 1): p1 FAILURE_UNIT, p2 FAILURE_TYPE,
        p3 instance (1-based; 0 = all).

        - motors: OFF, any other failure type = half thrust, OK restores; through SIM_ENGINE_FAIL / SIM_ENGINE_MUL,
          so the parameters show what was injected;
        - gyro, accelerometer, magnetometer, barometer, GPS: the measurement the cascade uses (rates, velocity,
          attitude, position) is frozen (OFF, STUCK) or replaced by nonsense (GARBAGE, WRONG); a lost GPS is
          reported (SYS_STATUS, GPS_RAW_INT fix type) and the vehicle lands;
        - MAVLink signal: OFF drops every message both ways (only this command, to restore it, still gets through).
        Other units and types are UNSUPPORTED."""
        if int(self.params["SYS_FAILURE_EN"]) != 1:
            return Verdict(C.MAV_RESULT_DENIED, "Failure injection disabled: set SYS_FAILURE_EN to 1"), []
        unit, kind, inst = int(c.p[0]), int(c.p[1]), int(c.p[2])
        if unit == C.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL:
            if kind not in (C.FAILURE_TYPE_OK, C.FAILURE_TYPE_OFF):
                return Verdict(C.MAV_RESULT_UNSUPPORTED, "Failure injection: MAVLink signal OK or OFF only"), []
            self.signal_lost = kind == C.FAILURE_TYPE_OFF
            return Verdict(C.MAV_RESULT_ACCEPTED), []
        group = _SENSOR_FAILURE_GROUPS.get(unit)
        if group is not None:
            mode = {C.FAILURE_TYPE_OK: "ok", C.FAILURE_TYPE_OFF: "stuck", C.FAILURE_TYPE_STUCK: "stuck",
                    C.FAILURE_TYPE_GARBAGE: "garbage", C.FAILURE_TYPE_WRONG: "garbage"}.get(kind)
            if mode is None:
                return Verdict(C.MAV_RESULT_UNSUPPORTED, f"Failure injection: type {kind} not simulated"), []
            self.ap.sensor_failure(group, mode, gps=unit == C.FAILURE_UNIT_SENSOR_GPS)
            return Verdict(C.MAV_RESULT_ACCEPTED), []
        if unit != C.FAILURE_UNIT_SYSTEM_MOTOR:
            return Verdict(C.MAV_RESULT_UNSUPPORTED, f"Failure injection: unit {unit} not simulated"), []
        if not 0 <= inst <= 6:
            return Verdict(C.MAV_RESULT_DENIED, f"Failure injection: no motor {inst}"), []
        bits = 0b111111 if inst == 0 else 1 << (inst - 1)
        mask = int(self.params["SIM_ENGINE_FAIL"])
        if kind == C.FAILURE_TYPE_OK:
            mask &= ~bits
            mul = float(self.params["SIM_ENGINE_MUL"])
        else:
            mask |= bits
            mul = 0.0 if kind == C.FAILURE_TYPE_OFF else 0.5
        for name, value in (("SIM_ENGINE_MUL", mul), ("SIM_ENGINE_FAIL", mask)):
            res = self.params.set(name, value)
            if not res.ok:
                return Verdict(C.MAV_RESULT_DENIED, f"Failure injection: {res.reason}"), []
        return Verdict(C.MAV_RESULT_ACCEPTED), []

    def _cmd_set_mission_current(self, c: _Cmd, now: float, link: int):
        seq = int(c.p[0]) if _finite(c.p[0]) else -2
        reset = c.p[1] == 1.0
        if seq == -1 and not reset:
            return Verdict(C.MAV_RESULT_ACCEPTED), [Out(None, self.mission_server.mission_current())]
        v = self.ap.set_current(seq, reset)
        if not v.ok:
            return v, []
        return v, [Out(None, self.mission_server.mission_current())]

    def _cmd_set_message_interval(self, c: _Cmd, now: float, link: int):
        if not (_finite(c.p[0]) and _finite(c.p[1])):
            return Verdict(C.MAV_RESULT_DENIED), []
        ok = self.links[link].schedule.set_interval(int(c.p[0]), float(c.p[1]), now)
        return Verdict(C.MAV_RESULT_ACCEPTED if ok else C.MAV_RESULT_UNSUPPORTED), []

    def _cmd_get_message_interval(self, c: _Cmd, now: float, link: int):
        if not _finite(c.p[0]):
            return Verdict(C.MAV_RESULT_DENIED), []
        mid = int(c.p[0])
        iv = self.links[link].schedule.interval_us(mid)
        return Verdict(C.MAV_RESULT_ACCEPTED), [Out(link, M.MAVLink_message_interval_message(mid & 0xFFFF, iv))]

    def _cmd_request_message(self, c: _Cmd, now: float, link: int):
        if not _finite(c.p[0]):
            return Verdict(C.MAV_RESULT_DENIED), []
        mid = int(c.p[0])
        producer = self._producers.get(mid)
        if producer is None:
            return Verdict(C.MAV_RESULT_UNSUPPORTED), []
        return Verdict(C.MAV_RESULT_ACCEPTED), [Out(link, producer(now))]

    def _cmd_request_capabilities(self, c: _Cmd, now: float, link: int):
        return Verdict(C.MAV_RESULT_ACCEPTED), [Out(link, self.autopilot_version(now))]

    # ---- telemetry -----------------------------------------------------------------------------------------------
    def heartbeat(self, now: float) -> Any:
        """HEARTBEAT: hexarotor, PX4, custom mode, armed flag, system status (docs/mavlink.md)."""
        ap = self.ap
        if ap.failsafe:
            status = C.MAV_STATE_CRITICAL
        elif ap.armed:
            status = C.MAV_STATE_ACTIVE
        else:
            status = C.MAV_STATE_STANDBY
        return M.MAVLink_heartbeat_message(C.MAV_TYPE_HEXAROTOR, C.MAV_AUTOPILOT_PX4,
                                           base_mode_flags(ap.mode, ap.armed), px4_custom_mode(ap.mode), status, 3)

    def autopilot_version(self, now: float) -> Any:
        """AUTOPILOT_VERSION (capabilities, PX4-style version, non-zero uid)."""
        caps = CAPABILITIES | (C.MAV_PROTOCOL_CAPABILITY_FTP if self.file_services is not None else 0)
        return M.MAVLink_autopilot_version_message(caps, FLIGHT_SW_VERSION, 0, 0, 0, list(b"fahexsit"),
                                                   [0] * 8, [0] * 8, 0, 0, self.uid, [0] * 18)

    def _sys_status(self, now: float) -> Any:
        ap = self.ap
        health = _SENSORS
        if ap.fence_breach is None:
            health |= C.MAV_SYS_STATUS_GEOFENCE   # MAVProxy says "fence breach" when this bit drops
        if np.any(ap.loop.health < 1.0):
            health &= ~C.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS  # a failed or degraded rotor
        for grp, bit in _SENSOR_HEALTH_BITS.items():
            if ap.loop.faults[ap.loop.SENSOR_GROUPS.index(grp)] != 0.0:
                health &= ~bit
        if ap.gps_failed:
            health &= ~C.MAV_SYS_STATUS_SENSOR_GPS
        if ap.prearm_ok:
            health |= C.MAV_SYS_STATUS_PREARM_CHECK
        present = enabled = _SENSORS | C.MAV_SYS_STATUS_PREARM_CHECK
        b = ap.battery
        errors = min(int(self.counters["rx_bad"]), 0xFFFF)
        return M.MAVLink_sys_status_message(present, enabled, health, 200, int(b.voltage * 1000),
                                            int(b.current_a * 100), int(round(b.remaining * 100)), 0, errors,
                                            0, 0, 0, 0, 0, 0, 0)

    def _extended_sys_state(self, now: float) -> Any:
        return M.MAVLink_extended_sys_state_message(C.MAV_VTOL_STATE_UNDEFINED, self.ap.landed_state)

    def _home_position(self, now: float) -> Any:
        ap = self.ap
        h, hn = ap.home, ap.home_ned
        return M.MAVLink_home_position_message(h.lat_e7, h.lon_e7, int(round(h.alt_m * 1000)), float(hn[0]),
                                               float(hn[1]), float(hn[2]), [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
                                               self.clock.time_usec(now))

    def _global_position_int(self, now: float) -> Any:
        st, ap = self.ap.state, self.ap
        lat, lon, alt = ap.frame.to_geo_e7(st.pos_ned)
        rel = alt - ap.home.alt_m
        v = st.vel_ned
        return M.MAVLink_global_position_int_message(self.clock.time_boot_ms(now), lat, lon, int(round(alt * 1000)),
                                                     int(round(rel * 1000)), _i16(v[0] * 100), _i16(v[1] * 100),
                                                     _i16(v[2] * 100), _cdeg(st.yaw))

    def _local_position_ned(self, now: float) -> Any:
        st = self.ap.state
        p, v = st.pos_ned, st.vel_ned
        return M.MAVLink_local_position_ned_message(self.clock.time_boot_ms(now), float(p[0]), float(p[1]),
                                                    float(p[2]), float(v[0]), float(v[1]), float(v[2]))

    def _attitude(self, now: float) -> Any:
        st = self.ap.state
        w = st.omega_b
        return M.MAVLink_attitude_message(self.clock.time_boot_ms(now), st.roll, st.pitch, st.yaw, float(w[0]),
                                          float(w[1]), float(w[2]))

    def _attitude_quaternion(self, now: float) -> Any:
        st = self.ap.state
        w = st.omega_b
        q = st.q_nb
        return M.MAVLink_attitude_quaternion_message(self.clock.time_boot_ms(now), q[0], q[1], q[2], q[3],
                                                     float(w[0]), float(w[1]), float(w[2]), [0.0, 0.0, 0.0, 0.0])

    def _gps_raw_int(self, now: float) -> Any:
        st, ap = self.ap.state, self.ap
        lat, lon, alt = ap.frame.to_geo_e7(st.pos_ned)
        v = st.vel_ned
        gs = math.hypot(v[0], v[1])
        cog = _cdeg(math.atan2(v[1], v[0])) if gs > 0.1 else _cdeg(st.yaw)
        fix = C.GPS_FIX_TYPE_NO_FIX if ap.gps_failed else C.GPS_FIX_TYPE_3D_FIX
        return M.MAVLink_gps_raw_int_message(self.clock.time_usec(now), fix, lat, lon,
                                             int(round(alt * 1000)), 70, 100, min(int(gs * 100), 65534), cog, 12,
                                             int(round(alt * 1000)), 300, 500, 100, 0, 0)

    def _vfr_hud(self, now: float) -> Any:
        st, ap = self.ap.state, self.ap
        v = st.vel_ned
        gs = math.hypot(v[0], v[1])
        _, _, alt = ap.frame.to_geo(st.pos_ned)
        f_max = ap.loop.vehicle.f_max
        thr = int(round(100.0 * float(np.mean(st.rotor_thrust)) / f_max)) if ap.armed and f_max > 0 else 0
        return M.MAVLink_vfr_hud_message(gs, gs, _cdeg(st.yaw) // 100, max(0, min(thr, 100)), alt, -float(v[2]))

    def _battery_status(self, now: float) -> Any:
        b = self.ap.battery
        volts = [min(int(b.voltage * 1000), 65534)] + [65535] * 9
        return M.MAVLink_battery_status_message(0, C.MAV_BATTERY_FUNCTION_ALL, C.MAV_BATTERY_TYPE_LIPO, 32767,
                                                volts, int(b.current_a * 100), int(b.consumed_mah),
                                                int(b.energy_j / 100), int(round(b.remaining * 100)), 0,
                                                C.MAV_BATTERY_CHARGE_STATE_OK, [0] * 4, 0, 0)

    def _pwm(self) -> list[int]:
        ap = self.ap
        if not ap.armed:
            return [900] * 6
        wmax = ap.loop.vehicle.rotors.omega_max
        return [int(1000 + 1000 * min(max(float(w) / wmax, 0.0), 1.0)) for w in ap.state.rotor_speed]

    def _servo_output_raw(self, now: float) -> Any:
        pwm = self._pwm()
        return M.MAVLink_servo_output_raw_message(self.clock.time_usec(now) & 0xFFFFFFFF, 0, *pwm, 0, 0,
                                                  0, 0, 0, 0, 0, 0, 0, 0)

    def _actuator_output_status(self, now: float) -> Any:
        pwm = [float(p) for p in self._pwm()]
        return M.MAVLink_actuator_output_status_message(self.clock.time_usec(now), 0x3F, pwm + [0.0] * 26)

    _PT_MASK = (C.POSITION_TARGET_TYPEMASK_VX_IGNORE | C.POSITION_TARGET_TYPEMASK_VY_IGNORE
                | C.POSITION_TARGET_TYPEMASK_VZ_IGNORE | C.POSITION_TARGET_TYPEMASK_AX_IGNORE
                | C.POSITION_TARGET_TYPEMASK_AY_IGNORE | C.POSITION_TARGET_TYPEMASK_AZ_IGNORE
                | C.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)

    def _position_target_local_ned(self, now: float) -> Any:
        out = self.ap.loop.out
        r = out[CL.O_REF_POS:CL.O_REF_POS + 3]
        return M.MAVLink_position_target_local_ned_message(self.clock.time_boot_ms(now), C.MAV_FRAME_LOCAL_NED,
                                                           self._PT_MASK, float(r[0]), float(r[1]), float(r[2]),
                                                           0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                                                           float(out[CL.O_REF_YAW]), 0.0)

    def _position_target_global_int(self, now: float) -> Any:
        out = self.ap.loop.out
        lat, lon, alt = self.ap.frame.to_geo_e7(out[CL.O_REF_POS:CL.O_REF_POS + 3])
        return M.MAVLink_position_target_global_int_message(self.clock.time_boot_ms(now), C.MAV_FRAME_GLOBAL_INT,
                                                            self._PT_MASK, lat, lon, alt, 0.0, 0.0, 0.0, 0.0,
                                                            0.0, 0.0, float(out[CL.O_REF_YAW]), 0.0)

    def _system_time(self, now: float) -> Any:
        return M.MAVLink_system_time_message(self.clock.unix_usec(), self.clock.time_boot_ms(now))


def _bits(v: float) -> int:
    """Bit pattern of a float32 parameter (NaN-safe key for the duplicate cache)."""
    try:
        return struct.unpack("<I", struct.pack("<f", float(v)))[0]
    except (OverflowError, struct.error, TypeError, ValueError):
        return -1


def _i16(v: float) -> int:
    return int(max(-32768, min(32767, round(float(v)))))


def _cdeg(angle_rad: float) -> int:
    """Heading in centi-degrees, 0…35999."""
    return int(round(math.degrees(angle_rad) * 100.0)) % 36000
