"""The only writer of the closed loop's command vector (``loop.cmd``, :mod:`fahex_sitl.control.layout` ``C_*``).

Every role of the autopilot steers through :class:`Setpoints`: reference targets per axis group (position, else
velocity; heading, else yaw rate), the reference limits from the parameters, the hold and ground-idle targets, the
landing descent profile, arming and the attitude / direct-force overrides of the manual and attitude-offboard modes.
Reading the vector (what is commanded now) is free; writing it happens only here.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from ...control import layout as CL

if TYPE_CHECKING:
    from ...mavlink.param_server import ParamStore
    from ...sim.closed_loop import ClosedLoop

__all__ = ["Setpoints", "GROUND_PRESS_M"]

GROUND_PRESS_M = 0.5      # m below ground the idle target sits, so an armed vehicle on the ground stays there


class Setpoints:
    """Writes ``loop.cmd`` for the autopilot (module docstring).

    Parameters
    ----------
    loop : the closed loop (its ``cmd`` vector and its command API: ``arm``, ``attitude``, ``set_speed_limit``).
    params : the parameter store (MPC_* limits and landing speeds).
    """

    def __init__(self, loop: ClosedLoop, params: ParamStore):
        self.loop = loop
        self.params = params
        self.speed_h = float(params["MPC_XY_CRUISE"])   # horizontal speed limit in use (m/s)

    # ---- targets -------------------------------------------------------------------------------------------------
    def command(self, *, pos_xy=None, vel_xy=None, pos_z: float | None = None, vel_z: float | None = None,
                yaw: float | None = None, yaw_rate: float | None = None) -> None:
        """Write the reference targets per axis group. An axis group without position or velocity keeps what it
        had."""
        cmd = self.loop.cmd
        if pos_xy is not None:
            cmd[CL.C_POS], cmd[CL.C_POS + 1] = float(pos_xy[0]), float(pos_xy[1])
            cmd[CL.C_MODE_XY] = 0.0
        elif vel_xy is not None:
            cmd[CL.C_VEL], cmd[CL.C_VEL + 1] = float(vel_xy[0]), float(vel_xy[1])
            cmd[CL.C_MODE_XY] = 1.0
        if pos_z is not None:
            cmd[CL.C_POS + 2] = float(pos_z)
            cmd[CL.C_MODE_Z] = 0.0
        elif vel_z is not None:
            cmd[CL.C_VEL + 2] = float(vel_z)
            cmd[CL.C_MODE_Z] = 1.0
        if yaw is not None:
            cmd[CL.C_YAW] = float(yaw)
            cmd[CL.C_MODE_YAW] = 0.0
        elif yaw_rate is not None:
            cmd[CL.C_YAWRATE] = float(yaw_rate)
            cmd[CL.C_MODE_YAW] = 1.0

    @property
    def position_target(self) -> np.ndarray:
        """The commanded position (NED, a copy)."""
        return self.loop.cmd[CL.C_POS:CL.C_POS + 3].copy()

    @property
    def yaw_mode_heading(self) -> bool:
        """True when the heading (not a yaw rate) is commanded."""
        return self.loop.cmd[CL.C_MODE_YAW] == 0.0

    def braking_point(self, st) -> np.ndarray:
        """Where the vehicle stops horizontally braking at MPC_ACC_HOR (NE)."""
        v = st.vel_ned[:2]
        a = max(float(self.params["MPC_ACC_HOR"]), 0.1)
        return st.pos_ned[:2] + v * np.linalg.norm(v) / (2.0 * a)

    def hold_here(self, st, airborne: bool) -> None:
        """Hold the braking point (air) or sit at idle (ground), keeping the heading being steered to."""
        if not airborne:
            self.ground_idle(st)
            return
        yaw = float(self.loop.cmd[CL.C_YAW]) if self.yaw_mode_heading else st.yaw
        self.command(pos_xy=self.braking_point(st), pos_z=float(st.pos_ned[2]), yaw=yaw)

    def ground_idle(self, st) -> None:
        """On the ground: press the target below the ground where the vehicle sits."""
        self.command(pos_xy=st.pos_ned[:2], pos_z=GROUND_PRESS_M, yaw=st.yaw)

    def descend(self, xy, agl: float) -> None:
        """Hold ``xy``, descend at the landing speed profile (MPC_LAND_SPEED below MPC_LAND_ALT2)."""
        fast = float(self.params["MPC_Z_VEL_MAX_DN"])
        slow = min(float(self.params["MPC_LAND_SPEED"]), fast)
        vz = slow if agl <= float(self.params["MPC_LAND_ALT2"]) else fast
        self.command(pos_xy=xy, vel_z=vz)

    def reset_reference(self) -> None:
        """Snap the reference to the measured state (before a takeoff from the ground)."""
        self.loop.cmd[CL.C_RESET_REF] = 1.0

    def arm(self, armed: bool) -> None:
        self.loop.arm(armed)

    # ---- limits --------------------------------------------------------------------------------------------------
    def apply_limits(self) -> None:
        """The reference limits from the parameters (after the store changed)."""
        p, cmd = self.params, self.loop.cmd
        self.speed_h = min(self.speed_h, float(p["MPC_XY_VEL_MAX"]))
        self.loop.set_speed_limit(self.speed_h)
        cmd[CL.C_VMAX_UP] = float(p["MPC_Z_VEL_MAX_UP"])
        cmd[CL.C_VMAX_DN] = float(p["MPC_Z_VEL_MAX_DN"])
        cmd[CL.C_AMAX] = float(p["MPC_ACC_HOR"])
        cmd[CL.C_MAX_TILT] = math.radians(float(p["MPC_TILTMAX_AIR"]))
        cmd[CL.C_YAWRATE_MAX] = math.radians(float(p["MPC_YAWRAUTO_MAX"]))
        cmd[CL.C_FLAT_LIMIT] = float(p["FAH_FLAT_LIM"])
        cmd[CL.C_LATERAL] = float(p["FAH_LATERAL"])

    def set_speed(self, speed: float) -> None:
        """Horizontal speed of the auto modes, clipped to 0.1 … MPC_XY_VEL_MAX."""
        self.speed_h = min(max(float(speed), 0.1), float(self.params["MPC_XY_VEL_MAX"]))
        self.loop.set_speed_limit(self.speed_h)

    def speed_limit(self, horizontal: float) -> None:
        """A temporary horizontal limit (a manual mode's); :meth:`restore_speed` ends it."""
        self.loop.set_speed_limit(horizontal)

    def restore_speed(self) -> None:
        self.loop.set_speed_limit(self.speed_h)

    def climb_limit(self, up: float | None = None, down: float | None = None) -> None:
        """Vertical speed limits (m/s), each clipped to its MPC_Z_VEL_MAX_* parameter."""
        if up is not None:
            self.loop.cmd[CL.C_VMAX_UP] = min(up, float(self.params["MPC_Z_VEL_MAX_UP"]))
        if down is not None:
            self.loop.cmd[CL.C_VMAX_DN] = min(down, float(self.params["MPC_Z_VEL_MAX_DN"]))

    # ---- overrides -----------------------------------------------------------------------------------------------
    def attitude(self, roll: float, pitch: float) -> None:
        """Hold roll and pitch independently of the position loop."""
        self.loop.attitude(roll, pitch)

    def direct_lateral_off(self) -> None:
        """Direct body F_x, F_y at zero (no lateral force: the tilt makes it, as on a conventional multirotor)."""
        cmd = self.loop.cmd
        cmd[CL.C_FORCE] = cmd[CL.C_FORCE + 1] = 0.0
        cmd[CL.C_DIRECT] = float(int(cmd[CL.C_DIRECT]) | 1)

    def direct_force(self, force=None, fz: float | None = None) -> None:
        """Direct body force (N, FRD) on every axis: ``force`` (3,) or only ``fz`` (x, y keep theirs)."""
        cmd = self.loop.cmd
        if force is not None:
            cmd[CL.C_FORCE:CL.C_FORCE + 3] = force
        if fz is not None:
            cmd[CL.C_FORCE + 2] = float(fz)
        cmd[CL.C_DIRECT] = 3.0

    def direct_off(self) -> None:
        """No direct force: the position loops make it."""
        self.loop.cmd[CL.C_DIRECT] = 0.0

    def release(self) -> None:
        """Back to the position loops: no attitude override, no direct force."""
        self.loop.attitude(None)
        self.loop.cmd[CL.C_DIRECT] = 0.0
