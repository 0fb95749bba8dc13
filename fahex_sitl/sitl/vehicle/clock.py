"""The vehicle's wall clock: one boot clock for every MAVLink timestamp and protocol timer.

Two clocks, kept apart on purpose (docs/vehicle.md §5, docs/mavlink.md):

- **Wall clock** (:class:`BootClock`): every MAVLink timestamp (``time_boot_ms``, ``time_usec``, TIMESYNC) and every
  protocol timer (telemetry intervals, mission and parameter retries, command de-duplication, link loss) runs on it,
  because ground-control clients time out on their own wall clock whatever the simulation speed. It is monotonic
  (``time.monotonic``), so ``time_boot_ms`` never jumps back (MAVProxy warns "Time has wrapped" when it does).
- **Simulation clock**: ``ClosedLoop.t``, advanced in fixed ticks; vehicle behaviour (hold times, delays,
  auto-disarm after landing) uses it.

The daemon's pacer (:mod:`fahex_sitl.sitl.process.pacer`) ties the two.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

__all__ = ["BootClock"]


@dataclass
class BootClock:
    """Monotonic wall-clock time since the daemon started.

    Parameters
    ----------
    source : a monotonic clock in seconds (default ``time.monotonic``; tests pass a fake).
    unix_source : wall clock in seconds since the Unix epoch, for ``SYSTEM_TIME`` and the tlog.
    """

    source: Callable[[], float] = time.monotonic
    unix_source: Callable[[], float] = time.time
    t0: float = field(default=math.nan)

    def __post_init__(self) -> None:
        if math.isnan(self.t0):
            self.t0 = self.source()

    def now(self) -> float:
        """Seconds since boot (wall clock, monotonic)."""
        return self.source() - self.t0

    def time_boot_ms(self, now: float | None = None) -> int:
        """``time_boot_ms`` field value (uint32, wraps after 49 days)."""
        t = self.now() if now is None else now
        return int(t * 1e3) & 0xFFFFFFFF

    def time_usec(self, now: float | None = None) -> int:
        """``time_usec`` field value: microseconds since boot (uint64)."""
        t = self.now() if now is None else now
        return int(t * 1e6)

    def time_ns(self, now: float | None = None) -> int:
        """Nanoseconds since boot, for TIMESYNC (int64)."""
        t = self.now() if now is None else now
        return int(t * 1e9)

    def stamps(self, now: float) -> tuple[int, int, int]:
        """(``time_boot_ms``, ``time_usec``, Unix µs) at wall time ``now``: the timestamps of one telemetry step."""
        return int(now * 1e3) & 0xFFFFFFFF, int(now * 1e6), int(self.unix_source() * 1e6)

    def unix_usec(self) -> int:
        """Microseconds since the Unix epoch (``SYSTEM_TIME.time_unix_usec``, tlog timestamps)."""
        return int(self.unix_source() * 1e6)
