"""The daemon's console: the flight events on stderr with the simulated time, as PX4's console shows them.

The lines are printed from typed events (what the vehicle announced:
:meth:`~fahex_sitl.sitl.vehicle.mavlink_vehicle.MavlinkVehicle.take_announcements`), never decoded back from the
packets that carry them: every text broadcast (arming, modes, takeoff, landing, failsafes, failures, refusals) with
its severity, every mission item reached, and the lift-off (the landed state turning to TAKEOFF)::

    fahex-sitl: INFO  [   12.34 s] Armed
"""

from __future__ import annotations

import sys
from typing import Iterable, TextIO

from pymavlink.dialects.v20 import common as mavlink

from ...mavlink.messages import StatusText
from ..autopilot import ItemReached, LandedChanged

__all__ = ["Console", "SEVERITY"]

#: ``MAV_SEVERITY`` → the console's level word.
SEVERITY = {0: "EMERG", 1: "ALERT", 2: "CRIT", 3: "ERROR", 4: "WARN", 5: "NOTICE", 6: "INFO", 7: "DEBUG"}


class Console:
    """Flight-event lines on ``stream`` (default stderr); ``quiet`` prints none."""

    def __init__(self, quiet: bool = False, stream: TextIO | None = None):
        self.quiet = bool(quiet)
        self.stream = stream

    def line(self, t_sim: float, text: str, level: str = "INFO") -> None:
        """One line: ``fahex-sitl: LEVEL [t s] text``."""
        if not self.quiet:
            print(f"fahex-sitl: {level:<5} [{t_sim:8.2f} s] {text}", file=self.stream or sys.stderr, flush=True)

    def show(self, events: Iterable, t_sim: float) -> None:
        """The lines of the announced ``events`` (module docstring); other events print nothing."""
        if self.quiet:
            return
        for ev in events:
            if isinstance(ev, StatusText):
                self.line(t_sim, ev.text, SEVERITY.get(int(ev.severity), "INFO"))
            elif isinstance(ev, ItemReached):
                self.line(t_sim, f"Mission item {ev.seq} reached")
            elif isinstance(ev, LandedChanged) and ev.state == mavlink.MAV_LANDED_STATE_TAKEOFF:
                self.line(t_sim, "Takeoff detected")       # landing has its own text
