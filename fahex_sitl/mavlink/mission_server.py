"""Vehicle side of the MAVLink mission protocol (devguide services/mission.md, PX4 semantics) as a state machine.

:class:`MissionServer` owns no socket and reads no clock: feed it every received message with
:meth:`MissionServer.handle` and call :meth:`MissionServer.tick` regularly (≥ 20 Hz) with the current *wall-clock*
time; both return the messages to send. Messages with ``target_system``/``target_component`` fields are addressed to
the requester; ``MISSION_CURRENT`` and ``STATUSTEXT`` are broadcasts (the link owner sends them to every peer).

Behaviour
---------
Upload (GCS → vehicle)
    ``MISSION_COUNT(n)`` → ``MISSION_REQUEST_INT(0)`` … each expected ``MISSION_ITEM_INT`` (or legacy
    ``MISSION_ITEM``) is checked on arrival (:func:`~fahex_sitl.mission.items.check_item`); a bad item ends the
    upload with its ``MISSION_ACK`` error code. After the last item the whole plan is validated and, only if it
    passes, atomically replaces the stored plan (``MISSION_ACK(ACCEPTED)``); on any failure, cancel or timeout the
    old plan stays. ``n = 0`` clears the plan. ``n > max_items`` → ``MAV_MISSION_NO_SPACE``.
    We always request with ``MISSION_REQUEST_INT`` (MAVSDK NACKs legacy ``MISSION_REQUEST`` from non-ArduPilot
    vehicles, docs/mavlink.md).
Out-of-order or duplicate items
    are dropped and the expected item is re-requested at once. Such a re-request counts as a retry, so a peer that
    never sends the expected item is cancelled like a silent one.
Timeouts
    The pending request is re-sent every ``item_timeout_s`` (250 ms) up to ``max_retries`` (5) times; one more
    timeout (1.5 s without progress in total) ends the upload with ``MISSION_ACK(OPERATION_CANCELLED)``. A
    ``MISSION_ACK`` with an error from the uploader cancels too (devguide "Canceling Operations").
One uploader at a time
    While an upload runs, ``MISSION_COUNT``, items and ``MISSION_CLEAR_ALL`` from any other (sysid, compid) get
    ``MISSION_ACK(DENIED)``; a new ``MISSION_COUNT`` from the uploader restarts its upload.
Late duplicate of the last item
    If our final ACK was lost and the uploader re-sends its last item, the ACK is repeated.
Download (vehicle → GCS)
    ``MISSION_REQUEST_LIST`` → ``MISSION_COUNT``; ``MISSION_REQUEST_INT(seq)`` → ``MISSION_ITEM_INT`` and legacy
    ``MISSION_REQUEST(seq)`` → ``MISSION_ITEM`` (``current = 1`` on the current item). ``seq ≥ count`` →
    ``MISSION_ACK(INVALID_SEQUENCE)``. ``MISSION_REQUEST_LIST`` takes a snapshot of the plan for that peer, so a
    download that overlaps an upload from another GCS stays consistent; the snapshot ends with the GCS's
    ``MISSION_ACK``, after ``download_timeout_s`` without requests, or when that GCS itself replaces the plan.
Clear, set current
    ``MISSION_CLEAR_ALL(type)`` (``MAV_MISSION_TYPE_ALL`` clears all three) → ``MISSION_ACK(ACCEPTED)``.
    ``MISSION_SET_CURRENT(seq)`` → broadcast ``MISSION_CURRENT``; an invalid seq → ``STATUSTEXT``, no change.
    :meth:`MissionServer.set_current` is the same for a caller without the message; with an executor attached it
    only checks ``seq`` and hands it to ``on_current`` (the executor owns the current item).
Plan types
    MISSION (0), FENCE (1) and RALLY (2) are stored as three independent plans (the accepted fence is the
    geofence the vehicle checks; an empty fence/rally plan answers ``MISSION_COUNT(0)``, which is what QGC expects on
    connect). Any other ``mission_type`` → ``MAV_MISSION_UNSUPPORTED``. Partial lists → ``MAV_MISSION_UNSUPPORTED``.
Addressing
    Requests are accepted when ``target_system`` is ours or 0 and ``target_component`` is ours or 0
    (MAVProxy sends its first messages to 0:0); anything else is ignored.

Storage: the plans, the current item and the mission state live in a
:class:`~fahex_sitl.mission.store.MissionStore` (given, or the server's own): an accepted upload or a clear replaces
a plan there, ``MISSION_CURRENT`` reports the progress kept there (whoever executes the mission writes it), and
``MISSION_SET_CURRENT`` sets the store's current item. The texts sent (STATUSTEXT) are kept as said in
:attr:`MissionServer.announce`.

Note: pymavlink 2.4.50's ``common`` has no ``opaque_id`` fields (MISSION_COUNT/ACK) nor ``mission_id`` in
MISSION_CURRENT; we do not support plan-change detection (which the devguide makes optional).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

from pymavlink.dialects.v20 import common as mavlink

from ..mission.items import (
    DEFAULT_MAX_ITEMS, MISSION_TYPES, Mission, MissionItem, MissionItemError, ValidationResult, check_item,
    item_from_message,
)
from ..mission.store import MissionStore
from .messages import Announcements, mission_current_msg

__all__ = ["MissionServer"]

Peer = tuple[int, int]
_MISSION = mavlink.MAV_MISSION_TYPE_MISSION
_MAX_SNAPSHOTS = 8


@dataclass
class _Upload:
    """An upload in progress (mutable, owned by the server)."""

    peer: Peer
    mission_type: int
    count: int
    deadline_s: float
    items: list[MissionItem] = field(default_factory=list)
    retries: int = 0


@dataclass
class _Snapshot:
    """The plan a peer is downloading."""

    plan: Mission
    last_s: float


class MissionServer:
    """Mission protocol state machine (see module docstring).

    Parameters
    ----------
    sysid, compid : our MAVLink address (PX4 flavour: 1, 1).
    max_items : capacity of each plan.
    item_timeout_s : time before a pending ``MISSION_REQUEST_INT`` is re-sent (devguide: 250 ms).
    max_retries : re-sends before the upload is cancelled (devguide: 5).
    download_timeout_s : idle time after which a download snapshot is dropped.
    store : where the plans and the mission's progress live (default: a store of the server's own).
    announce : keeps the texts the server sends (default: its own).
    """

    def __init__(self, sysid: int = 1, compid: int = 1, *, max_items: int = DEFAULT_MAX_ITEMS,
                 item_timeout_s: float = 0.25, max_retries: int = 5, download_timeout_s: float = 5.0,
                 store: MissionStore | None = None, announce: Announcements | None = None):
        if not (1 <= sysid <= 255 and 0 <= compid <= 255):
            raise ValueError(f"bad MAVLink address {sysid}:{compid}")
        self.sysid = sysid
        self.compid = compid
        self.max_items = int(max_items)
        self.item_timeout_s = float(item_timeout_s)
        self.max_retries = int(max_retries)
        self.download_timeout_s = float(download_timeout_s)
        self.store = MissionStore() if store is None else store
        self.announce = Announcements() if announce is None else announce
        self._upload: _Upload | None = None
        self._last_upload: tuple[Peer, int, int] | None = None  # (peer, mission_type, count) of the last accept
        self._snapshots: dict[tuple[int, int, int], _Snapshot] = {}
        self._handlers: dict[str, Callable[[Any, Peer, float], list]] = {
            "MISSION_COUNT": self._on_count,
            "MISSION_ITEM_INT": self._on_item,
            "MISSION_ITEM": self._on_item,
            "MISSION_REQUEST_LIST": self._on_request_list,
            "MISSION_REQUEST_INT": self._on_request,
            "MISSION_REQUEST": self._on_request,
            "MISSION_ACK": self._on_ack,
            "MISSION_CLEAR_ALL": self._on_clear_all,
            "MISSION_SET_CURRENT": self._on_set_current,
            "MISSION_WRITE_PARTIAL_LIST": self._on_partial,
            "MISSION_REQUEST_PARTIAL_LIST": self._on_partial,
        }

    # --- public state -------------------------------------------------------------------------------------------
    @property
    def mission(self) -> Mission:
        """The stored flight plan (``MAV_MISSION_TYPE_MISSION``)."""
        return self.store.mission

    def plan(self, mission_type: int) -> Mission:
        """The stored plan of a type (MISSION, FENCE or RALLY)."""
        return self.store.plan(mission_type)

    @property
    def current_seq(self) -> int:
        """Index of the current flight-plan item (0 when the plan is empty), as the store has it."""
        return self.store.current_seq

    @property
    def mission_version(self) -> int:
        """Incremented each time any plan is replaced or cleared (the store's version)."""
        return self.store.version

    @property
    def upload_in_progress(self) -> bool:
        """True while an upload is being received."""
        return self._upload is not None

    def mission_current(self, seq: int | None = None) -> mavlink.MAVLink_mission_current_message:
        """``MISSION_CURRENT`` for the stored plan, to stream at ~1 Hz (``seq``: announce that item instead of the
        current one, e.g. each item an executor passed through within one update)."""
        st = self.store
        seq = st.current_seq if seq is None else seq
        return mission_current_msg(seq, len(st.mission), st.mission_state, st.mission_mode)

    def set_current(self, seq: int) -> tuple[bool, list]:
        """Make ``seq`` the store's current item (``MISSION_SET_CURRENT``).

        Returns
        -------
        (ok, messages) : ``ok`` is False if ``seq`` is not in the plan; ``messages`` is the ``MISSION_CURRENT``
            broadcast on success, a ``STATUSTEXT`` on failure.
        """
        n = len(self.mission)
        if not (0 <= seq < n):
            return False, [self.announce.say(f"Set current: item {seq} not in mission ({n} items)")]
        self.store.current_seq = int(seq)
        return True, [self.mission_current(seq)]

    def set_plan(self, plan: Mission) -> tuple[ValidationResult, list]:
        """Replace a plan locally (e.g. loaded from a file at start-up) if it validates.

        Returns
        -------
        (verdict, messages) : the validation result and, on success, the ``MISSION_CURRENT`` broadcast.
        """
        verdict = plan.validate(self.max_items)
        if not verdict.ok:
            return verdict, []
        return verdict, self._install(plan)

    # --- protocol -----------------------------------------------------------------------------------------------
    def handle(self, msg: Any, now_s: float) -> list:
        """Process one received message.

        Parameters
        ----------
        msg : a pymavlink message of any dialect; non-mission messages are ignored.
        now_s : current wall-clock time (s, any epoch, monotonic).

        Returns
        -------
        list of pymavlink messages to send.
        """
        handler = self._handlers.get(msg.get_type())
        if handler is None or not self._for_us(msg):
            return []
        peer = (int(msg.get_srcSystem()), int(msg.get_srcComponent()))
        return handler(msg, peer, float(now_s))

    def tick(self, now_s: float) -> list:
        """Advance timers: re-send the pending request or cancel a stalled upload; expire download snapshots."""
        out: list = []
        up = self._upload
        if up is not None and now_s >= up.deadline_s:
            if up.retries < self.max_retries:
                up.retries += 1
                up.deadline_s = now_s + self.item_timeout_s
                out.append(self._request(up))
            else:
                self._upload = None
                out.append(self._ack(up.peer, mavlink.MAV_MISSION_OPERATION_CANCELLED, up.mission_type))
                out.append(self.announce.say(f"Mission upload timed out at item {len(up.items)}/{up.count}"))
        for key in [k for k, s in self._snapshots.items() if now_s - s.last_s > self.download_timeout_s]:
            del self._snapshots[key]
        return out

    # --- helpers ------------------------------------------------------------------------------------------------
    def _for_us(self, msg: Any) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, self.sysid) and tc in (0, self.compid)

    @staticmethod
    def _ack(peer: Peer, result: int, mission_type: int) -> mavlink.MAVLink_mission_ack_message:
        return mavlink.MAVLink_mission_ack_message(peer[0], peer[1], result, mission_type)

    @staticmethod
    def _request(up: _Upload) -> mavlink.MAVLink_mission_request_int_message:
        return mavlink.MAVLink_mission_request_int_message(up.peer[0], up.peer[1], len(up.items), up.mission_type)

    def _install(self, plan: Mission, current_seq: int = 0, peer: Peer | None = None) -> list:
        """Replace a stored plan (already validated); returns the broadcasts to send.

        ``peer`` (the GCS that caused the change) loses its download snapshot of that type, so its next request
        sees its own new plan; other peers keep theirs.
        """
        mt = plan.mission_type
        self.store.replace(plan, current_seq)
        if peer is not None:
            self._snapshots.pop((peer[0], peer[1], mt), None)
        self._last_upload = None
        return [self.mission_current()] if mt == _MISSION else []

    def _reject(self, up: _Upload, result: int, reason: str) -> list:
        self._upload = None
        return [self._ack(up.peer, result, up.mission_type), self.announce.say(f"Mission rejected: {reason}")]

    # --- handlers -----------------------------------------------------------------------------------------------
    def _on_count(self, msg: Any, peer: Peer, now_s: float) -> list:
        mt = getattr(msg, "mission_type", _MISSION)
        up = self._upload
        if up is not None and up.peer != peer:
            return [self._ack(peer, mavlink.MAV_MISSION_DENIED, mt)]
        if mt not in MISSION_TYPES:
            self._upload = None
            return [self._ack(peer, mavlink.MAV_MISSION_UNSUPPORTED, mt)]
        count = int(msg.count)
        if count > self.max_items:
            self._upload = None
            return [self._ack(peer, mavlink.MAV_MISSION_NO_SPACE, mt),
                    self.announce.say(f"Mission rejected: {count} items, max {self.max_items}")]
        if count == 0:
            self._upload = None
            out = self._install(Mission((), mt), peer=peer)
            return [self._ack(peer, mavlink.MAV_MISSION_ACCEPTED, mt)] + out
        self._upload = _Upload(peer, mt, count, now_s + self.item_timeout_s)
        return [self._request(self._upload)]

    def _on_item(self, msg: Any, peer: Peer, now_s: float) -> list:
        mt = getattr(msg, "mission_type", _MISSION)
        up = self._upload
        if up is None:
            if self._last_upload == (peer, mt, int(msg.seq) + 1):
                return [self._ack(peer, mavlink.MAV_MISSION_ACCEPTED, mt)]  # our final ACK was lost
            return [self._ack(peer, mavlink.MAV_MISSION_ERROR, mt)]  # no upload in progress
        if up.peer != peer:
            return [self._ack(peer, mavlink.MAV_MISSION_DENIED, mt)]
        if int(msg.seq) != len(up.items) or mt != up.mission_type:
            up.retries += 1
            if up.retries > self.max_retries:
                self._upload = None
                return [self._ack(up.peer, mavlink.MAV_MISSION_OPERATION_CANCELLED, up.mission_type),
                        self.announce.say(f"Mission upload cancelled: item {len(up.items)} never came")]
            up.deadline_s = now_s + self.item_timeout_s
            return [self._request(up)]
        try:
            item = item_from_message(msg)
        except MissionItemError as err:
            return self._reject(up, err.result, str(err))
        verdict = check_item(item)
        if not verdict.ok:
            return self._reject(up, verdict.result, f"item {item.seq}: {verdict.reason}")
        up.items.append(item)
        up.retries = 0
        if len(up.items) < up.count:
            up.deadline_s = now_s + self.item_timeout_s
            return [self._request(up)]
        plan = Mission(tuple(up.items), up.mission_type)
        verdict = plan.validate(self.max_items)
        if not verdict.ok:
            where = f"item {verdict.seq}: " if verdict.seq is not None else ""
            return self._reject(up, verdict.result, where + verdict.reason)
        self._upload = None
        current = next((it.seq for it in plan if it.current), 0)
        out = [self._ack(peer, mavlink.MAV_MISSION_ACCEPTED, up.mission_type)] + self._install(plan, current, peer)
        self._last_upload = (peer, up.mission_type, up.count)
        return out

    def _on_request_list(self, msg: Any, peer: Peer, now_s: float) -> list:
        mt = getattr(msg, "mission_type", _MISSION)
        if mt not in MISSION_TYPES:
            return [self._ack(peer, mavlink.MAV_MISSION_UNSUPPORTED, mt)]
        plan = self.store.plan(mt)
        key = (peer[0], peer[1], mt)
        self._snapshots.pop(key, None)
        if len(self._snapshots) >= _MAX_SNAPSHOTS:
            oldest = min(self._snapshots, key=lambda k: self._snapshots[k].last_s)
            del self._snapshots[oldest]
        self._snapshots[key] = _Snapshot(plan, now_s)
        return [mavlink.MAVLink_mission_count_message(peer[0], peer[1], len(plan), mt)]

    def _on_request(self, msg: Any, peer: Peer, now_s: float) -> list:
        mt = getattr(msg, "mission_type", _MISSION)
        if mt not in MISSION_TYPES:
            return [self._ack(peer, mavlink.MAV_MISSION_UNSUPPORTED, mt)]
        snap = self._snapshots.get((peer[0], peer[1], mt))
        if snap is not None:
            snap.last_s = now_s
            plan = snap.plan
        else:
            plan = self.store.plan(mt)
        seq = int(msg.seq)
        if seq >= len(plan):
            return [self._ack(peer, mavlink.MAV_MISSION_INVALID_SEQUENCE, mt)]
        item = plan[seq]
        current = int(mt == _MISSION and plan is self.mission and seq == self.store.current_seq)
        if msg.get_type() == "MISSION_REQUEST_INT":
            return [item.to_mission_item_int(peer[0], peer[1], current)]
        return [item.to_mission_item(peer[0], peer[1], current)]

    def _on_ack(self, msg: Any, peer: Peer, now_s: float) -> list:
        mt = getattr(msg, "mission_type", _MISSION)
        up = self._upload
        if (up is not None and up.peer == peer and mt == up.mission_type
                and msg.type != mavlink.MAV_MISSION_ACCEPTED):
            self._upload = None  # the uploader cancelled (devguide "Canceling Operations"); old plan kept
            return []
        self._snapshots.pop((peer[0], peer[1], mt), None)  # end of a download
        return []

    def _on_clear_all(self, msg: Any, peer: Peer, now_s: float) -> list:
        mt = getattr(msg, "mission_type", _MISSION)
        if mt == mavlink.MAV_MISSION_TYPE_ALL:
            types = MISSION_TYPES
        elif mt in MISSION_TYPES:
            types = (mt,)
        else:
            return [self._ack(peer, mavlink.MAV_MISSION_UNSUPPORTED, mt)]
        up = self._upload
        if up is not None:
            if up.peer != peer:
                return [self._ack(peer, mavlink.MAV_MISSION_DENIED, mt)]
            if up.mission_type in types:
                self._upload = None
        out: list = []
        for t in types:
            out += self._install(Mission((), t), peer=peer)
        return [self._ack(peer, mavlink.MAV_MISSION_ACCEPTED, mt)] + out

    def _on_set_current(self, msg: Any, peer: Peer, now_s: float) -> list:
        return self.set_current(int(msg.seq))[1]

    def _on_partial(self, msg: Any, peer: Peer, now_s: float) -> list:
        mt = getattr(msg, "mission_type", _MISSION)
        return [self._ack(peer, mavlink.MAV_MISSION_UNSUPPORTED, mt)]

