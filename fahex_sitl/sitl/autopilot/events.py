"""What the autopilot's roles hand each other and the MAVLink side: command verdicts, events, the state snapshot.

Commands return a :class:`Verdict` (a ``MAV_RESULT`` and a reason); what happened is an :data:`Event` (status texts,
:class:`~fahex_sitl.mavlink.messages.StatusText`, items reached, mode and arming changes) collected by an :class:`EventLog` that the MAVLink side drains and turns
into messages. :class:`VehicleState` is the perfect state estimate at one update, :class:`AutopilotStatus` what the
autopilot reports of itself at one instant (telemetry reads it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple, Union

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from ...mavlink.messages import StatusText
from ...mavlink.px4_modes import FlightMode

__all__ = ["Verdict", "OK", "denied", "rejected", "StatusText", "ItemReached", "CurrentItem", "ModeChanged",
           "ArmedChanged", "HomeChanged", "LandedChanged", "Event", "EventLog", "VehicleState", "AutopilotStatus"]

M = mavlink


@dataclass(frozen=True)
class Verdict:
    """Outcome of a command: ``MAV_RESULT`` and, when refused, the reason (sent as STATUSTEXT)."""

    result: int
    text: str = ""

    @property
    def ok(self) -> bool:
        return self.result == M.MAV_RESULT_ACCEPTED


OK = Verdict(M.MAV_RESULT_ACCEPTED)


def denied(text: str) -> Verdict:
    return Verdict(M.MAV_RESULT_DENIED, text)


def rejected(text: str) -> Verdict:
    return Verdict(M.MAV_RESULT_TEMPORARILY_REJECTED, text)


@dataclass(frozen=True)
class ItemReached:
    """A mission item completed (MISSION_ITEM_REACHED)."""

    seq: int


@dataclass(frozen=True)
class CurrentItem:
    """The executor moved to another item (MISSION_CURRENT broadcast)."""

    seq: int


@dataclass(frozen=True)
class ModeChanged:
    """The flight mode changed (extra HEARTBEAT)."""

    mode: FlightMode


@dataclass(frozen=True)
class ArmedChanged:
    """The vehicle was armed or disarmed (extra HEARTBEAT)."""

    armed: bool


@dataclass(frozen=True)
class HomeChanged:
    """Home moved (HOME_POSITION broadcast)."""


@dataclass(frozen=True)
class LandedChanged:
    """``MAV_LANDED_STATE`` changed (EXTENDED_SYS_STATE broadcast)."""

    state: int


Event = Union[StatusText, ItemReached, CurrentItem, ModeChanged, ArmedChanged, HomeChanged, LandedChanged]


class EventLog:
    """The events of one autopilot since they were last drained (shared by every role)."""

    def __init__(self):
        self._events: list[Event] = []

    def emit(self, ev: Event) -> None:
        self._events.append(ev)

    def say(self, text: str, severity: int = M.MAV_SEVERITY_INFO) -> None:
        self._events.append(StatusText(text, severity))

    def drain(self) -> list[Event]:
        out, self._events = self._events, []
        return out


class VehicleState(NamedTuple):
    """What the autopilot knows of the vehicle at one instant (perfect state estimate; a named tuple, since one is
    built at every autopilot update).

    Attributes
    ----------
    t : simulated time (s)
    pos_ned, vel_ned : (3,) m and m/s, local NED frame (origin at the start position)
    q_nb : (w, x, y, z) body FRD → NED
    roll, pitch, yaw : ZYX Euler angles (rad)
    omega_b : (3,) body rates p, q, r (rad/s)
    rotor_speed : (6,) rad/s
    rotor_thrust : (6,) N, commanded by the allocation
    on_ground : the model reports ground contact
    """

    t: float
    pos_ned: np.ndarray
    vel_ned: np.ndarray
    q_nb: tuple[float, float, float, float]
    roll: float
    pitch: float
    yaw: float
    omega_b: np.ndarray
    rotor_speed: np.ndarray
    rotor_thrust: np.ndarray
    on_ground: bool


class AutopilotStatus(NamedTuple):
    """What the autopilot reports of itself at one instant (the MAVLink side's telemetry reads it once per snapshot).

    Attributes
    ----------
    mode : the flight mode
    armed : motors armed
    failsafe : a failsafe acted (cleared when the operator's link is back)
    landed_state : ``MAV_LANDED_STATE``
    prearm_ok : the pre-arm check passes
    gps_failed : an injected GPS failure is active
    fence_ok : the geofence is not breached
    home : home (a :class:`~fahex_sitl.sitl.autopilot.geo.GeoPoint`, AMSL)
    home_ned : (3,) home in the local NED frame, m
    """

    mode: FlightMode
    armed: bool
    failsafe: bool
    landed_state: int
    prearm_ok: bool
    gps_failed: bool
    fence_ok: bool
    home: object
    home_ned: np.ndarray
