"""The flight modes that live in their own modules, as tasks of :class:`~fahex_sitl.sitl.autopilot.Autopilot`.

A task has ``can_enter() -> str | None`` (a reason to refuse), ``enter()``, ``update(dt)`` (at every autopilot
update while its mode is active) and ``leave()``. The manual modes share one :class:`~fahex_sitl.sitl.autopilot.manual.Sticks`.
"""

from __future__ import annotations

from .follow_target import FollowTask
from .manual import ManualTask, Sticks
from .orbit import OrbitTask
from ...mavlink.px4_modes import FlightMode

__all__ = ["make_tasks"]


def make_tasks(ap) -> dict:
    """FlightMode → task for ``ap``."""
    sticks = Sticks(ap)
    return {
        FlightMode.POSITION: ManualTask(ap, FlightMode.POSITION, sticks),
        FlightMode.ALTITUDE: ManualTask(ap, FlightMode.ALTITUDE, sticks),
        FlightMode.STABILIZED: ManualTask(ap, FlightMode.STABILIZED, sticks),
        FlightMode.ORBIT: OrbitTask(ap),
        FlightMode.FOLLOW_TARGET: FollowTask(ap),
    }
