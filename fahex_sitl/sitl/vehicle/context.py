"""What a MAVLink handler of the vehicle may use: :class:`VehicleContext`, and the handler signatures.

Every handler of the MAVLink side (:mod:`.commands`, :mod:`.connection`, :mod:`.offboard_messages`,
:mod:`.flight_mode_link`, :mod:`.failure_policy`) is a plain function of this context, the message (or the
normalised command), the wall time and the link index. It returns what to send; it never sees the
:class:`~.mavlink_vehicle.MavlinkVehicle` that routes to it, nor anyone's private tables. A module of handlers
declares them in its own tables (``COMMANDS``: ``MAV_CMD → handler``, ``MESSAGES``: message type → handler) and the
vehicle merges the tables.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable, Sequence

from ...mavlink.command_server import Command, Out
from ...mavlink.messages import Announcements
from ...mavlink.param_server import ParamStore
from ...mavlink.stream_schedule import TelemetryScheduler
from ...mission.store import MissionStore
from ..autopilot import Autopilot, Verdict
from .clock import BootClock

if TYPE_CHECKING:
    from .failure_policy import FailurePolicy
    from .producers import Producers

__all__ = ["VehicleContext", "CommandHandler", "MessageHandler"]


@dataclass(frozen=True)
class VehicleContext:
    """The parts of one vehicle its MAVLink handlers work with.

    Attributes
    ----------
    autopilot : the vehicle's behaviour (typed calls: commands, setpoints, failure inputs).
    params : the parameter store.
    sysid, compid : the vehicle's MAVLink address.
    clock : the boot clock of the MAVLink timestamps (TIMESYNC).
    schedules : each link's telemetry schedule, by link index (SET_MESSAGE_INTERVAL applies to the link it came on).
    missions : the mission store (plans and the mission's progress).
    produce : the telemetry producers (any message the vehicle can make, by message id).
    failures : the failure injection policy (MAV_CMD_INJECT_FAILURE).
    announce : keeps the texts the handlers send, as said (the console and the flight log read them).
    counters : the vehicle's counters (bad setpoints, ignored input).
    """

    autopilot: Autopilot
    params: ParamStore
    sysid: int
    compid: int
    clock: BootClock
    schedules: Sequence[TelemetryScheduler]
    missions: MissionStore
    produce: Producers
    failures: FailurePolicy
    announce: Announcements
    counters: Counter

    def for_us(self, msg: Any) -> bool:
        """Whether a message with target fields is addressed to this vehicle (or to every one)."""
        return (getattr(msg, "target_system", 0) in (0, self.sysid)
                and getattr(msg, "target_component", 0) in (0, self.compid))


#: ``handler(context, command, now, link) -> (verdict, extra messages)``
CommandHandler = Callable[[VehicleContext, Command, float, int], tuple[Verdict, list[Out]]]
#: ``handler(context, message, now, link) -> messages to send``
MessageHandler = Callable[[VehicleContext, Any, float, int], list[Out]]
