"""The daemon's pace: how much simulated time one compiled call advances, and when the next one is due.

:class:`Pacer` ties the simulation clock (``ClosedLoop.t``) to the wall clock
(:class:`~fahex_sitl.sitl.vehicle.clock.BootClock`): the physics may run ``speedup`` times faster than the wall clock
(or as fast as possible with ``speedup = 0``). It is ArduPilot SITL's "sleep debt" scheme: the loop is told how long
it may sleep before the next chunk of simulated time is due; when the loop falls behind by more than ``max_lag_s`` of
wall time (a slow machine, a debugger, a burst of traffic) the debt is forgiven and the schedule restarts from now,
so the simulation never sprints to catch up (the lost time is counted in :attr:`Pacer.overruns`).
:func:`chunk_ticks` sizes the chunks.
"""

from __future__ import annotations

import math

__all__ = ["Pacer", "chunk_ticks"]


def chunk_ticks(speedup: float, dt: float, wall_chunk_s: float = 0.002, min_sim_s: float = 0.004,
                max_sim_s: float = 0.04) -> int:
    """Control ticks to advance between two I/O polls.

    The chunk is about ``wall_chunk_s`` of wall time at the given speed-up, bounded to ``[min_sim_s, max_sim_s]`` of
    simulated time (4–40 ms by default, the longest being one period of the autopilot's logic at 25 Hz; a command
    never waits more than a few milliseconds of wall time). ``speedup <= 0`` (as fast as possible) takes the
    largest chunk.

    Parameters
    ----------
    speedup : simulated seconds per wall second (0: as fast as possible).
    dt : control period (s).
    """
    sim = max_sim_s if speedup <= 0 else min(max(speedup * wall_chunk_s, min_sim_s), max_sim_s)
    return max(1, int(round(sim / dt)))


class Pacer:
    """Sleep-debt pacer: when is the next chunk of simulated time due on the wall clock?

    Parameters
    ----------
    speedup : simulated seconds per wall second; 0 or less runs as fast as possible.
    max_lag_s : wall-time debt forgiven at once (the schedule restarts from now).

    Notes
    -----
    The schedule is anchored at (wall ``w0``, sim ``s0``): simulated time ``s`` is due at ``w0 + (s − s0) / speedup``.
    Changing the speed-up re-anchors at the current point, so the change is smooth.
    """

    def __init__(self, speedup: float = 1.0, max_lag_s: float = 0.2):
        self.max_lag_s = float(max_lag_s)
        self.overruns = 0
        self._anchor: tuple[float, float] | None = None
        self.speedup = float(speedup)

    @property
    def speedup(self) -> float:
        """Simulated seconds per wall second (0: as fast as possible)."""
        return self._speedup

    @speedup.setter
    def speedup(self, value: float) -> None:
        value = float(value)
        if not math.isfinite(value) or value < 0.0:
            raise ValueError(f"speed-up must be a finite number >= 0, got {value}")
        self._speedup = value
        self._anchor = None  # re-anchored by the next call

    @property
    def as_fast_as_possible(self) -> bool:
        return self._speedup <= 0.0

    def wait(self, sim_t: float, wall_now: float) -> float:
        """Wall seconds to wait before simulated time ``sim_t`` may be advanced (0 when it is due now).

        Parameters
        ----------
        sim_t : the simulated time the vehicle is at (start of the next chunk).
        wall_now : the current wall time (same base as all other calls).
        """
        if self._speedup <= 0.0:
            return 0.0
        if self._anchor is None:
            self._anchor = (wall_now, sim_t)
            return 0.0
        w0, s0 = self._anchor
        due = w0 + (sim_t - s0) / self._speedup
        lag = wall_now - due
        if lag > self.max_lag_s:
            self.overruns += 1
            self._anchor = (wall_now, sim_t)
            return 0.0
        return max(0.0, due - wall_now)
