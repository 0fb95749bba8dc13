"""Offboard (PX4 OFFBOARD): follow typed position/velocity setpoints and attitude targets.

A :class:`PositionSetpoint` is already in absolute local NED (the MAVLink side resolves the frame and the
``type_mask``, :mod:`fahex_sitl.sitl.vehicle.offboard_messages`): per axis group position, else velocity, else hold.
Accelerations are ignored (the cascade takes no acceleration feed-forward). An :class:`AttitudeTarget` (attitude or
body rates with collective or body thrust; without thrust, roll and pitch are held **independently of position**:
fully actuated, the position loop keeps working with lateral force) lapses after COM_OF_LOSS_T without a new one.
Entry is DENIED unless setpoints are arriving (one within :data:`SETPOINT_FRESH_S`); without any for COM_OF_LOSS_T the
vehicle goes to Hold.

Thrust is normalised to the largest collective thrust the six rotors make (:func:`max_thrust`), as PX4 normalises
its thrust setpoint; ``MPC_THR_HOVER`` publishes the hover value (:func:`hover_thrust`). Body rates move the roll and
pitch target at every autopilot update (:func:`integrate_rates`: the cascade's inner loop takes angles, not rates).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

import numpy as np

from ...mavlink.px4_modes import FlightMode
from .events import denied
from .task import FlightTask

__all__ = ["PositionSetpoint", "AttitudeTarget", "NOTHING", "OffboardTask", "SETPOINT_FRESH_S", "max_thrust",
           "hover_thrust", "integrate_rates", "clip"]

M = mavlink
SETPOINT_FRESH_S = 0.5    # wall s: an offboard setpoint this recent means "streaming" (entry condition)

Vec2 = tuple[float, float]


@dataclass(frozen=True)
class PositionSetpoint:
    """One offboard target in absolute local NED (m, m/s, m/s², rad, rad/s); None: not given."""

    pos_xy: Vec2 | None = None
    pos_z: float | None = None
    vel_xy: Vec2 | None = None
    vel_z: float | None = None
    accel: tuple[float, float, float] | None = None
    yaw: float | None = None
    yaw_rate: float | None = None


@dataclass
class AttitudeTarget:
    """The latest attitude target (mutable: body rates move it)."""

    roll: float | None                # rad; None (as decoded): keep the roll and pitch flown
    pitch: float | None               # rad
    yaw: float | None                 # rad; None: yaw-rate mode
    yaw_rate: float                   # rad/s (yaw-rate mode)
    rates: tuple[float, float] | None = None    # body roll, pitch rates (rad/s) integrated into roll/pitch
    thrust: np.ndarray | None = None  # normalised body thrust FRD; None: the position loops keep the height


#: A target that changes nothing (everything ignored).
NOTHING = AttitudeTarget(0.0, 0.0, None, 0.0)


def max_thrust(loop) -> float:
    """Largest collective (body −z) thrust of the healthy rotors at their upper bound, N: thrust 1.0."""
    return float(-(loop.m_nominal[2] * loop.ub).sum())


def hover_thrust(loop) -> float:
    """Normalised collective thrust that carries the vehicle's weight (PX4's ``MPC_THR_HOVER``)."""
    return float(loop.vehicle.mass * loop.vehicle.gravity / max_thrust(loop))


def clip(a: float, lim: float) -> float:
    """``a`` limited to ``[-lim, lim]``."""
    return min(max(a, -lim), lim)


def integrate_rates(tgt: AttitudeTarget, dt: float, tilt_max: float) -> None:
    """Move the roll/pitch target by the body rates over ``dt`` simulated seconds (near level, body and Euler rates
    agree)."""
    if tgt.rates is None:
        return
    tgt.roll = clip(tgt.roll + tgt.rates[0] * dt, tilt_max)
    tgt.pitch = clip(tgt.pitch + tgt.rates[1] * dt, tilt_max)


class OffboardTask(FlightTask):
    """OFFBOARD (module docstring)."""

    def __init__(self, ap):
        super().__init__(ap)
        self.sp: PositionSetpoint | None = None
        self.sp_wall = -math.inf
        self.att: AttitudeTarget | None = None
        self.att_wall = -math.inf
        self.att_active = False

    # ---- inputs --------------------------------------------------------------------------------------------------
    def fresh(self) -> bool:
        """A setpoint of either kind arrived within :data:`SETPOINT_FRESH_S` (wall)."""
        return self.ap.wall - max(self.sp_wall, self.att_wall) <= SETPOINT_FRESH_S

    def position(self, wall: float, sp: PositionSetpoint) -> None:
        """A new position/velocity setpoint (applied at once in Offboard, armed)."""
        self.sp = sp
        self.sp_wall = wall
        if self.ap.mode == FlightMode.OFFBOARD and self.ap.armed:
            self.enter()

    def attitude(self, wall: float, tgt: AttitudeTarget) -> None:
        """A new attitude target (applied at once in Offboard, armed); one without roll and pitch keeps the ones of
        the last target (level without one)."""
        if tgt.roll is None or tgt.pitch is None:
            prev = self.att
            tgt.roll, tgt.pitch = (prev.roll, prev.pitch) if prev is not None else (0.0, 0.0)
        self.att = tgt
        self.att_wall = wall
        if self.ap.mode == FlightMode.OFFBOARD and self.ap.armed:
            self._apply_attitude()

    # ---- the task ------------------------------------------------------------------------------------------------
    def can_enter(self) -> str | None:
        return None if self.fresh() else "Offboard: no setpoints streaming"

    def arm_refusal(self):
        return None if self.fresh() else denied("Arming denied: no offboard setpoints")

    def _loss_s(self) -> float:
        return float(self.ap.params["COM_OF_LOSS_T"])

    def enter(self) -> None:
        ap, sp = self.ap, self.sp
        if sp is not None and ap.wall - self.sp_wall <= self._loss_s():
            vel_xy = sp.vel_xy if sp.pos_xy is not None or sp.vel_xy is not None else (0.0, 0.0)
            vel_z = sp.vel_z if sp.pos_z is not None or sp.vel_z is not None else 0.0
            ap.setpoints.command(pos_xy=sp.pos_xy, vel_xy=vel_xy, pos_z=sp.pos_z, vel_z=vel_z, yaw=sp.yaw,
                                 yaw_rate=sp.yaw_rate)
        else:
            ap.setpoints.hold_here(ap.state, ap.airborne)
        if self.att is not None and ap.wall - self.att_wall <= self._loss_s():
            self._apply_attitude()

    def update(self, dt: float) -> None:
        ap = self.ap
        loss = self._loss_s()
        if self.att_active and self.att is not None and self.att.rates:
            integrate_rates(self.att, dt, math.radians(float(ap.params["MPC_TILTMAX_AIR"])))
            self._apply_attitude()
        if self.att_active and ap.wall - self.att_wall > loss:
            self.leave()
        if ap.wall - max(self.sp_wall, self.att_wall) > loss:
            ap.events.say("Offboard setpoints lost: Hold", M.MAV_SEVERITY_WARNING)
            ap.commander.switch(FlightMode.HOLD)

    def leave(self) -> None:
        """Release the attitude override (back to the position loops)."""
        if self.att_active:
            self.ap.setpoints.release()
            self.att_active = False

    def _apply_attitude(self) -> None:
        """The target into the cascade: attitude override, heading, direct thrust."""
        tgt, sp = self.att, self.ap.setpoints
        sp.attitude(tgt.roll, tgt.pitch)
        if tgt.yaw is not None:
            sp.command(yaw=tgt.yaw)
        else:
            sp.command(yaw_rate=tgt.yaw_rate)
        if tgt.thrust is None:
            sp.direct_off()
        else:
            sp.direct_force(tgt.thrust * max_thrust(self.ap.loop))
        self.att_active = True

