"""The payload winch as its own MAVLink component (compid 169, ``MAV_COMP_ID_WINCH``): the paper's Sect. 5.1
cable-suspended payload, its cable length L(t) commanded from a ground station (docs/mavlink.md, "Winch").

Component
    Its own HEARTBEAT (``MAV_TYPE_WINCH``, ``MAV_AUTOPILOT_INVALID``) once a second on every link, and
    ``WINCH_STATUS`` (line length, speed, tension in kg, status flags) from compid 169 on the links' telemetry
    schedules (2 Hz by default, SET_MESSAGE_INTERVAL changes it). Commands addressed to compid 169 are answered by
    it, through the vehicle's command protocol (:class:`~fahex_sitl.mavlink.command_server.CommandServer`, its
    messages stamped compid 169): ``MAV_CMD_DO_WINCH`` (below), ``REQUEST_MESSAGE`` of WINCH_STATUS; anything
    else is UNSUPPORTED. A COMMAND_LONG re-sent with ``confirmation > 0`` within the server's duplicate window gets
    the first ACK again and is not executed twice (a lost ACK must not pay the line out twice).
The cable
    The compiled model already reads its cable length from the parameter vector at every step (a quintic
    pay-out ``L₀ → L₁`` over ``[t₀, t₀ + D]``, :func:`fahex_sitl.model.dynamics.winch`): every winch motion is
    one such segment, written into ``loop.p`` from the present length, with ``D`` chosen so that the peak speed
    (1.875 × the mean speed of a quintic) is the commanded rate. A motion interrupted by another starts the next
    from the present length at rest. Lengths stay within the vehicle's ``payload.length_min … length_max``.
``MAV_CMD_DO_WINCH`` (p1 instance 0 or 1, p2 ``WINCH_ACTIONS``, p3 length m, p4 rate m/s)
    RELAXED: the clutch lets go, the payload's weight pays the line out (at :data:`RATE_MAX_M_S`) to its end.
    RELATIVE_LENGTH_CONTROL: pay out p3 (negative: wind in) at |p4| (0 or NaN: the maximum rate), clamped to the
    limits. RATE_CONTROL: pay out (p4 > 0) or wind in (p4 < 0) at |p4| until a limit or the next command; 0 holds.
    LOCK: lock the drum, only when fully retracted (else DENIED). DELIVER: drop at the maximum rate, slow down to
    :data:`ARREST_RATE_M_S` when the payload is :data:`ARREST_HEIGHT_M` above the ground, touch down (ground
    sense: the payload at the ground, or the line at its end), wait :data:`TOUCHDOWN_S`, reel up, lock. HOLD: hold
    the present length. RETRACT: wind in fully, then lock. LOAD_LINE: wind the line in to its shortest.
    ABANDON_LINE: pay the whole line out. LOAD_PAYLOAD: pay out :data:`LOAD_PAYLOAD_M` beyond the shortest length,
    to present the hook. A rate above :data:`RATE_MAX_M_S` is clamped to it.
"""

from __future__ import annotations

import math
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from ...mavlink.command_server import Command, CommandServer, Out
from ...mavlink.messages import Announcements
from ...model import layout as L
from ...model.dynamics import winch as cable_length
from ..autopilot.events import Verdict

__all__ = ["WINCH_COMPID", "Winch", "COMMANDS", "RATE_MAX_M_S", "STATUS_RATE_HZ", "FLAG"]

C = mavlink
WINCH_COMPID = C.MAV_COMP_ID_WINCH          # 169
RATE_MAX_M_S = 1.0          # fastest line speed (ArduPilot's WINCH_RATE_MAX default)
ARREST_HEIGHT_M = 1.0       # DELIVER: payload height above the ground where the drop slows down
ARREST_RATE_M_S = 0.3       # ... to this speed
TOUCHDOWN_S = 1.0           # DELIVER: time on the ground before reeling up
LOCKING_S = 0.5             # the locking sequence
LOAD_PAYLOAD_M = 0.5        # LOAD_PAYLOAD: line paid out beyond the shortest length to present the hook
STATUS_RATE_HZ = 2.0        # default WINCH_STATUS rate
#: The commands the winch answers (any other addressed to compid 169 is UNSUPPORTED).
COMMANDS = frozenset({C.MAV_CMD_DO_WINCH, C.MAV_CMD_REQUEST_MESSAGE})
_AT = 0.005                 # m: "at" a length
#: MAV_WINCH_STATUS_FLAG bits (the MAVLink common set; pymavlink 2.4 names only the first four)
FLAG = {"healthy": 1, "fully_retracted": 2, "moving": 4, "clutch_engaged": 8, "locked": 16, "dropping": 32,
        "arresting": 64, "ground_sense": 128, "retracting": 256, "redeliver": 512, "abandon_line": 1024,
        "locking": 2048, "load_line": 4096, "load_payload": 8192}
_INT16_MAX = 32767


class Winch:
    """The winch of one vehicle: commands in, cable length into the model, WINCH_STATUS and HEARTBEAT out.

    Parameters
    ----------
    loop : the :class:`~fahex_sitl.sim.ClosedLoop` flying the payload (``payload=True``).
    clock : the boot clock (WINCH_STATUS ``time_usec``; the HEARTBEAT period is on its wall time).
    """

    def __init__(self, loop, clock):
        cfg = loop.vehicle.payload
        self.loop = loop
        self.clock = clock
        self.l_min, self.l_max = float(cfg.length_min), float(cfg.length_max)
        self.phase = "hold"          # hold, move, relaxed, locking, locked, drop, arrest, touchdown, retract
        self.flags = 0               # sticky action flags (load_line, abandon_line, load_payload)
        self._phase_t = 0.0          # sim time the phase began
        self._next_hb = -math.inf
        self.counters = {"commands": 0, "refused": 0}
        self.announce = Announcements()     # the texts it sent (its verdicts), for the vehicle's console
        self.command_server = CommandServer(stamp=self._mine, announce=self.announce)

    # ---- the cable -----------------------------------------------------------------------------------------------
    def length(self) -> tuple[float, float]:
        """(L m, L̇ m/s) now."""
        length, rate, _ = cable_length(float(self.loop.t), self.loop.p)
        return float(length), float(rate)

    def _segment(self, target: float, rate: float) -> None:
        """Move from the present length to ``target`` (clamped) with peak speed ``rate``."""
        p, t = self.loop.p, float(self.loop.t)
        now_l, _ = self.length()
        target = min(max(float(target), self.l_min), self.l_max)
        rate = min(abs(rate), RATE_MAX_M_S) if rate and math.isfinite(rate) else RATE_MAX_M_S
        dist = abs(target - now_l)
        p[L.P_L0], p[L.P_L1], p[L.P_LT0] = now_l, target, t
        p[L.P_LDUR] = 1.875 * dist / rate if dist > 0.0 else 0.0

    def _freeze(self) -> None:
        self._segment(self.length()[0], RATE_MAX_M_S)

    def _arrived(self) -> bool:
        p = self.loop.p
        return float(self.loop.t) >= p[L.P_LT0] + p[L.P_LDUR]

    def payload_height(self) -> float:
        """Height of the payload above the (flat) ground, m."""
        y = self.loop.y
        return -float(y[L.POS][2] + self.length()[0] * y[L.CABLE_Q][2])

    def _enter(self, phase: str) -> None:
        self.phase, self._phase_t = phase, float(self.loop.t)

    # ---- commands ------------------------------------------------------------------------------------------------
    def command(self, p: tuple) -> tuple[int, str]:
        """MAV_CMD_DO_WINCH with params ``p`` (seven floats) → (MAV_RESULT, reason)."""
        self.counters["commands"] += 1
        inst, action, length, rate = p[0], p[1], p[2], p[3]
        if not (math.isfinite(inst) and int(inst) in (0, 1) and inst == int(inst)):
            return self._refuse(C.MAV_RESULT_DENIED, f"Winch: no instance {inst:g}")
        if not (math.isfinite(action) and action == int(action)):
            return self._refuse(C.MAV_RESULT_DENIED, f"Winch: bad action {action!r}")
        a = int(action)
        handler = self._actions().get(a)
        if handler is None:
            return self._refuse(C.MAV_RESULT_UNSUPPORTED, f"Winch: action {a} not supported")
        return handler(length, rate)

    def _refuse(self, result: int, text: str) -> tuple[int, str]:
        self.counters["refused"] += 1
        return result, text

    def _actions(self) -> dict:
        return {C.WINCH_RELAXED: self._relax, C.WINCH_RELATIVE_LENGTH_CONTROL: self._relative,
                C.WINCH_RATE_CONTROL: self._rate, C.WINCH_LOCK: self._lock, C.WINCH_DELIVER: self._deliver,
                C.WINCH_HOLD: self._hold, C.WINCH_RETRACT: self._retract, C.WINCH_LOAD_LINE: self._load_line,
                C.WINCH_ABANDON_LINE: self._abandon, C.WINCH_LOAD_PAYLOAD: self._load_payload}

    def _move(self, target: float, rate: float, phase: str = "move", flags: int = 0) -> tuple[int, str]:
        self.flags = flags
        self._segment(target, rate)
        self._enter(phase)
        return C.MAV_RESULT_ACCEPTED, ""

    def _relax(self, _length, _rate):
        return self._move(self.l_max, RATE_MAX_M_S, "relaxed")

    def _relative(self, length, rate):
        if not math.isfinite(length):
            return self._refuse(C.MAV_RESULT_DENIED, "Winch: length missing")
        now_l = self.length()[0]
        target = min(max(now_l + float(length), self.l_min), self.l_max)
        note = "" if abs(target - (now_l + length)) < 1e-6 else f"Winch: length limited to {target:.2f} m"
        self._move(target, rate if math.isfinite(rate) else 0.0)
        return C.MAV_RESULT_ACCEPTED, note

    def _rate(self, _length, rate):
        if not math.isfinite(rate):
            return self._refuse(C.MAV_RESULT_DENIED, "Winch: rate missing")
        if rate == 0.0:
            return self._hold(0.0, 0.0)
        return self._move(self.l_max if rate > 0 else self.l_min, rate)

    def _lock(self, _length, _rate):
        if self.length()[0] > self.l_min + _AT:
            return self._refuse(C.MAV_RESULT_DENIED, "Winch: lock needs the line fully retracted")
        return self._stop("locking")

    def _deliver(self, _length, _rate):
        return self._move(self.l_max, RATE_MAX_M_S, "drop")

    def _hold(self, _length, _rate):
        return self._stop("hold")

    def _stop(self, state: str):
        """Stop the line where it is and enter ``state`` (hold, locking)."""
        self._freeze()
        self.flags = 0
        self._enter(state)
        return C.MAV_RESULT_ACCEPTED, ""

    def _retract(self, _length, _rate):
        return self._move(self.l_min, RATE_MAX_M_S, "retract")

    def _load_line(self, _length, _rate):
        return self._move(self.l_min, RATE_MAX_M_S, "move", FLAG["load_line"])

    def _abandon(self, _length, _rate):
        return self._move(self.l_max, RATE_MAX_M_S, "move", FLAG["abandon_line"])

    def _load_payload(self, _length, _rate):
        return self._move(self.l_min + LOAD_PAYLOAD_M, RATE_MAX_M_S, "move", FLAG["load_payload"])

    # ---- sequences -----------------------------------------------------------------------------------------------
    def update(self) -> None:
        """Advance the DELIVER, RETRACT and LOCK sequences (call at the autopilot's rate or faster)."""
        t = float(self.loop.t)
        ph = self.phase
        if ph == "drop" and self.payload_height() <= ARREST_HEIGHT_M:
            self._segment(self.l_max, ARREST_RATE_M_S)
            self._enter("arrest")
        elif ph in ("drop", "arrest") and (self.payload_height() <= 0.0 or self._arrived()):
            self._freeze()
            self._enter("touchdown")
        elif ph == "touchdown" and t - self._phase_t >= TOUCHDOWN_S:
            self._segment(self.l_min, RATE_MAX_M_S)
            self._enter("retract")
        elif ph == "retract" and self._arrived():
            self._enter("locking")
        elif ph == "locking" and t - self._phase_t >= LOCKING_S:
            self._enter("locked")
        elif ph == "move" and self._arrived():
            self._enter("hold")

    def status_flags(self) -> int:
        length, rate = self.length()
        f = FLAG["healthy"] | self.flags
        if length <= self.l_min + _AT:
            f |= FLAG["fully_retracted"]
        if abs(rate) > 1e-3:
            f |= FLAG["moving"]
        if self.phase != "relaxed":
            f |= FLAG["clutch_engaged"]
        f |= {"locked": FLAG["locked"], "locking": FLAG["locking"], "drop": FLAG["dropping"],
              "arrest": FLAG["arresting"], "touchdown": FLAG["ground_sense"],
              "retract": FLAG["retracting"]}.get(self.phase, 0)
        return f

    # ---- messages ------------------------------------------------------------------------------------------------
    def _mine(self, msg: Any) -> Any:
        msg.src_component = WINCH_COMPID      # packed as compid 169 (UdpLink.pack)
        return msg

    def status(self, now: float) -> Any:
        """WINCH_STATUS: length (m), speed (m/s, positive paying out), tension (kg), no electrical sensors."""
        length, rate = self.length()
        tension_n = float(self.loop.diag[L.DG_TENSION]) if self.loop.p[L.P_PAY_ON] else 0.0
        kg = max(tension_n, 0.0) / float(self.loop.vehicle.gravity)
        return self._mine(C.MAVLink_winch_status_message(self.clock.time_usec(now), length, rate, kg, math.nan,
                                                         math.nan, _INT16_MAX, self.status_flags()))

    def heartbeat(self) -> Any:
        active = self.phase not in ("hold", "locked")
        return self._mine(C.MAVLink_heartbeat_message(C.MAV_TYPE_WINCH, C.MAV_AUTOPILOT_INVALID, 0, 0,
                                                      C.MAV_STATE_ACTIVE if active else C.MAV_STATE_STANDBY, 3))

    def tick(self, now: float) -> list[Any]:
        """The sequences, and the HEARTBEAT when due (once a wall second); returns the messages to broadcast."""
        self.update()
        if now >= self._next_hb:
            self._next_hb = now + 1.0 if now - self._next_hb > 1.0 else self._next_hb + 1.0
            return [self.heartbeat()]
        return []

    def execute(self, cmd: Command, now: float, link: int) -> tuple[Verdict, list]:
        """A command of :data:`COMMANDS` addressed to compid 169 (normalised, de-duplicated and checked by
        :attr:`command_server`): DO_WINCH, or REQUEST_MESSAGE of WINCH_STATUS / HEARTBEAT → (verdict, what follows
        the ACK)."""
        if cmd.command == C.MAV_CMD_DO_WINCH:
            result, text = self.command(cmd.p)
            return Verdict(result, text), []
        if cmd.p[0] == C.MAVLINK_MSG_ID_WINCH_STATUS:         # REQUEST_MESSAGE
            return Verdict(C.MAV_RESULT_ACCEPTED), [Out(link, self.status(now))]
        if cmd.p[0] == C.MAVLINK_MSG_ID_HEARTBEAT:
            return Verdict(C.MAV_RESULT_ACCEPTED), [Out(link, self.heartbeat())]
        return Verdict(C.MAV_RESULT_UNSUPPORTED), []
