"""The messages every part of the vehicle builds the same way, and the record of what the vehicle announced.

:func:`statustext_msg` and :func:`mission_current_msg` are the one builder of each message (the command and mission
servers, the MAVLink side's handlers and the winch use them). :class:`StatusText` is a text for the operator as a
typed value (the autopilot's events carry it too); :class:`Announcements` keeps every text a part of the vehicle
broadcast, as those values, for the console and the flight log: they print and log what was said, not what they
decode from a packet.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from ..mission.store import MISSION_MODE_ACTIVE, MISSION_MODE_SUSPENDED

__all__ = ["StatusText", "Announcements", "statustext_msg", "mission_current_msg", "MISSION_MODE_ACTIVE",
           "MISSION_MODE_SUSPENDED", "STATUSTEXT_LEN"]

#: Characters of the STATUSTEXT ``text`` field (a longer text is truncated in the message, kept whole elsewhere).
STATUSTEXT_LEN = 50


@dataclass(frozen=True)
class StatusText:
    """A message for the operator (STATUSTEXT): the text and its ``MAV_SEVERITY``."""

    text: str
    severity: int = mavlink.MAV_SEVERITY_INFO


def statustext_msg(text: str, severity: int = mavlink.MAV_SEVERITY_WARNING) -> mavlink.MAVLink_statustext_message:
    """A ``STATUSTEXT`` (text truncated to the :data:`STATUSTEXT_LEN` characters of the field)."""
    return mavlink.MAVLink_statustext_message(severity, text.encode("ascii", "replace")[:STATUSTEXT_LEN])


def mission_current_msg(seq: int, total: int, mission_state: int | None = None,
                        mission_mode: int = MISSION_MODE_SUSPENDED) -> mavlink.MAVLink_mission_current_message:
    """A ``MISSION_CURRENT`` with the MAVLink 2 extensions ``total``, ``mission_state`` and ``mission_mode``, as the
    MAVLink spec defines them (docs/mavlink.md, "MISSION_CURRENT").

    Parameters
    ----------
    seq : current item; clamped to ``0 … total−1`` (keep ``seq < total``); 0 without a mission.
    total : number of items in the flight plan; sent as ``UINT16_MAX`` (65535) when there is none (the spec's
        "no mission on the vehicle"; 0 would mean "not supported").
    mission_state : ``MISSION_STATE`` (UNKNOWN 0, NO_MISSION 1, NOT_STARTED 2, ACTIVE 3, PAUSED 4, COMPLETE 5);
        default NO_MISSION when ``total == 0``, else NOT_STARTED.
    mission_mode : :data:`MISSION_MODE_ACTIVE` (1) in mission mode, :data:`MISSION_MODE_SUSPENDED` (2) otherwise
        (0 = unknown).
    """
    total = max(0, min(int(total), 0xFFFE))
    if mission_state is None:
        mission_state = mavlink.MISSION_STATE_NO_MISSION if total == 0 else mavlink.MISSION_STATE_NOT_STARTED
    seq = 0 if total <= 0 else max(0, min(int(seq), total - 1))
    return mavlink.MAVLink_mission_current_message(seq, total if total > 0 else 0xFFFF, mission_state,
                                                   mission_mode)


class Announcements:
    """What a part of the vehicle broadcast for the operator since its owner last took it: each STATUSTEXT as a
    :class:`StatusText` (made here, with the message), and the other events its owner notes (items reached, the
    landed state)."""

    def __init__(self):
        self._said: list[Any] = []

    def say(self, text: str, severity: int = mavlink.MAV_SEVERITY_WARNING) -> mavlink.MAVLink_statustext_message:
        """The STATUSTEXT of ``text``, and ``text`` kept as said."""
        self._said.append(StatusText(text, severity))
        return statustext_msg(text, severity)

    def note(self, event: Any) -> None:
        """Keep an event the owner announced with a message of its own."""
        self._said.append(event)

    def take(self) -> list[Any]:
        """Everything said and noted since the last call, in order (do not change the list: when nothing was said
        it is the collector's own empty one, so that asking at every turn of a loop costs nothing)."""
        out = self._said
        if out:
            self._said = []
        return out
