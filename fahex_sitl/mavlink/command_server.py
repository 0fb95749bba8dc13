"""The MAVLink command protocol, with no vehicle knowledge: COMMAND_LONG and COMMAND_INT in, one COMMAND_ACK out.

:class:`CommandServer` normalises, de-duplicates and acknowledges; whoever owns it executes. Two ways to use it:

- :meth:`~CommandServer.receive` then :meth:`~CommandServer.answer`: the owner gets the normalised :class:`Command`
  (or the ACK of a retry), executes it with its own handlers and hands the verdict back for the ACK;
- :meth:`~CommandServer.handle`, given a table ``MAV_CMD → handler`` at construction: a handler gets the
  :class:`Command`, the wall time and the link index, and returns ``(verdict, extra)``.

A verdict has ``result`` (a ``MAV_RESULT``) and ``text``; ``extra`` is a list of :class:`Out` to send after the ACK.
The server (docs/mavlink.md, "Commands"):

- answers every command with exactly one COMMAND_ACK addressed to the sender, on the link it came on, at once;
- answers a command it has no handler for with ``MAV_RESULT_UNSUPPORTED`` (no STATUSTEXT: ground stations probe
  with commands, as PX4 answers them);
- refuses, before its handler sees it (:meth:`CommandServer.check`, after PX4's ``mavlink_receiver``): a parameter
  that is ±inf (NaN is "not given", inf never a value: ``MAV_RESULT_DENIED``); a COMMAND_LONG whose param5 and
  param6 are both INT32_MAX (COMMAND_INT's "not given" sent in the wrong message: DENIED); a COMMAND_INT whose x and
  y are both ``0x7ff80000`` (a NaN sent as an integer: DENIED); a COMMAND_INT of a positional command
  (:data:`POSITION_COMMANDS`) in a frame that is not global (:data:`GLOBAL_FRAMES`: ``MAV_RESULT_UNSUPPORTED``);
- refuses a command whose parameters make its handler raise ``ValueError``, ``OverflowError`` or ``TypeError``
  with ``MAV_RESULT_DENIED`` (the vehicle keeps flying; counted as ``commands_errors``: a handler that lets that
  happen is a bug);
- broadcasts the verdict's text as a STATUSTEXT (WARNING for a refusal, INFO otherwise);
- makes retries idempotent: a COMMAND_LONG with ``confirmation > 0`` identical (sender, command, frame, params, bit
  for bit) to one handled in the last :data:`DUPLICATE_WINDOW_S` seconds, or an identical COMMAND_INT within
  :data:`DUPLICATE_WINDOW_INT_S`, is answered with the first ACK and not executed again. Commands that ask for data
  (``always_served``) are always served: the answer may have been lost.

Result codes pass through unchanged (``MAV_RESULT_IN_PROGRESS`` included): the ACK carries whatever the handler
decided.

COMMAND_INT x/y are degrees · 1e7 in global frames (metres · 1e4 in the others); both ``INT32_MAX`` means "not
given" (NaN, NaN), as PX4 reads them; one alone is a value (and 214.7° is then out of range).
"""

from __future__ import annotations

import math
import struct
from collections import Counter
from dataclasses import dataclass
from typing import Any, Callable, Container, NamedTuple

from pymavlink.dialects.v20 import common as mavlink

from ..mission.items import INT32_MAX
from .messages import Announcements

__all__ = ["Out", "Command", "CommandServer", "Handler", "Refusal", "DUPLICATE_WINDOW_S", "DUPLICATE_WINDOW_INT_S",
           "RELATIVE_FRAMES", "GLOBAL_FRAMES", "REQUEST_COMMANDS", "POSITION_COMMANDS", "finite", "command_name",
           "frame_name", "ack_msg", "refusal_text", "MALFORMED"]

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
#: Commands whose param5/6/7 (COMMAND_INT x/y/z) are a position (MAVLink common.xml: latitude, longitude,
#: altitude): a COMMAND_INT of one of them is accepted in a global frame only. PX4 (main) accepts COMMAND_INT in
#: ``MAV_FRAME_GLOBAL_INT`` alone, for every command; PX4 v1.15 ignores the frame.
POSITION_COMMANDS = frozenset({C.MAV_CMD_NAV_WAYPOINT, C.MAV_CMD_NAV_LOITER_UNLIM, C.MAV_CMD_NAV_LOITER_TURNS,
                               C.MAV_CMD_NAV_LOITER_TIME, C.MAV_CMD_NAV_LAND, C.MAV_CMD_NAV_TAKEOFF,
                               C.MAV_CMD_NAV_LOITER_TO_ALT, C.MAV_CMD_DO_ORBIT, C.MAV_CMD_DO_SET_HOME,
                               C.MAV_CMD_DO_REPOSITION, C.MAV_CMD_DO_SET_ROI_LOCATION})
#: COMMAND_INT x = y = this: the bits of a float NaN sent as an integer (PX4 refuses it).
_NAN_AS_INT = 0x7FF80000
#: float32 neighbours of INT32_MAX (2**31): a COMMAND_LONG param5/param6 in this range is COMMAND_INT's "not given".
_F32_INT32_MAX = (2147483520.0, 2147483904.0)
#: Commands that ask for data: always served, never answered from the duplicate cache.
REQUEST_COMMANDS = frozenset({C.MAV_CMD_REQUEST_MESSAGE, C.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                              C.MAV_CMD_GET_HOME_POSITION, C.MAV_CMD_SET_MESSAGE_INTERVAL,
                              C.MAV_CMD_GET_MESSAGE_INTERVAL})


class Refusal(NamedTuple):
    """The server's own verdict on a command it refuses before its handler (module docstring)."""

    result: int
    text: str


def command_name(cmd: int) -> str:
    """``MAV_CMD`` name without its prefix (``DO_REPOSITION``), or the number."""
    entry = C.enums["MAV_CMD"].get(int(cmd))
    return entry.name.removeprefix("MAV_CMD_") if entry is not None else str(int(cmd))


def frame_name(frame: int) -> str:
    """``MAV_FRAME`` name without its prefix (``LOCAL_NED``), or the number."""
    entry = C.enums["MAV_FRAME"].get(int(frame))
    return entry.name.removeprefix("MAV_FRAME_") if entry is not None else str(int(frame))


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

    @property
    def global_frame(self) -> bool:
        """A COMMAND_INT in a global frame (x/y latitude/longitude)."""
        return self.frame is not None and self.frame in GLOBAL_FRAMES

    @classmethod
    def of(cls, msg: Any) -> Command:
        """Normalise a received COMMAND_LONG or COMMAND_INT (x and y both INT32_MAX: not given, NaN)."""
        src = (int(msg.get_srcSystem()), int(msg.get_srcComponent()))
        if msg.get_type() == "COMMAND_INT":
            frame = int(msg.frame)
            scale = 1e-7 if frame in GLOBAL_FRAMES else 1e-4
            if msg.x == INT32_MAX and msg.y == INT32_MAX:
                x = y = math.nan
            else:
                x, y = msg.x * scale, msg.y * scale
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
    counters : where ``commands``, ``commands_duplicate``, ``commands_unsupported``, ``commands_refused`` (by
        :meth:`check`) and ``commands_errors`` (a handler raised) are counted.
    always_served : commands never answered from the duplicate cache.
    positional : commands whose COMMAND_INT must be in a global frame.
    stamp : applied to every message the server makes (the ACK, the STATUSTEXT) before it is returned: a component
        other than the autopilot marks its messages as its own with it.
    announce : keeps the verdict texts the server broadcasts (default: its own).
    """

    def __init__(self, handlers: dict[int, Handler] | None = None, counters: Counter | None = None, *,
                 always_served: frozenset[int] = REQUEST_COMMANDS, positional: frozenset[int] = POSITION_COMMANDS,
                 stamp: Callable[[Any], Any] = lambda m: m, announce: Announcements | None = None):
        self.handlers = {} if handlers is None else handlers
        self.counters = Counter() if counters is None else counters
        self.always_served = frozenset(always_served)
        self.positional = frozenset(positional)
        self.stamp = stamp
        self.announce = Announcements() if announce is None else announce
        self._cache: dict[tuple, tuple[float, int]] = {}   # key → (wall time, result)
        self._received: tuple[Command, tuple] | None = None   # the last command received and its cache key

    def receive(self, msg: Any, now: float, link: int,
                known: Container[int] | None = None) -> tuple[Command, list[Out] | None]:
        """One COMMAND_LONG / COMMAND_INT (already known to be addressed to us): ``(command, None)`` to execute, or
        ``(command, the answer)`` when the server answers it itself: the first ACK again for a retry within the
        duplicate window, UNSUPPORTED for a command not in ``known`` (default: the handler table), the refusal of
        :meth:`check`."""
        cmd = Command.of(msg)
        self.counters["commands"] += 1
        key = _key(cmd)
        self._received = (cmd, key)
        cached = self._cache.get(key)
        if cached is not None and self._is_retry(cmd, now - cached[0]):
            self.counters["commands_duplicate"] += 1
            return cmd, [Out(link, self.stamp(ack_msg(cmd, cached[1])))]
        if cmd.command not in (self.handlers if known is None else known):
            self.counters["commands_unsupported"] += 1
            return cmd, [Out(link, self.stamp(ack_msg(cmd, C.MAV_RESULT_UNSUPPORTED)))]
        refusal = self.check(cmd, msg)
        if refusal is not None:
            self.counters["commands_refused"] += 1
            return cmd, self.answer(cmd, refusal.result, refusal.text, now, link)
        return cmd, None

    def failed(self, cmd: Command, err: Exception, now: float, link: int) -> list[Out]:
        """The DENIED answer of a command whose handler raised on malformed parameters (counted: a handler that
        lets that happen is a bug)."""
        self.counters["commands_errors"] += 1
        return self.answer(cmd, C.MAV_RESULT_DENIED, refusal_text(cmd, err), now, link)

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
        cmd, answered = self.receive(msg, now, link)
        if answered is not None:
            return answered
        try:
            verdict, extra = self.handlers[cmd.command](cmd, now, link)
        except MALFORMED as err:   # malformed parameters: refuse, never crash
            return self.failed(cmd, err, now, link)
        return self.answer(cmd, int(verdict.result), verdict.text, now, link) + list(extra)

    def check(self, cmd: Command, msg: Any) -> Refusal | None:
        """The refusals every command gets before its handler (module docstring), or None."""
        name = command_name(cmd.command)
        for i, v in enumerate(cmd.p):
            if isinstance(v, float) and math.isinf(v):
                return Refusal(C.MAV_RESULT_DENIED, f"{name}: param{i + 1} is infinite")
        if not cmd.is_int:
            lo, hi = _F32_INT32_MAX
            if lo <= cmd.p[4] <= hi and lo <= cmd.p[5] <= hi:
                return Refusal(C.MAV_RESULT_DENIED, f"{name}: param5/6 are INT32_MAX")
            return None
        if msg.x == _NAN_AS_INT and msg.y == _NAN_AS_INT:
            return Refusal(C.MAV_RESULT_DENIED, f"{name}: x/y are a NaN sent as integers")
        if cmd.command in self.positional and not cmd.global_frame:
            return Refusal(C.MAV_RESULT_UNSUPPORTED, f"{name}: frame {frame_name(cmd.frame)} unsupported")
        return None

    def _is_retry(self, cmd: Command, age_s: float) -> bool:
        if cmd.command in self.always_served:
            return False
        if cmd.is_int:
            return age_s <= DUPLICATE_WINDOW_INT_S
        return cmd.confirmation > 0 and age_s <= DUPLICATE_WINDOW_S


def ack_msg(cmd: Command, result: int) -> Any:
    """The COMMAND_ACK of ``cmd`` with ``result``, addressed to its sender."""
    return C.MAVLink_command_ack_message(cmd.command, result, 0, 0, cmd.src[0], cmd.src[1])
