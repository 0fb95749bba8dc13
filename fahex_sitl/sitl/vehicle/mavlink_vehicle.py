"""The vehicle's MAVLink side as a state machine: messages and the current wall time in, messages to send out.

:class:`MavlinkVehicle` owns no socket (:mod:`fahex_sitl.sitl.process.daemon` owns them). It presents an
:class:`~fahex_sitl.sitl.autopilot.Autopilot` as a PX4 hexarotor (docs/mavlink.md, docs/vehicle.md §5): sysid N,
compid 1, ``MAV_AUTOPILOT_PX4``, ``MAV_TYPE_HEXAROTOR``, PX4 custom modes, PX4 mission semantics, bytewise parameters.
It routes; the rooms it routes to are:

- commands (COMMAND_LONG, COMMAND_INT): the generic protocol (de-duplication, one ACK, result codes) in
  :mod:`fahex_sitl.mavlink.command_server`, the table ``MAV_CMD → autopilot call`` in :mod:`.commands`, the failure
  injection policy in :mod:`.failure_policy`, DO_ORBIT and the task modes in :mod:`.flight_mode_link`;
- the other messages (SET_MODE, setpoints, REQUEST_DATA_STREAM, TIMESYNC, PING, the FTP fallback, a GCS
  HEARTBEAT): :mod:`.message_handlers`;
- telemetry: pure encoders of a frozen snapshot (:mod:`.telemetry`, :mod:`.telemetry_streams`) on per-link
  schedules (:mod:`fahex_sitl.mavlink.stream_schedule`);
- parameters and mission plans: :mod:`fahex_sitl.mavlink.param_server`, :mod:`fahex_sitl.mavlink.mission_server`.

Links
    A vehicle serves several links (GCS, API, ``--listen``, ``--out``). Each link has its own telemetry schedule
    (``SET_MESSAGE_INTERVAL`` applies to the link it came on, as in PX4) and its own parameter stream; the mission
    plan, the parameters and the autopilot are shared. Output is a list of :class:`Out` ``(link, msg)``: ``link``
    None means "every link". A reply goes to the link the request came on; messages the mission server sends on its
    own (retries) go to the link its peer was last heard on; broadcasts (HEARTBEAT, STATUSTEXT, MISSION_CURRENT,
    MISSION_ITEM_REACHED, PARAM_VALUE changes) go everywhere. An extra HEARTBEAT goes out at once on every mode or
    arming change.
Winch
    With a :class:`~fahex_sitl.sitl.vehicle.winch.Winch` (``--payload``), commands addressed to compid 169 go to it and are
    answered from 169; its HEARTBEAT and WINCH_STATUS go out from 169 (docs/mavlink.md, "Winch").
Telemetry
    Per-link intervals (defaults :data:`DEFAULT_RATES_HZ`, plus the streams of
    :mod:`~fahex_sitl.sitl.vehicle.telemetry_streams`, off until asked for), changed by SET_MESSAGE_INTERVAL (−1 off,
    0 default) and by the legacy REQUEST_DATA_STREAM. The snapshot is built once per step in which a message is due,
    and shared by every link. A non-finite state (a diverged loop) skips the message it breaks, never crashes.
Other
    Flight logs (LOG_*) and MAVFTP go to :attr:`MavlinkVehicle.file_services` (:mod:`.file_services`) when the
    daemon sets it. Messages addressed to another system or component are ignored; while the MAVLink signal is
    failed (:mod:`.failure_policy`) nothing goes in or out.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from typing import Any, Callable

from pymavlink.dialects.v20 import common as mavlink

from ...mavlink.command_server import DUPLICATE_WINDOW_S, CommandServer, Out
from ...mavlink.mission_server import MISSION_MODE_ACTIVE, MISSION_MODE_SUSPENDED, MissionServer, statustext_msg
from ...mavlink.param_server import ParamServer, ParamStore
from ...mavlink.stream_schedule import TelemetryScheduler
from ...mission.items import Mission
from . import connection as message_handlers, flight_mode_link
from .clock import BootClock
from .commands import command_table
from .failure_policy import FailurePolicy
from .file_services import MESSAGES as FILE_MESSAGES
from .telemetry import DATA_STREAM_GROUPS, DEFAULT_RATES_HZ, ENCODERS, SnapshotBuilder, VehicleSnapshot
from .telemetry_streams import ON_REQUEST_RATES_HZ, STREAM_ENCODERS
from .winch import STATUS_RATE_HZ as WINCH_STATUS_HZ, WINCH_COMPID, Winch
from ..autopilot import (
    ArmedChanged, Autopilot, CurrentItem, Event, FlightMode, HomeChanged, ItemReached, LandedChanged, ModeChanged,
    StatusText,
)

__all__ = ["Out", "MavlinkVehicle", "TelemetryScheduler", "DEFAULT_RATES_HZ", "CAPABILITIES",
           "FLIGHT_SW_VERSION", "DUPLICATE_WINDOW_S", "DATA_STREAM_GROUPS"]

M = C = mavlink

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
#: Encoders of the snapshot, for every message the vehicle streams from it.
_SNAPSHOT_ENCODERS = {**ENCODERS, **STREAM_ENCODERS}
_MISSION_MESSAGES = ("MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_LIST",
                     "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK", "MISSION_CLEAR_ALL",
                     "MISSION_SET_CURRENT", "MISSION_WRITE_PARTIAL_LIST", "MISSION_REQUEST_PARTIAL_LIST")


@dataclass
class _Link:
    params: ParamServer
    schedule: TelemetryScheduler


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
    winch : the payload winch, its own component (compid 169), or None.
    """

    def __init__(self, autopilot: Autopilot, params: ParamStore, clock: BootClock, *, sysid: int = 1,
                 compid: int = 1, n_links: int = 1, rates: dict[int, float] | None = None, uid: int | None = None,
                 winch: Winch | None = None):
        self.ap = autopilot
        self.winch = winch
        self.params = params
        self.clock = clock
        self.sysid = int(sysid)
        self.compid = int(compid)
        self.rates = self._default_rates(rates, winch)
        self.uid = int(uid) if uid else (0x4641484558000000 | self.sysid)   # "FAHEX" + sysid
        self.mission_server = MissionServer(self.sysid, self.compid, on_change=self._on_plan,
                                            on_current=self._on_current)
        autopilot.attach_mission_server(self.mission_server)   # the executor reads its plan, owns current_seq
        self.links: list[_Link] = []
        for _ in range(n_links):
            self.add_link()
        self.counters: Counter = Counter()
        self.failures = FailurePolicy(autopilot, params)    # MAV_CMD_INJECT_FAILURE
        self.on_dropped: Callable[[list], None] | None = None   # sees what the lost signal drops (a console)
        self.file_services = None   # FileServices (flight logs, MAVFTP), set by the daemon
        self._peer_link: dict[tuple[int, int], int] = {}
        self._mc_key: tuple | None = None
        self._snapshots = SnapshotBuilder(autopilot, clock)
        self._sources: dict[int, Callable[[float], Any]] = {   # messages not made from the vehicle snapshot
            C.MAVLINK_MSG_ID_MISSION_CURRENT: lambda now: self.mission_server.mission_current(),
            C.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self.autopilot_version,
        }
        if winch is not None:
            self._sources[C.MAVLINK_MSG_ID_WINCH_STATUS] = winch.status
        self.command_server = CommandServer(command_table(self), self.counters)
        self._commands = self.command_server.handlers       # MAV_CMD → handler (flight_mode_link adds DO_ORBIT)
        self._handlers: dict[str, Callable[[Any, float, int], list[Out]]] = message_handlers.table(self)
        self._handlers["COMMAND_LONG"] = self._handlers["COMMAND_INT"] = self._on_command
        for name in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
            self._handlers[name] = self._on_param
        for name in _MISSION_MESSAGES:
            self._handlers[name] = self._on_mission
        flight_mode_link.install(self)   # MANUAL_CONTROL, FOLLOW_TARGET, DO_ORBIT

    @staticmethod
    def _default_rates(rates: dict[int, float] | None, winch: Winch | None) -> dict[int, float]:
        out = dict(DEFAULT_RATES_HZ if rates is None else rates)
        for mid, hz in ON_REQUEST_RATES_HZ.items():     # served on request (telemetry_streams)
            out.setdefault(mid, hz)
        if winch is not None:
            out.setdefault(C.MAVLINK_MSG_ID_WINCH_STATUS, WINCH_STATUS_HZ)
        return out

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

    @property
    def signal_lost(self) -> bool:
        """The MAVLink signal is failed (MAV_CMD_INJECT_FAILURE): nothing goes in or out."""
        return self.failures.signal_lost

    @signal_lost.setter
    def signal_lost(self, lost: bool) -> None:
        self.failures.signal_lost = bool(lost)

    # ---- I/O -----------------------------------------------------------------------------------------------------
    def handle(self, msg: Any, now: float, link: int = 0) -> list[Out]:
        """Process one received message from link ``link``; returns what to send."""
        kind = msg.get_type()
        src = (int(msg.get_srcSystem()), int(msg.get_srcComponent()))
        if src == (self.sysid, self.compid):
            self.counters["rx_own"] += 1     # our own messages looped back (e.g. a broadcast address)
            return []
        if not self.failures.admits(msg):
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
        events = list(events) + self.ap.drain_events()
        out = self._convert(events, now) if events else []
        if self.winch is not None:      # its sequences run on, whatever the link does
            out += [Out(None, m) for m in self.winch.tick(now)]
        if self.failures.signal_lost:  # nothing goes out (the timers still run, so retries resume on restore)
            self.counters["tx_dropped_signal_lost"] += len(out)
            if self.on_dropped is not None:
                self.on_dropped(out)
            self.mission_server.tick(now)
            return []
        for m in self.mission_server.tick(now):
            out.append(Out(self._route(m), m))
        out += self._sync_mission(now)
        out += [Out(None, m) for m in flight_mode_link.extra_telemetry(self, now)]
        out += self._telemetry(now)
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

    # ---- telemetry -----------------------------------------------------------------------------------------------
    def _telemetry(self, now: float) -> list[Out]:
        """Each link's parameter stream and the messages due on its schedule: one snapshot for the step (only if a
        message is due), each message encoded once and sent on every link it is due on."""
        out: list[Out] = []
        snap: VehicleSnapshot | None = None
        made: dict[int, Any] = {}
        for i, ln in enumerate(self.links):
            for m in ln.params.tick(now):
                out.append(Out(i, m))
            due = ln.schedule.due(now)
            if not due:
                continue
            if snap is None:
                snap = self.snapshot(now)
            for mid in due:
                msg = made.get(mid)
                if msg is None:
                    try:
                        msg = self.produce(mid, now, snap)
                    except (ValueError, OverflowError):   # a non-finite state (diverged): skip, never crash
                        self.counters["telemetry_errors"] += 1
                        continue
                    if msg is None:                       # a rate given for a message the vehicle cannot make
                        continue
                    made[mid] = msg
                out.append(Out(i, msg))
        return out

    def snapshot(self, now: float) -> VehicleSnapshot:
        """The frozen state of the vehicle telemetry is encoded from, at wall time ``now``."""
        return self._snapshots.build(now, int(self.counters["rx_bad"]))

    def produce(self, msg_id: int, now: float, snap: VehicleSnapshot | None = None) -> Any:
        """Message ``msg_id`` as of ``now`` (from ``snap`` when given), or None for one the vehicle cannot make."""
        encoder = _SNAPSHOT_ENCODERS.get(msg_id)
        if encoder is not None:
            return encoder(self.snapshot(now) if snap is None else snap)
        source = self._sources.get(msg_id)
        return None if source is None else source(now)

    def heartbeat(self, now: float) -> Any:
        """HEARTBEAT: hexarotor, PX4, custom mode, armed flag, system status (docs/mavlink.md)."""
        return self.produce(C.MAVLINK_MSG_ID_HEARTBEAT, now)

    def autopilot_version(self, now: float) -> Any:
        """AUTOPILOT_VERSION (capabilities, PX4-style version, non-zero uid)."""
        caps = CAPABILITIES | (C.MAV_PROTOCOL_CAPABILITY_FTP if self.file_services is not None else 0)
        return M.MAVLink_autopilot_version_message(caps, FLIGHT_SW_VERSION, 0, 0, 0, list(b"fahexsit"),
                                                   [0] * 8, [0] * 8, 0, 0, self.uid, [0] * 18)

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
                out.append(Out(None, self.produce(C.MAVLINK_MSG_ID_HOME_POSITION, now)))
            elif isinstance(ev, LandedChanged):
                out.append(Out(None, self.produce(C.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, now)))
        if hb:
            out.append(Out(None, self.heartbeat(now)))
        return out

    # ---- mission bookkeeping -------------------------------------------------------------------------------------
    def _sync_mission(self, now: float) -> list[Out]:
        """The autopilot's mission state and mode into the mission server; a MISSION_CURRENT when anything it
        carries changed."""
        ms = self.mission_server
        ms.mission_state = state = self.ap.mission_state
        ms.mission_mode = mode = self._mission_mode()
        key = (ms.current_seq, len(ms.mission), state, mode)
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

    # ---- routed messages -----------------------------------------------------------------------------------------
    def for_us(self, msg: Any) -> bool:
        """Whether a message with target fields is addressed to this vehicle (or to every one)."""
        return (getattr(msg, "target_system", 0) in (0, self.sysid)
                and getattr(msg, "target_component", 0) in (0, self.compid))

    def _on_command(self, msg: Any, now: float, link: int) -> list[Out]:
        if self.winch is not None and msg.target_component == WINCH_COMPID and msg.target_system in (0, self.sysid):
            return self.winch.handle_command(msg, now, link)
        if not self.for_us(msg):
            return []
        return self.command_server.handle(msg, now, link)

    def _on_param(self, msg: Any, now: float, link: int) -> list[Out]:
        return [Out(link, m) for m in self.links[link].params.handle(msg, now)]

    def _on_mission(self, msg: Any, now: float, link: int) -> list[Out]:
        out = []
        for m in self.mission_server.handle(msg, now):
            out.append(Out(link if getattr(m, "target_system", None) is not None else None, m))
        out += self._sync_mission(now)
        return out
