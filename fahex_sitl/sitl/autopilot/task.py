"""What every flight mode is to the commander: a task with ``can_enter`` / ``enter`` / ``update`` / ``leave``.

The commander (:mod:`.commander`) switches tasks and asks them only these questions; a task steers through the
autopilot's :class:`~.setpoints.Setpoints` and reports through its event log.
"""

from __future__ import annotations

from .events import Verdict, denied

__all__ = ["FlightTask"]


class FlightTask:
    """Defaults of a flight task (``ap`` is the :class:`~fahex_sitl.sitl.autopilot.Autopilot` it flies)."""

    #: Disarming in this mode goes back to Hold.
    hold_on_disarm = False

    def __init__(self, ap):
        self.ap = ap

    def can_enter(self) -> str | None:
        """A reason to refuse entering this mode, or None."""
        return None

    def arm_refusal(self) -> Verdict | None:
        """Why arming in this mode is refused (None: it is not)."""
        reason = self.can_enter()
        return denied(f"Arming denied: {reason}") if reason else None

    def prepare(self) -> None:
        """Entered by a mode command (after the checks, before :meth:`enter`)."""

    def enter(self) -> None:
        """The mode starts (or starts again)."""

    def on_armed(self) -> None:
        """The vehicle was armed in this mode."""
        self.enter()

    def update(self, dt: float) -> None:
        """At every autopilot update while this mode is active (``dt``: simulated s)."""

    def leave(self) -> None:
        """Another mode takes over."""

    @property
    def taking_off(self) -> bool:
        """Climbing in a takeoff (``MAV_LANDED_STATE_TAKEOFF``)."""
        return False

    @property
    def landing(self) -> bool:
        """Descending to land (``MAV_LANDED_STATE_LANDING``)."""
        return False
