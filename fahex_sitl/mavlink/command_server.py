"""The MAVLink command protocol, with no vehicle knowledge: COMMAND_LONG and COMMAND_INT in, one COMMAND_ACK out.

:class:`CommandServer` normalises, de-duplicates and acknowledges; whoever owns it executes. Two ways to use it:

- :meth:`~CommandServer.receive` then :meth:`~CommandServer.answer`: the owner gets the normalised :class:`Command`
  (or the ACK of a retry), executes it with its own handlers and hands the verdict back for the ACK;
- :meth:`~CommandServer.handle`, given a table ``MAV_CMD → handler`` at construction: a handler gets the
  :class:`Command`, the wall time and the link index, and returns ``(verdict, extra)``.

A verdict has ``result`` (a ``MAV_RESULT``) and ``text``; ``extra`` is a list of :class:`Out` to send after the ACK.
The server (docs/mavlink.md, "Commands"):

- answers every command with exactly one COMMAND_ACK addressed to the sender, on the link it came on, at once;
- answers a command it has no handler for with ``MAV_RESULT_UNSUPPORTED``;
- refuses a command whose parameters make its handler raise ``ValueError``, ``OverflowError`` or ``TypeError``
  with ``MAV_RESULT_DENIED`` (the vehicle keeps flying);
- broadcasts the verdict's text as a STATUSTEXT (WARNING for a refusal, INFO otherwise);
- makes retries idempotent: a COMMAND_LONG with ``confirmation > 0`` identical (sender, command, frame, params, bit
  for bit) to one handled in the last :data:`DUPLICATE_WINDOW_S` seconds, or an identical COMMAND_INT within
  :data:`DUPLICATE_WINDOW_INT_S`, is answered with the first ACK and not executed again. Commands that ask for data
  (``always_served``) are always served: the answer may have been lost.

Result codes pass through unchanged (``MAV_RESULT_IN_PROGRESS`` included): the ACK carries whatever the handler
decided.
"""

from __future__ import annotations

import math
import struct
from collections import Counter
from dataclasses import dataclass
from typing import Any, Callable, NamedTuple

from pymavlink.dialects.v20 import common as mavlink

from ..mission.items import INT32_MAX
from .messages import Announcements

__all__ = ["Out", "Command", "CommandServer", "Handler", "DUPLICATE_WINDOW_S", "DUPLICATE_WINDOW_INT_S",
           "RELATIVE_FRAMES", "GLOBAL_FRAMES", "REQUEST_COMMANDS", "finite", "ack_msg", "refusal_text", "MALFORMED"]

C = mavlink
#: How long a COMMAND_LONG retry (``confirmation > 0``) is recognised as one (s).
DUPLICATE_WINDOW_S = 3.0
#: How long an identical COMMAND_INT is recognised as a retry (s): it has no confirmation counter.
DUPLICATE_WINDOW_INT_S = 1.0
_CACHE_PRUNE_AT = 256        # entries; older than the window are dropped beyond it

#: Frames whose altitude is relative to home (terrain: the ground is flat at home's altitude).
RELATIVE_FRAMES = frozenset({C.MAV_FRAME_GLOBAL_RELATIVE_ALT, C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                             C.MAV_FRAME_GLOBAL_TERRAIN_ALT, C.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT})
#: Frames whose COMMAND_INT x/y are degrees · 1e7 (else metres · 1e4).
GLOBAL_FRAMES = frozenset({C.MAV_FRAME_GLOBAL, C.MAV_FRAME_GLOBAL_INT}) | RELATIVE_FRAMES
#: Commands that ask for data: always served, never answered from the duplicate cache.
REQUEST_COMMANDS = frozenset({C.MAV_CMD_REQUEST_MESSAGE, C.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                              C.MAV_CMD_GET_HOME_POSITION, C.MAV_CMD_SET_MESSAGE_INTERVAL,
                              C.MAV_CMD_GET_MESSAGE_INTERVAL})


class Out(NamedTuple):
    """A message to send: on link ``link`` (index), or on every link when ``link`` is None."""

    link: int | None
    msg: Any


def finite(v: Any) -> bool:
    """A finite int or float (a command parameter that carries a value)."""
    return isinstance(v, (int, float)) and math.isfinite(v)


@dataclass(frozen=True, slots=True)
class Command:
    """COMMAND_LONG or COMMAND_INT, normalised: seven float params (INT x/y decoded), the frame (INT only)."""

    command: int
    p: tuple[float, float, float, float, float, float, float]
    frame: int | None
    src: tuple[int, int]
    confirmation: int

    @property
    def is_int(self) -> bool:
        return self.frame is not None

    @property
    def relative_alt(self) -> bool:
        """A COMMAND_INT whose altitude is relative to home."""
        return self.frame is not None and self.frame in RELATIVE_FRAMES

    @classmethod
    def of(cls, msg: Any) -> Command:
        """Normalise a received COMMAND_LONG or COMMAND_INT (INT32_MAX x/y: not given, NaN)."""
        src = (int(msg.get_srcSystem()), int(msg.get_srcComponent()))
        if msg.get_type() == "COMMAND_INT":
            frame = int(msg.frame)
            scale = 1e-7 if frame in GLOBAL_FRAMES else 1e-4
            x = math.nan if msg.x == INT32_MAX else msg.x * scale
            y = math.nan if msg.y == INT32_MAX else msg.y * scale
            return cls(int(msg.command), (msg.param1, msg.param2, msg.param3, msg.param4, x, y, msg.z), frame, src, 0)
        return cls(int(msg.command), (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                                      msg.param7), None, src, int(msg.confirmation))


#: ``handler(command, now, link) -> (verdict with .result and .text, extra messages)``
Handler = Callable[[Command, float, int], tuple[Any, list]]


def _bits(v: float) -> int:
    """Bit pattern of a float32 parameter (NaN-safe key for the duplicate cache)."""
    try:
        return struct.unpack("<I", struct.pack("<f", float(v)))[0]
    except (OverflowError, struct.error, TypeError, ValueError):
        return -1


def _key(cmd: Command) -> tuple:
    return (cmd.src, cmd.command, cmd.frame, tuple(_bits(v) for v in cmd.p))


def refusal_text(cmd: Command, err: Exception) -> str:
    """The reason given when a handler raised on malformed parameters (the command is DENIED)."""
    return f"Command {cmd.command}: {err}"


#: What a handler may raise on malformed parameters: the command is refused, the vehicle keeps flying.
MALFORMED = (ValueError, OverflowError, TypeError)


class CommandServer:
    """De-duplication and acknowledgement of commands, and dispatch to a handler table (module docstring).

    Parameters
    ----------
    handlers : ``MAV_CMD → handler`` for :meth:`handle` (none: the owner executes, :meth:`receive` / :meth:`answer`).
    counters : where ``commands``, ``commands_duplicate`` and ``commands_unsupported`` are counted.
    always_served : commands never answered from the duplicate cache.
    stamp : applied to every message the server makes (the ACK, the STATUSTEXT) before it is returned: a component
        other than the autopilot marks its messages as its own with it.
    announce : keeps the verdict texts the server broadcasts (default: its own).
    """

    def __init__(self, handlers: dict[int, Handler] | None = None, counters: Counter | None = None, *,
                 always_served: frozenset[int] = REQUEST_COMMANDS, stamp: Callable[[Any], Any] = lambda m: m,
                 announce: Announcements | None = None):
        self.handlers = {} if handlers is None else handlers
        self.counters = Counter() if counters is None else counters
        self.always_served = frozenset(always_served)
        self.stamp = stamp
        self.announce = Announcements() if announce is None else announce
        self._cache: dict[tuple, tuple[float, int]] = {}   # key → (wall time, result)
        self._received: tuple[Command, tuple] | None = None   # the last command received and its cache key

    def receive(self, msg: Any, now: float, link: int) -> tuple[Command, list[Out] | None]:
        """One COMMAND_LONG / COMMAND_INT (already known to be addressed to us): ``(command, None)`` to execute, or
        ``(command, [the first ACK])`` for a retry of one answered within the duplicate window."""
        cmd = Command.of(msg)
        self.counters["commands"] += 1
        key = _key(cmd)
        self._received = (cmd, key)
        cached = self._cache.get(key)
        if cached is not None and self._is_retry(cmd, now - cached[0]):
            self.counters["commands_duplicate"] += 1
            return cmd, [Out(link, self.stamp(ack_msg(cmd, cached[1])))]
        return cmd, None

    def unsupported(self, cmd: Command, link: int) -> list[Out]:
        """The ACK of a command nobody executes (``MAV_RESULT_UNSUPPORTED``, not cached)."""
        self.counters["commands_unsupported"] += 1
        return [Out(link, self.stamp(ack_msg(cmd, C.MAV_RESULT_UNSUPPORTED)))]

    def answer(self, cmd: Command, result: int, text: str, now: float, link: int) -> list[Out]:
        """The ACK of an executed command and, with a ``text``, its STATUSTEXT (WARNING for a refusal, INFO
        otherwise); the result is kept for retries."""
        if len(self._cache) > _CACHE_PRUNE_AT:
            self._cache = {k: v for k, v in self._cache.items() if now - v[0] <= DUPLICATE_WINDOW_S}
        got = self._received
        self._cache[got[1] if got is not None and got[0] is cmd else _key(cmd)] = (now, int(result))
        out = [Out(link, self.stamp(ack_msg(cmd, result)))]
        if text:
            severity = C.MAV_SEVERITY_INFO if result == C.MAV_RESULT_ACCEPTED else C.MAV_SEVERITY_WARNING
            out.append(Out(None, self.stamp(self.announce.say(text, severity))))
        return out

    def handle(self, msg: Any, now: float, link: int) -> list[Out]:
        """One command, executed by the handler table: the ACK and what follows it."""
        cmd, replay = self.receive(msg, now, link)
        if replay is not None:
            return replay
        handler = self.handlers.get(cmd.command)
        if handler is None:
            return self.unsupported(cmd, link)
        try:
            verdict, extra = handler(cmd, now, link)
            result, text = int(verdict.result), verdict.text
        except MALFORMED as err:   # malformed parameters: refuse, never crash
            result, text, extra = C.MAV_RESULT_DENIED, refusal_text(cmd, err), []
        return self.answer(cmd, result, text, now, link) + list(extra)

    def _is_retry(self, cmd: Command, age_s: float) -> bool:
        if cmd.command in self.always_served:
            return False
        if cmd.is_int:
            return age_s <= DUPLICATE_WINDOW_INT_S
        return cmd.confirmation > 0 and age_s <= DUPLICATE_WINDOW_S


def ack_msg(cmd: Command, result: int) -> Any:
    """The COMMAND_ACK of ``cmd`` with ``result``, addressed to its sender."""
    return C.MAVLink_command_ack_message(cmd.command, result, 0, 0, cmd.src[0], cmd.src[1])
