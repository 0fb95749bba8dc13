"""The vehicle's MAVLink side as a state machine: messages and the current wall time in, messages to send out.

:class:`MavlinkVehicle` owns no socket (:mod:`fahex_sitl.sitl.process.daemon` owns them). It presents an
:class:`~fahex_sitl.sitl.autopilot.Autopilot` as a PX4 hexarotor (docs/mavlink.md, docs/vehicle.md §5): sysid N,
compid 1, ``MAV_AUTOPILOT_PX4``, ``MAV_TYPE_HEXAROTOR``, PX4 custom modes, PX4 mission semantics, bytewise parameters.
It routes; its handlers are functions of a small declared context (:class:`~.context.VehicleContext`: the
autopilot, the parameters, the links' telemetry schedules, the mission store, the telemetry producers), declared in
the tables of their modules and merged here:

- commands (COMMAND_LONG, COMMAND_INT): normalised, de-duplicated and acknowledged by
  :class:`~fahex_sitl.mavlink.command_server.CommandServer`, executed here by the table ``MAV_CMD → handler`` of
  :mod:`.commands` (autopilot calls, telemetry requests), :mod:`.failure_policy` (INJECT_FAILURE) and
  :mod:`.flight_mode_link` (DO_ORBIT);
- the other messages: SET_MODE, MISSION_SET_CURRENT and REQUEST_DATA_STREAM (:mod:`.commands`), the offboard
  setpoints (:mod:`.offboard_messages`: decoded here into the typed setpoints the autopilot flies), MANUAL_CONTROL and
  FOLLOW_TARGET (:mod:`.flight_mode_link`), a GCS HEARTBEAT, TIMESYNC and PING (:mod:`.connection`), the FTP
  fallback (:mod:`.file_services`);
- telemetry: pure encoders of a frozen snapshot (:mod:`.telemetry`, :mod:`.telemetry_streams`), made by
  :class:`~.producers.Producers`, on per-link schedules (:mod:`fahex_sitl.mavlink.stream_schedule`);
- parameters and mission plans: :mod:`fahex_sitl.mavlink.param_server`, and
  :mod:`fahex_sitl.mavlink.mission_server` writing into the autopilot's
  :class:`~fahex_sitl.mission.store.MissionStore` (the one owner of the plans; a replaced plan is handed to the
  autopilot at once).

Links
    A vehicle serves several links (GCS, API, ``--listen``, ``--out``). Each link has its own telemetry schedule
    (``SET_MESSAGE_INTERVAL`` applies to the link it came on, as in PX4) and its own parameter stream; the mission
    plan, the parameters and the autopilot are shared. Output is a list of :class:`Out` ``(link, msg)``: ``link``
    None means "every link". A reply goes to the link the request came on; messages the mission server sends on its
    own (retries) go to the link its peer was last heard on; broadcasts (HEARTBEAT, STATUSTEXT, MISSION_CURRENT,
    MISSION_ITEM_REACHED, PARAM_VALUE changes) go everywhere. An extra HEARTBEAT goes out at once on every mode or
    arming change.
Winch
    With a :class:`~.winch.Winch` (``--payload``), commands addressed to compid 169 go to it and are answered from
    169; its HEARTBEAT and WINCH_STATUS go out from 169 (docs/mavlink.md, "Winch").
Telemetry
    Per-link intervals (defaults :data:`~.telemetry.DEFAULT_RATES_HZ`, plus the streams of :mod:`.telemetry_streams`,
    off until asked for), changed by SET_MESSAGE_INTERVAL (−1 off, 0 default) and by the legacy REQUEST_DATA_STREAM.
    The snapshot is built once per step in which a message is due, and shared by every link. A non-finite state (a diverged loop) skips the message it breaks, never crashes.
Announcements
    Every STATUSTEXT the vehicle broadcasts (the autopilot's texts, command verdicts, the mission server's, the
    winch's), every item reached and every landed-state change is also kept as a typed event
    (:meth:`MavlinkVehicle.take_announcements`): the daemon's console and the flight log read those, not the packets.
Other
    Flight logs (LOG_*) and MAVFTP go to :attr:`MavlinkVehicle.file_services` (:mod:`.file_services`) when the
    daemon sets it. Messages addressed to another system or component are ignored; while the MAVLink signal is
    failed (:mod:`.failure_policy`) nothing goes in or out (what is announced meanwhile is still kept).
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from typing import Any, Callable, Container

from pymavlink.dialects.v20 import common as mavlink

from ...mavlink.command_server import MALFORMED, Command, CommandServer, Out
from ...mavlink.messages import MISSION_MODE_ACTIVE, MISSION_MODE_SUSPENDED, Announcements
from ...mavlink.mission_server import MissionServer
from ...mavlink.param_server import ParamServer, ParamStore
from ...mavlink.stream_schedule import TelemetryScheduler
from ...mission.items import Mission
from ..autopilot import (
    Autopilot, CurrentItem, Event, FlightMode, HomeChanged, ItemReached, LandedChanged, ModeChanged, ArmedChanged,
    StatusText, Verdict,
)
from . import commands, connection, failure_policy, flight_mode_link, offboard_messages
from .clock import BootClock
from .context import CommandHandler, MessageHandler, VehicleContext
from .failure_policy import FailurePolicy
from .file_services import MESSAGES as FILE_MESSAGES, FileServices, ftp_unavailable
from .producers import CAPABILITIES, FLIGHT_SW_VERSION, Producers
from .telemetry import DEFAULT_RATES_HZ, VehicleSnapshot
from .telemetry_streams import ON_REQUEST_RATES_HZ
from .winch import COMMANDS as WINCH_COMMANDS, STATUS_RATE_HZ as WINCH_STATUS_HZ, WINCH_COMPID, Winch

__all__ = ["Out", "MavlinkVehicle", "CAPABILITIES", "FLIGHT_SW_VERSION"]

M = C = mavlink

_MISSION_MESSAGES = ("MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_LIST",
                     "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK", "MISSION_CLEAR_ALL",
                     "MISSION_SET_CURRENT", "MISSION_WRITE_PARTIAL_LIST", "MISSION_REQUEST_PARTIAL_LIST")
_PARAM_MESSAGES = ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET")
#: ``MAV_CMD → handler``: every module's table.
COMMANDS: dict[int, CommandHandler] = {**commands.COMMANDS, **failure_policy.COMMANDS, **flight_mode_link.COMMANDS}
#: Message type → handler, for the messages the vehicle does not route to a protocol server.
MESSAGES: dict[str, MessageHandler] = {**connection.MESSAGES, **commands.MESSAGES, **offboard_messages.MESSAGES,
                                       **flight_mode_link.MESSAGES, "FILE_TRANSFER_PROTOCOL": ftp_unavailable}


@dataclass
class _Link:
    params: ParamServer
    schedule: TelemetryScheduler


class MavlinkVehicle:
    """MAVLink endpoint of one vehicle (module docstring).

    Parameters
    ----------
    autopilot : the vehicle behaviour (its mission store holds the plans).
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
        self.counters: Counter = Counter()
        self.announce = Announcements()
        self.missions = autopilot.missions
        self.mission_server = MissionServer(self.sysid, self.compid, store=self.missions, announce=self.announce)
        self._revisions = dict(self.missions.revision)
        self.command_server = CommandServer(counters=self.counters, announce=self.announce)
        self.failures = FailurePolicy(autopilot, params)    # MAV_CMD_INJECT_FAILURE
        uid = int(uid) if uid else (0x4641484558000000 | self.sysid)   # "FAHEX" + sysid
        self.produce = Producers(autopilot, clock, self.mission_server, uid, self.counters, winch)
        self.links: list[_Link] = []
        self._schedules: list[TelemetryScheduler] = []
        self.context = VehicleContext(autopilot, params, self.sysid, self.compid, clock, self._schedules,
                                      self.missions, self.produce, self.failures, self.announce, self.counters)
        for _ in range(n_links):
            self.add_link()
        self._file_services: FileServices | None = None
        self._peer_link: dict[tuple[int, int], int] = {}
        self._mc_key: tuple | None = None
        self._routes: dict[str, Callable[[Any, float, int], list[Out]]] = {
            "COMMAND_LONG": self._on_command, "COMMAND_INT": self._on_command,
            **dict.fromkeys(_PARAM_MESSAGES, self._on_param), **dict.fromkeys(_MISSION_MESSAGES, self._on_mission)}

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
        link = _Link(ParamServer(self.params, self.sysid, self.compid), TelemetryScheduler(self.rates))
        self.links.append(link)
        self._schedules.append(link.schedule)
        return len(self.links) - 1

    @property
    def commands(self) -> frozenset[int]:
        """The ``MAV_CMD`` numbers the vehicle executes (any other command is UNSUPPORTED)."""
        return frozenset(COMMANDS)

    @property
    def file_services(self) -> FileServices | None:
        """Flight logs (LOG_*) and MAVFTP (:mod:`.file_services`), set by the daemon; None: FTP requests get a NAK."""
        return self._file_services

    @file_services.setter
    def file_services(self, services: FileServices | None) -> None:
        self._file_services = services
        self.produce.ftp = services is not None

    def preload(self, mission: Mission) -> tuple[bool, str]:
        """Install a mission read from a file (as if uploaded). Returns (ok, reason)."""
        verdict, _ = self.mission_server.set_plan(mission)
        self._plans_changed()
        return verdict.ok, verdict.reason

    @property
    def signal_lost(self) -> bool:
        """The MAVLink signal is failed (MAV_CMD_INJECT_FAILURE): nothing goes in or out."""
        return self.failures.signal_lost

    @signal_lost.setter
    def signal_lost(self, lost: bool) -> None:
        self.failures.signal_lost = bool(lost)

    def take_announcements(self) -> list[Event]:
        """What the vehicle announced since the last call, as typed events (module docstring): a
        :class:`~fahex_sitl.mavlink.messages.StatusText` per STATUSTEXT, :class:`ItemReached` and
        :class:`LandedChanged`."""
        said = self.announce.take()
        if self.winch is not None:
            more = self.winch.announce.take()
            if more:
                said = said + more
        return said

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
        if self._file_services is not None and kind in FILE_MESSAGES:
            return [Out(ln, m) for ln, m in self._file_services.handle(msg, now, link)]
        route = self._routes.get(kind)
        if route is not None:
            out = route(msg, now, link)
        else:
            handler = MESSAGES.get(kind)
            if handler is None:
                self.counters["rx_ignored"] += 1
                return []
            out = handler(self.context, msg, now, link)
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
            self.mission_server.tick(now)
            return []
        for m in self.mission_server.tick(now):
            out.append(Out(self._route(m), m))
        out += self._sync_mission(now)
        out += [Out(None, m) for m in flight_mode_link.extra_telemetry(self.context, now)]
        out += self._telemetry(now)
        if self._file_services is not None:
            out += [Out(ln, m) for ln, m in self._file_services.tick(now)]
        return out

    def next_due(self) -> float:
        """Wall time of the next scheduled telemetry message on any link (soon, while a file transfer streams)."""
        due = min((ln.schedule.next_due() for ln in self.links), default=math.inf)
        if self._file_services is not None and self._file_services.busy():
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
        return self.produce.snapshot(now)

    def heartbeat(self, now: float) -> Any:
        """HEARTBEAT: hexarotor, PX4, custom mode, armed flag, system status (docs/mavlink.md)."""
        return self.produce(C.MAVLINK_MSG_ID_HEARTBEAT, now)

    def autopilot_version(self, now: float) -> Any:
        """AUTOPILOT_VERSION (capabilities, PX4-style version, non-zero uid)."""
        return self.produce.autopilot_version(now)

    # ---- events --------------------------------------------------------------------------------------------------
    def _convert(self, events: list[Event], now: float) -> list[Out]:
        out: list[Out] = []
        hb = False
        for ev in events:
            if isinstance(ev, StatusText):
                out.append(Out(None, self.announce.say(ev.text, ev.severity)))
            elif isinstance(ev, ItemReached):
                self.announce.note(ev)
                out.append(Out(None, M.MAVLink_mission_item_reached_message(ev.seq)))
            elif isinstance(ev, CurrentItem):
                if ev.seq < len(self.missions.mission):
                    out.append(Out(None, self.mission_server.mission_current(ev.seq)))
                self.missions.mission_mode = self._mission_mode()
            elif isinstance(ev, (ModeChanged, ArmedChanged)):
                hb = True
            elif isinstance(ev, HomeChanged):
                out.append(Out(None, self.produce(C.MAVLINK_MSG_ID_HOME_POSITION, now)))
            elif isinstance(ev, LandedChanged):
                self.announce.note(ev)
                out.append(Out(None, self.produce(C.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, now)))
        if hb:
            out.append(Out(None, self.heartbeat(now)))
        return out

    # ---- mission bookkeeping -------------------------------------------------------------------------------------
    def _sync_mission(self, now: float) -> list[Out]:
        """The mission mode into the store; a MISSION_CURRENT when anything it carries changed."""
        st = self.missions
        st.mission_mode = mode = self._mission_mode()
        key = (st.current_seq, len(st.mission), st.mission_state, mode)
        if key != self._mc_key:
            self._mc_key = key
            return [Out(None, self.mission_server.mission_current())]
        return []

    def _mission_mode(self) -> int:
        """``MISSION_CURRENT.mission_mode``: 1 in mission mode, 2 (suspended) in any other."""
        return MISSION_MODE_ACTIVE if self.ap.mode == FlightMode.MISSION else MISSION_MODE_SUSPENDED

    def _plans_changed(self) -> None:
        """Hand the autopilot each plan replaced in the store since the last look (an upload, a clear, a preload)."""
        rev = self.missions.revision
        if rev == self._revisions:
            return
        if rev[C.MAV_MISSION_TYPE_MISSION] != self._revisions[C.MAV_MISSION_TYPE_MISSION]:
            self.ap.set_mission(self.missions.mission)
        if rev[C.MAV_MISSION_TYPE_FENCE] != self._revisions[C.MAV_MISSION_TYPE_FENCE]:
            self.ap.set_fence(self.missions.plan(C.MAV_MISSION_TYPE_FENCE))
        self._revisions = dict(rev)

    # ---- routed messages -----------------------------------------------------------------------------------------
    def for_us(self, msg: Any) -> bool:
        """Whether a message with target fields is addressed to this vehicle (or to every one)."""
        return self.context.for_us(msg)

    def _on_command(self, msg: Any, now: float, link: int) -> list[Out]:
        if self.winch is not None and msg.target_component == WINCH_COMPID and msg.target_system in (0, self.sysid):
            return self._execute(self.winch.command_server, WINCH_COMMANDS, self.winch.execute, msg, now, link)
        if not self.context.for_us(msg):
            return []
        return self._execute(self.command_server, COMMANDS, self._command, msg, now, link)

    def _command(self, cmd: Command, now: float, link: int) -> tuple[Verdict, list[Out]]:
        return COMMANDS[cmd.command](self.context, cmd, now, link)

    @staticmethod
    def _execute(server: CommandServer, known: Container[int],
                 run: Callable[[Command, float, int], tuple[Verdict, list[Out]]], msg: Any, now: float,
                 link: int) -> list[Out]:
        """One command through ``server`` (normalised, de-duplicated, checked, acknowledged; UNSUPPORTED unless in
        ``known``), executed by ``run``; malformed parameters are DENIED, never a crash."""
        cmd, answered = server.receive(msg, now, link, known)
        if answered is not None:
            return answered
        try:
            verdict, extra = run(cmd, now, link)
        except MALFORMED as err:
            return server.failed(cmd, err, now, link)
        return server.answer(cmd, int(verdict.result), verdict.text, now, link) + list(extra)

    def _on_param(self, msg: Any, now: float, link: int) -> list[Out]:
        return [Out(link, m) for m in self.links[link].params.handle(msg, now)]

    def _on_mission(self, msg: Any, now: float, link: int) -> list[Out]:
        if msg.get_type() == "MISSION_SET_CURRENT":   # the executor's business (it flies to the new item)
            out = commands.mission_set_current(self.context, msg, now, link)
        else:
            out = []
            for m in self.mission_server.handle(msg, now):
                out.append(Out(link if getattr(m, "target_system", None) is not None else None, m))
            self._plans_changed()
        out += self._sync_mission(now)
        return out
