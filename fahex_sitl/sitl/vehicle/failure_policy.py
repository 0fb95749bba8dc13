"""PX4 failure injection: ``MAV_CMD_INJECT_FAILURE``, allowed only while ``SYS_FAILURE_EN`` is 1 (docs/mavlink.md).

p1 ``FAILURE_UNIT``, p2 ``FAILURE_TYPE``, p3 instance (1-based; 0 = all):

- motors: OFF, any other failure type = half thrust, OK restores; through ``SIM_ENGINE_FAIL`` / ``SIM_ENGINE_MUL``,
  so the parameters show what was injected;
- gyro, accelerometer, magnetometer, barometer, GPS: the measurement the cascade uses (rates, velocity, attitude,
  position) is frozen (OFF, STUCK) or replaced by nonsense (GARBAGE, WRONG); a lost GPS is reported (SYS_STATUS,
  GPS_RAW_INT fix type) and the vehicle lands;
- MAVLink signal: OFF drops every message both ways (only this command, to restore it, still gets through:
  :meth:`FailurePolicy.admits`).

Other units and types are ``MAV_RESULT_UNSUPPORTED``; a bad motor instance or a refused parameter is ``DENIED``.
"""

from __future__ import annotations

import math
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from ...mavlink.command_server import Command
from ...mavlink.param_server import ParamStore
from ..autopilot import Autopilot, Verdict

__all__ = ["FailurePolicy", "SENSOR_FAILURE_GROUPS", "COMMANDS"]

C = mavlink
#: failure units of MAV_CMD_INJECT_FAILURE that corrupt a measurement group of the cascade
SENSOR_FAILURE_GROUPS = {C.FAILURE_UNIT_SENSOR_GYRO: "rates", C.FAILURE_UNIT_SENSOR_ACCEL: "velocity",
                         C.FAILURE_UNIT_SENSOR_MAG: "attitude", C.FAILURE_UNIT_SENSOR_BARO: "position",
                         C.FAILURE_UNIT_SENSOR_GPS: "position"}
#: FAILURE_TYPE → what the cascade's measurement group does
_SENSOR_MODES = {C.FAILURE_TYPE_OK: "ok", C.FAILURE_TYPE_OFF: "stuck", C.FAILURE_TYPE_STUCK: "stuck",
                 C.FAILURE_TYPE_GARBAGE: "garbage", C.FAILURE_TYPE_WRONG: "garbage"}
_N_MOTORS = 6
_HALF_THRUST = 0.5           # SIM_ENGINE_MUL of a failure type other than OFF


class FailurePolicy:
    """What an injected failure does to the vehicle and to the link.

    Parameters
    ----------
    autopilot : receives the sensor failures (``sensor_failure``).
    params : the parameter store (``SYS_FAILURE_EN``, ``SIM_ENGINE_FAIL``, ``SIM_ENGINE_MUL``).
    """

    def __init__(self, autopilot: Autopilot, params: ParamStore):
        self.ap = autopilot
        self.params = params
        self.signal_lost = False     # the MAVLink signal is failed: nothing in or out

    def admits(self, msg: Any) -> bool:
        """Whether a received message gets through: all do, unless the signal is lost; then only the command that
        restores it."""
        if not self.signal_lost:
            return True
        return (msg.get_type() in ("COMMAND_LONG", "COMMAND_INT") and msg.command == C.MAV_CMD_INJECT_FAILURE
                and int(msg.param1) == C.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL)

    def inject(self, c: Command, now: float = 0.0, link: int = 0) -> tuple[Verdict, list]:
        """MAV_CMD_INJECT_FAILURE, as a command handler (module docstring)."""
        if int(self.params["SYS_FAILURE_EN"]) != 1:
            return Verdict(C.MAV_RESULT_DENIED, "Failure injection disabled: set SYS_FAILURE_EN to 1"), []
        if not all(math.isfinite(v) for v in c.p[:3]):
            return Verdict(C.MAV_RESULT_DENIED, "Failure injection: unit, type and instance needed"), []
        unit, kind, inst = int(c.p[0]), int(c.p[1]), int(c.p[2])
        if unit == C.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL:
            return self._signal(kind), []
        if unit in SENSOR_FAILURE_GROUPS:
            return self._sensor(unit, kind), []
        if unit != C.FAILURE_UNIT_SYSTEM_MOTOR:
            return Verdict(C.MAV_RESULT_UNSUPPORTED, f"Failure injection: unit {unit} not simulated"), []
        return self._motor(kind, inst), []

    def _signal(self, kind: int) -> Verdict:
        if kind not in (C.FAILURE_TYPE_OK, C.FAILURE_TYPE_OFF):
            return Verdict(C.MAV_RESULT_UNSUPPORTED, "Failure injection: MAVLink signal OK or OFF only")
        self.signal_lost = kind == C.FAILURE_TYPE_OFF
        return Verdict(C.MAV_RESULT_ACCEPTED)

    def _sensor(self, unit: int, kind: int) -> Verdict:
        mode = _SENSOR_MODES.get(kind)
        if mode is None:
            return Verdict(C.MAV_RESULT_UNSUPPORTED, f"Failure injection: type {kind} not simulated")
        self.ap.sensor_failure(SENSOR_FAILURE_GROUPS[unit], mode, gps=unit == C.FAILURE_UNIT_SENSOR_GPS)
        return Verdict(C.MAV_RESULT_ACCEPTED)

    def _motor(self, kind: int, inst: int) -> Verdict:
        if not 0 <= inst <= _N_MOTORS:
            return Verdict(C.MAV_RESULT_DENIED, f"Failure injection: no motor {inst}")
        bits = (1 << _N_MOTORS) - 1 if inst == 0 else 1 << (inst - 1)
        mask = int(self.params["SIM_ENGINE_FAIL"])
        if kind == C.FAILURE_TYPE_OK:
            mask &= ~bits
            mul = float(self.params["SIM_ENGINE_MUL"])
        else:
            mask |= bits
            mul = 0.0 if kind == C.FAILURE_TYPE_OFF else _HALF_THRUST
        for name, value in (("SIM_ENGINE_MUL", mul), ("SIM_ENGINE_FAIL", mask)):
            res = self.params.set(name, value)
            if not res.ok:
                return Verdict(C.MAV_RESULT_DENIED, f"Failure injection: {res.reason}")
        return Verdict(C.MAV_RESULT_ACCEPTED)


def _inject(ctx, c: Command, now: float, link: int) -> tuple[Verdict, list]:
    """MAV_CMD_INJECT_FAILURE through the vehicle's policy (``ctx.failures``)."""
    return ctx.failures.inject(c, now, link)


#: ``MAV_CMD → handler``.
COMMANDS = {C.MAV_CMD_INJECT_FAILURE: _inject}
