"""Per-link telemetry schedules on the wall clock, with MAVLink's SET_MESSAGE_INTERVAL semantics (no vehicle
knowledge: the table of default rates says which messages a link can stream).

Schedules accumulate (``next += interval``), so a rate is exact on average: after a short stall of the process
(another program took the CPU) the late messages follow at once, one per loop iteration; after a long one (more than
``max_debt_s`` and more than one interval behind) the debt is dropped instead of bursting.
"""

from __future__ import annotations

import math

__all__ = ["TelemetryScheduler", "MIN_INTERVAL_S"]

#: 500 Hz: the fastest a stream may be asked for
MIN_INTERVAL_S = 0.002
_INT32_MAX = 2**31 - 1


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
                interval = max(interval_us * 1e-6, MIN_INTERVAL_S)
            self._interval[msg_id] = interval
            self._next[msg_id] = now  # first one at once, then every interval
        self._earliest = -math.inf
        return True

    def set_rate(self, msg_id: int, hz: float, now: float) -> bool:
        """Convenience: rate in Hz (≤ 0: off)."""
        return self.set_interval(msg_id, 1e6 / hz if hz > 0 else -1, now)

    def interval_us(self, msg_id: int) -> int:
        """GET_MESSAGE_INTERVAL semantics: µs, −1 if off, 0 if we cannot stream it; at most ``INT32_MAX``
        (MESSAGE_INTERVAL's field), whatever interval was set."""
        if int(msg_id) not in self.defaults:
            return 0
        iv = self._interval.get(int(msg_id))
        return -1 if iv is None else min(int(round(iv * 1e6)), _INT32_MAX)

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
