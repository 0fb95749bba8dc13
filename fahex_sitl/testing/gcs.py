"""A ground station for scripts, tests and the benchmarks: one pymavlink connection and the client side of the
protocols the vehicle implements (docs/mavlink.md).

    gcs = Gcs.connect("udpout:127.0.0.1:14580")      # or Gcs(v.connect()) for a fahex_sitl.testing.Sitl
    gcs.wait_heartbeat()                              # the vehicle's sysid/compid become the target
    gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)       # COMMAND_LONG, re-sent until COMMAND_ACK
    gcs.upload_mission(mission)                       # MISSION_COUNT ... MISSION_ACK
    gcs.set_message_interval("ATTITUDE", 50.0)

Retries. ``retry_s`` None (the default) is a plain client: it answers every request of the vehicle and re-sends
nothing of a transfer. With ``retry_s`` set it retries as QGroundControl's ``PlanManager`` does (1500 ms ack
timeout, 250 ms item retry, 5 retries): if the vehicle stays silent it re-sends what the vehicle last needed (the
``MISSION_COUNT`` before the first request, the last item while waiting for the final ``MISSION_ACK``, whose
repetition the vehicle promises); if the vehicle gave up (``MISSION_ACK`` error, or no progress for ``stall_s``), it
starts the upload again from ``MISSION_COUNT``; a download re-sends ``MISSION_REQUEST_LIST`` and every
``MISSION_REQUEST_INT`` on timeout. Commands are re-sent in both cases (:meth:`Gcs.command`).

``keepalive_s``: while waiting, send a GCS heartbeat that often (None: only :meth:`Gcs.wait_heartbeat` and
:meth:`Gcs.keepalive` send them), so that the vehicle's link-loss failsafe never fires by accident.

Importing this module sets ``MAVLINK20=1`` unless set (pymavlink picks its wire version when first imported).
"""

from __future__ import annotations

import os
import struct
import time
from dataclasses import dataclass
from typing import Callable, Iterator

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

from ..mission.items import Mission, MissionItem  # noqa: E402

mavlink = mavutil.mavlink
if getattr(mavlink, "WIRE_PROTOCOL_VERSION", "1.0") != "2.0":  # pymavlink imported earlier without MAVLINK20
    from pymavlink.dialects.v20 import ardupilotmega as mavlink  # type: ignore[no-redef]

__all__ = ["Gcs", "RetryStats", "GCS_SYSID", "GCS_COMPID", "mavlink"]

#: The ground station's MAVLink ids by default (PX4's docs use 255 for QGC; 245 keeps clear of it).
GCS_SYSID = 245
GCS_COMPID = 190
_MISSION_REPLIES = ["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"]


@dataclass
class RetryStats:
    """What the client had to do: messages sent, how many of them were re-sends, restarts of a whole transfer."""

    sent: int = 0
    resends: int = 0
    restarts: int = 0


class Gcs:
    """A ground station on a pymavlink connection (``conn.target_system`` is set by :meth:`wait_heartbeat`).

    Parameters
    ----------
    conn : pymavlink connection (``mavutil.mavlink_connection``)
    retry_s : re-send timeout of mission transfers and commands (None: a plain client, see the module's text)
    stall_s : with ``retry_s``: no progress of an upload for this long ⇒ restart it
    keepalive_s : GCS heartbeat period while waiting (None: none)
    """

    def __init__(self, conn, *, retry_s: float | None = None, stall_s: float = 2.0, keepalive_s: float | None = None):
        self.conn = conn
        self.retry_s = retry_s
        self.stall_s = stall_s
        self.keepalive_s = keepalive_s
        self.stats = RetryStats()
        self._last_hb = -float("inf")

    @classmethod
    def connect(cls, url: str, sysid: int = GCS_SYSID, compid: int = GCS_COMPID, **kw) -> "Gcs":
        """A client on a new pymavlink connection (``udpout:HOST:PORT`` for a vehicle's ``--listen`` link,
        ``udpin:HOST:PORT`` for an ``--out`` link)."""
        return cls(mavutil.mavlink_connection(url, source_system=sysid, source_component=compid), **kw)

    @property
    def target(self) -> int:
        return self.conn.target_system

    def close(self) -> None:
        self.conn.close()

    # ---- sending ----------------------------------------------------------------------------------------------------
    def send(self, msg, resend: bool = False) -> None:
        self.conn.mav.send(msg)
        self.stats.sent += 1
        self.stats.resends += int(resend)

    def heartbeat(self) -> None:
        """One GCS heartbeat."""
        self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        self._last_hb = time.monotonic()

    def keepalive(self, period_s: float | None = None) -> None:
        """A heartbeat if the last one is ``period_s`` (default ``keepalive_s``, else 1 s) old."""
        period = period_s if period_s is not None else (self.keepalive_s or 1.0)
        if time.monotonic() - self._last_hb > period:
            self.heartbeat()

    # ---- receiving --------------------------------------------------------------------------------------------------
    def recv(self, types=None, timeout: float = 0.2, *, to_me: bool = True):
        """The next message of ``types`` (a name, a list, or None for any) from the target vehicle, addressed to
        us or to everyone with ``to_me``; None after ``timeout`` seconds."""
        if isinstance(types, str):
            types = (types,)
        deadline = time.monotonic() + timeout
        me = self.conn.mav.srcSystem
        while True:
            if self.keepalive_s is not None:
                self.keepalive()
            m = self.conn.recv_msg()     # one parsed message, None when nothing is left (it never blocks)
            if m is not None and self._wanted(m, types, to_me, me):
                return m
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            if m is None:
                self.conn.select(min(left, 0.05))

    def _wanted(self, m, types, to_me: bool, me: int) -> bool:
        kind = m.get_type()
        if (types is not None and kind not in types) or kind == "BAD_DATA":
            return False
        if m.get_srcSystem() != self.conn.target_system:
            return False
        return not (to_me and getattr(m, "target_system", me) not in (me, 0))

    def wait(self, types, cond: Callable = lambda m: True, timeout: float = 30.0, *, to_me: bool = True):
        """The first message of ``types`` from the vehicle for which ``cond`` holds (TimeoutError otherwise)."""
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            m = self.recv(types, min(left, 0.2), to_me=to_me)
            if m is not None and cond(m):
                return m
        raise TimeoutError(f"no {types} within {timeout} s")

    def messages(self, timeout: float) -> Iterator:
        """Every message from the vehicle that arrives within ``timeout`` seconds, as it arrives."""
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            m = self.recv(None, left, to_me=False)
            if m is None:
                return
            yield m

    def drain(self) -> int:
        """Read and drop everything already received (a client that stopped reading has a full socket buffer, and
        the kernel then drops what arrives next); returns how many messages."""
        n = 0
        while self.conn.recv_match(blocking=False) is not None:
            n += 1
        return n

    def wait_heartbeat(self, timeout: float = 60.0, sysid: int | None = None):
        """Send GCS heartbeats until a vehicle (of ``sysid``, if given) answers with its own; it becomes the
        target. A vehicle in server mode (``--listen``) learns this client from the first heartbeat."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.heartbeat()
            hb = self.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            if hb is not None and hb.type != mavlink.MAV_TYPE_GCS and (sysid is None or hb.get_srcSystem() == sysid):
                self.conn.target_system, self.conn.target_component = hb.get_srcSystem(), hb.get_srcComponent()
                return hb
        raise TimeoutError("no vehicle heartbeat")

    # ---- commands ---------------------------------------------------------------------------------------------------
    def command_message(self, cmd: int, *params: float, confirmation: int = 0):
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        return mavlink.MAVLink_command_long_message(self.conn.target_system, self.conn.target_component, cmd,
                                                    confirmation, *p)

    def command(self, cmd: int, *params: float, timeout: float = 5.0, retry_s: float | None = None,
                confirmation: int | None = None) -> int:
        """COMMAND_LONG ``cmd`` until a COMMAND_ACK for it arrives; returns its MAV_RESULT (TimeoutError after
        ``timeout``).

        It is re-sent every ``retry_s`` (default: the client's ``retry_s``, else ``timeout / 3``). ``confirmation``
        None counts up with each send (0, 1, 2, ...: a vehicle tells a re-send from a new command by it); a fixed
        ``confirmation`` re-sends the same packet, which for 0 the vehicle takes as a new command, so use that only
        with commands that are idempotent in effect.
        """
        period = retry_s or self.retry_s or timeout / 3.0
        for attempt in range(max(1, round(timeout / period))):
            conf = attempt if confirmation is None else confirmation
            self.send(self.command_message(cmd, *params, confirmation=conf), attempt > 0)
            t_end = time.monotonic() + period
            while (left := t_end - time.monotonic()) > 0:
                m = self.recv("COMMAND_ACK", left)
                if m is not None and m.command == cmd:
                    return m.result
        raise TimeoutError(f"no COMMAND_ACK for {cmd}")

    def set_message_interval(self, message: str | int, hz: float | None, timeout: float = 5.0) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL: ``message`` (name or id) at ``hz`` (0: stop it, None: its default rate);
        returns the MAV_RESULT."""
        mid = message if isinstance(message, int) else getattr(mavlink, f"MAVLINK_MSG_ID_{message}")
        interval_us = 0.0 if hz is None else (-1.0 if hz == 0 else 1e6 / float(hz))
        return self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mid, interval_us, timeout=timeout)

    # ---- parameters -------------------------------------------------------------------------------------------------
    def read_params(self, timeout: float = 30.0) -> dict[str, float]:
        """Every parameter (PARAM_REQUEST_LIST; the missing indices asked again with PARAM_REQUEST_READ)."""
        c = self.conn
        c.mav.param_request_list_send(c.target_system, c.target_component)
        got: dict[int, tuple[str, float]] = {}
        count = None
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and (count is None or len(got) < count):
            m = c.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
            if m is None:
                if count is not None:
                    for i in [i for i in range(count) if i not in got][:10]:
                        c.mav.param_request_read_send(c.target_system, c.target_component, b"", i)
                continue
            count = m.param_count
            got[m.param_index] = (m.param_id, m.param_value)
        if count is None or len(got) != count:
            raise TimeoutError(f"params {len(got)}/{count}")
        return {n: v for n, v in got.values()}

    def set_param(self, name: str, value: float, param_type: int = mavlink.MAV_PARAM_TYPE_REAL32,
                  timeout: float = 10.0) -> float:
        """PARAM_SET (an INT32 bytewise in the float, as PX4's ground stations send it), re-sent until the
        PARAM_VALUE echo shows the value; returns it."""
        c = self.conn
        is_int = param_type == mavlink.MAV_PARAM_TYPE_INT32
        wire = struct.unpack("<f", struct.pack("<i", int(value)))[0] if is_int else float(value)
        period = self.retry_s or 1.0
        deadline = time.monotonic() + timeout
        first = True
        while time.monotonic() < deadline:
            self.send(mavlink.MAVLink_param_set_message(c.target_system, c.target_component, name.encode(), wire,
                                                        param_type), not first)
            first = False
            try:
                m = self.wait("PARAM_VALUE", lambda x: x.param_id == name, timeout=period)
            except TimeoutError:
                continue
            got = struct.unpack("<i", struct.pack("<f", m.param_value))[0] if is_int else m.param_value
            if got == (int(value) if is_int else struct.unpack("<f", struct.pack("<f", float(value)))[0]):
                return got
        raise TimeoutError(f"{name} not set to {value}")

    # ---- missions ---------------------------------------------------------------------------------------------------
    def upload_mission(self, mission: Mission | list, timeout: float = 20.0) -> int:
        """Upload ``mission`` (MISSION_COUNT, then the item of every MISSION_REQUEST_INT as MISSION_ITEM_INT);
        returns the final MISSION_ACK type (0 = accepted). TimeoutError after ``timeout``."""
        c = self.conn
        n = len(mission)
        count = mavlink.MAVLink_mission_count_message(c.target_system, c.target_component, n, 0)
        self.drain()
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.send(count)
            result = self._upload_attempt(mission, count, deadline)
            if result is not None:
                return result
            self.stats.restarts += 1
        raise TimeoutError("mission upload did not finish")

    def _upload_attempt(self, mission, count, deadline: float) -> int | None:
        """One upload from MISSION_COUNT (already sent); the final ack type, or None to start again."""
        ts, tc, n = self.conn.target_system, self.conn.target_component, len(mission)
        retry = self.retry_s
        last_sent = progress = time.monotonic()
        highest = -1                                     # highest seq requested in this attempt
        while time.monotonic() < deadline:
            m = self.recv(_MISSION_REPLIES, retry if retry is not None else 0.5)
            now = time.monotonic()
            if m is None:
                if retry is not None and now - progress > self.stall_s:
                    return None
                if retry is not None and now - last_sent > retry:      # vehicle silent: re-send what it needed
                    self.send(count if highest < 0 else mission[highest].to_mission_item_int(ts, tc), True)
                    last_sent = now
                continue
            if m.get_type() == "MISSION_ACK":
                if retry is None or (m.type == mavlink.MAV_MISSION_ACCEPTED and highest == n - 1):
                    return m.type
                if m.type in (mavlink.MAV_MISSION_OPERATION_CANCELLED, mavlink.MAV_MISSION_ERROR):
                    return None                          # the vehicle gave up (or a stale ack): again
                if m.type != mavlink.MAV_MISSION_ACCEPTED:   # an accepted one here is a stale ack of an earlier try
                    return m.type
                continue
            if not 0 <= m.seq < n:
                continue
            if m.seq > highest:
                highest, progress = m.seq, now
            self.send(mission[m.seq].to_mission_item_int(ts, tc))
            last_sent = now
        return None

    def download_mission(self, timeout: float = 20.0) -> Mission:
        """Download the flight plan (MISSION_REQUEST_LIST, then MISSION_REQUEST_INT for every item); returns it
        with ``current`` = 0 on every item."""
        c = self.conn
        ts, tc = c.target_system, c.target_component
        self.drain()
        deadline = time.monotonic() + timeout
        list_retry = timeout if self.retry_s is None else 2 * self.retry_s
        cnt, first = None, True
        while cnt is None:
            if time.monotonic() > deadline:
                raise TimeoutError("no MISSION_COUNT")
            self.send(mavlink.MAVLink_mission_request_list_message(ts, tc, 0), not first)
            first = False
            cnt = self.recv("MISSION_COUNT", min(list_retry, max(deadline - time.monotonic(), 0.0)))
        items = [self._download_item(seq, deadline) for seq in range(cnt.count)]
        for _ in range(1 if self.retry_s is None else 3):   # the final ack may be lost; the vehicle times out anyway
            self.send(mavlink.MAVLink_mission_ack_message(ts, tc, 0, 0))
        return Mission(tuple(items))

    def _download_item(self, seq: int, deadline: float) -> MissionItem:
        ts, tc = self.conn.target_system, self.conn.target_component
        period = 2.0 if self.retry_s is None else self.retry_s
        first = True
        while time.monotonic() < deadline:
            self.send(mavlink.MAVLink_mission_request_int_message(ts, tc, seq, 0), not first)
            first = False
            t_end = time.monotonic() + period
            while (left := t_end - time.monotonic()) > 0:
                m = self.recv("MISSION_ITEM_INT", left)
                if m is not None and m.seq == seq:
                    return MissionItem.from_mission_item_int(m).replace(current=0)
        raise TimeoutError(f"item {seq} not downloaded")
