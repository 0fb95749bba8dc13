"""A small ground-station client that retries like QGroundControl does, for tests over a lossy link.

Mission upload (QGC ``PlanManager``: 1500 ms ack timeout, 250 ms item retry, 5 retries): answer every
``MISSION_REQUEST_INT`` with the item asked for; if the vehicle stays silent, re-send what it last needed (the
``MISSION_COUNT`` before the first request, the last item while waiting for the final ``MISSION_ACK``, whose repetition
the vehicle promises); if the vehicle gave up (``MISSION_ACK`` error, or no progress for ``stall_s``), start the upload
again from ``MISSION_COUNT``. Download: ``MISSION_REQUEST_LIST`` and every ``MISSION_REQUEST_INT`` re-sent on timeout.
Every wait keeps sending GCS heartbeats, so the link-loss failsafe never fires by accident.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from fahex_sitl.mission.items import Mission, MissionItem
from sitl_helpers import mavlink


@dataclass
class RetryStats:
    """What the client had to do: sends of each kind and restarts of the whole transfer."""

    sent: int = 0
    resends: int = 0
    restarts: int = 0


class RetryingGcs:
    """Wraps a pymavlink connection (``conn.target_system`` already known from a heartbeat).

    Parameters
    ----------
    conn : pymavlink connection
    retry_s : float
        Re-send timeout (250 ms, as QGC's item retry).
    stall_s : float
        No progress for this long ⇒ restart the transfer.
    """

    def __init__(self, conn, retry_s: float = 0.25, stall_s: float = 2.0):
        self.conn = conn
        self.retry_s = retry_s
        self.stall_s = stall_s
        self.stats = RetryStats()
        self._last_hb = 0.0

    # ---- plumbing ------------------------------------------------------------------------------------------------
    def _keepalive(self) -> None:
        if time.monotonic() - self._last_hb > 0.5:
            self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            self._last_hb = time.monotonic()

    def recv(self, types, timeout: float):
        """The next message of ``types`` from the vehicle and addressed to us (or None after ``timeout``)."""
        deadline = time.monotonic() + timeout
        me = self.conn.mav.srcSystem
        while True:
            self._keepalive()
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            m = self.conn.recv_match(type=types, blocking=True, timeout=min(left, 0.05))
            if m is None or m.get_srcSystem() != self.conn.target_system:
                continue
            if getattr(m, "target_system", me) not in (me, 0):
                continue
            return m

    def _send(self, msg, resend: bool = False) -> None:
        self.conn.mav.send(msg)
        self.stats.sent += 1
        self.stats.resends += int(resend)

    # ---- mission -------------------------------------------------------------------------------------------------
    def upload(self, mission: Mission, timeout: float = 60.0) -> int:
        """Upload ``mission``; returns the final ``MISSION_ACK.type`` (0 = accepted). TimeoutError after ``timeout``."""
        c = self.conn
        ts, tc = c.target_system, c.target_component
        n = len(mission)
        count = mavlink.MAVLink_mission_count_message(ts, tc, n, 0)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self._send(count)
            last_sent = progress = time.monotonic()
            highest = -1                                     # highest seq requested in this attempt
            restart = False
            while not restart and time.monotonic() < deadline:
                m = self.recv(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], self.retry_s)
                now = time.monotonic()
                if m is None:
                    if now - progress > self.stall_s:
                        restart = True
                    elif now - last_sent > self.retry_s:     # vehicle silent: re-send what it last needed
                        self._send(count if highest < 0 else mission[highest].to_mission_item_int(ts, tc), True)
                        last_sent = now
                    continue
                if m.get_type() == "MISSION_ACK":
                    if m.type == mavlink.MAV_MISSION_ACCEPTED and highest == n - 1:
                        return m.type
                    if m.type in (mavlink.MAV_MISSION_OPERATION_CANCELLED, mavlink.MAV_MISSION_ERROR):
                        restart = True                       # the vehicle gave up (or a stale ack): again
                        continue
                    if m.type == mavlink.MAV_MISSION_ACCEPTED:
                        continue                             # a stale ack of an earlier attempt
                    return m.type
                if not 0 <= m.seq < n:
                    continue
                if m.seq > highest:
                    highest, progress = m.seq, now
                self._send(mission[m.seq].to_mission_item_int(ts, tc))
                last_sent = now
            self.stats.restarts += 1
        raise TimeoutError("mission upload did not finish")

    def download(self, timeout: float = 60.0) -> Mission:
        """Download the flight plan; returns it (items with ``current`` = 0)."""
        c = self.conn
        ts, tc = c.target_system, c.target_component
        deadline = time.monotonic() + timeout
        cnt = None
        while cnt is None:
            if time.monotonic() > deadline:
                raise TimeoutError("no MISSION_COUNT")
            self._send(mavlink.MAVLink_mission_request_list_message(ts, tc, 0), cnt is not None)
            cnt = self.recv("MISSION_COUNT", self.retry_s * 2)
        items: list[MissionItem] = []
        for seq in range(cnt.count):
            got = None
            first = True
            while got is None:
                if time.monotonic() > deadline:
                    raise TimeoutError(f"item {seq} not downloaded")
                self._send(mavlink.MAVLink_mission_request_int_message(ts, tc, seq, 0), not first)
                first = False
                t_end = time.monotonic() + self.retry_s
                while got is None and time.monotonic() < t_end:
                    m = self.recv("MISSION_ITEM_INT", t_end - time.monotonic())
                    if m is not None and m.seq == seq:
                        got = m
            items.append(MissionItem.from_mission_item_int(got).replace(current=0))
        for _ in range(3):          # the final ack may be lost; the vehicle times the snapshot out anyway
            self._send(mavlink.MAVLink_mission_ack_message(ts, tc, 0, 0))
        return Mission(tuple(items))

    # ---- commands ------------------------------------------------------------------------------------------------
    def command_acked(self, cmd: int, params: tuple[float, ...], confirmation: int, timeout: float = 20.0) -> int:
        """Send one COMMAND_LONG with ``confirmation`` every ``retry_s`` until a COMMAND_ACK for ``cmd`` arrives;
        returns its result.

        A lost packet is re-sent identically; for ``confirmation`` 0 that re-send is a new command, so use it
        only with commands that are idempotent in effect (the vehicle cannot tell a network duplicate of a
        first send from a new command).
        """
        c = self.conn
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        msg = mavlink.MAVLink_command_long_message(c.target_system, c.target_component, cmd, confirmation, *p)
        deadline = time.monotonic() + timeout
        first = True
        while time.monotonic() < deadline:
            self._send(msg, not first)
            first = False
            t_end = time.monotonic() + self.retry_s
            while time.monotonic() < t_end:
                m = self.recv("COMMAND_ACK", t_end - time.monotonic())
                if m is not None and m.command == cmd:
                    return m.result
        raise TimeoutError(f"no COMMAND_ACK for {cmd}")
