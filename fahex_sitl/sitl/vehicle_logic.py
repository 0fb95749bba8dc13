"""Vehicle behaviour as pure state machines: PX4 flight modes, arming, the landed detector, auto-disarm, the mission
executor, RTL, offboard setpoints and the GCS link-loss failsafe.

:class:`Autopilot` drives a :class:`~fahex_sitl.sitl.engine.ClosedLoop` through its API only (``arm``, ``goto``,
``velocity``, ``attitude``, ``set_speed_limit``, ``set_wind``, ``set_rotor_health`` and the named command vector
``cmd``/``C_*``). It owns no socket and reads no clock (STYLE.md habit 7): :meth:`Autopilot.update` is fed the
simulated time (vehicle behaviour: hold times, delays, auto-disarm after landing) and the wall time (protocol-side
timers: offboard setpoint loss, GCS link loss, auto-disarm before takeoff, which waits for a human); commands are
method calls returning a :class:`Verdict` (a ``MAV_RESULT`` and a reason); what happened is returned as
:data:`Event` values (status texts, items reached, mode and arming changes) that the MAVLink side turns into
messages. Nothing here knows MAVLink framing; mission items are the typed
:class:`~fahex_sitl.mission.items.MissionItem`.

Flight modes (PX4 ``custom_mode = main << 16 | sub << 24``, MAVLINK.md §2)
--------------------------------------------------------------------------
======== ===================== ================================================================================
mode     PX4 (main, sub)       behaviour
======== ===================== ================================================================================
Hold     AUTO.LOITER (4, 3)    hold the braking point (in air) or sit at idle (on ground); boot mode
Takeoff  AUTO.TAKEOFF (4, 2)   climb vertically to the takeoff altitude when armed, then Hold
Mission  AUTO.MISSION (4, 4)   run the mission; started on the ground it takes off by itself
Return   AUTO.RTL (4, 5)       climb to max(RTL_RETURN_ALT, current), fly home, land, disarm
Land     AUTO.LAND (4, 6)      descend in place (MPC_LAND_SPEED below MPC_LAND_ALT2), land, disarm
Offboard OFFBOARD (6, 0)       follow SET_POSITION_TARGET_* / SET_ATTITUDE_TARGET; entry DENIED unless
                               setpoints are arriving; Hold after COM_OF_LOSS_T without them
Position POSCTL (3, 0)         MANUAL_CONTROL sticks: velocity, climb rate, yaw rate (:mod:`.manual`)
Altitude ALTCTL (2, 0)         sticks: tilt (no lateral force), climb rate, yaw rate (:mod:`.manual`)
Stabil.  STABILIZED (7, 0)     sticks: tilt and collective thrust (:mod:`.manual`)
Orbit    POSCTL.ORBIT (3, 1)   MAV_CMD_DO_ORBIT: circle a centre (:mod:`.orbit`)
Follow   AUTO.FOLLOW (4, 8)    FOLLOW_TARGET: fly at FLW_TGT_DST / _HT / _FA from the target (:mod:`.follow_target`)
======== ===================== ================================================================================

The last five live in their own modules as tasks (:mod:`fahex_sitl.sitl.flight_tasks`); docs/mavlink.md describes
them.

Landed detector
    The vehicle is *airborne* once armed and more than 0.3 m above the ground; it has *landed* when the model
    reports ground contact (or it is within 5 cm of the ground, still) for 0.3 s of simulated time.
    ``landed_state``: ON_GROUND when not airborne, TAKEOFF while climbing in a takeoff, LANDING while descending to
    land, IN_AIR otherwise.
Auto-disarm
    ``COM_DISARM_LAND`` (2 s, simulated time) after landing; ``COM_DISARM_PRFLT`` (10 s, *wall* time: it waits for an
    operator, whatever the speed-up) after arming without taking off.
Arming
    Refused in Return and Land (TEMPORARILY_REJECTED), in Mission without a mission, in Offboard without setpoints,
    when pre-arm checks fail and when not on the ground (DENIED); ``force`` (21196 / 2989) skips every check.
    Arming in Takeoff or Mission starts the climb (QGC: "Takeoff" = NAV_TAKEOFF then arm; "Start Mission" = Mission
    mode then arm). Disarming in the air needs ``force`` (a kill: the motors stop). After a disarm the vehicle is in
    Hold (PX4 refuses to arm in Return/Land; Hold is the mode MAVSDK switches to before arming).
Mission executor (PX4 semantics, seq 0 is a real item)
    NAV_TAKEOFF (vertical climb; reached at altitude), NAV_WAYPOINT (acceptance radius param2, 0 → NAV_ACC_RAD;
    altitude acceptance NAV_MC_ALT_RAD; heading param4, NaN keeps the heading, else the item waits until within 10°;
    hold param1 s), NAV_LOITER_TIME (param1 s), NAV_LOITER_UNLIM (reached on arrival, then forever), NAV_LAND (fly
    over the point, descend; reached on touchdown, the mission is then complete), NAV_RETURN_TO_LAUNCH (reached when
    executed; switches to Return as PX4 does), NAV_DELAY (param1 s in place), DO_CHANGE_SPEED (param1 0/1
    horizontal, 2 climb, 3 descent; param2 m/s, −1 unchanged, −2 default), DO_JUMP (param1 target, param2 repeats,
    −1 forever; counters reset when the mission restarts) and DO_SET_HOME (param1 1: here, else the item's position).
    ``MISSION_ITEM_REACHED`` is emitted once each time an item completes (PX4: after its hold time), DO items when
    executed. Started on the ground, the mission first climbs to the altitude of its first positional item.
    The end of the plan without Return or Land ⇒ Hold, ``mission_state`` COMPLETE. Leaving Mission mode pauses;
    entering it again resumes the current item; a COMPLETE mission restarts from item 0. A new plan uploaded while
    flying it ⇒ Hold (its items are not mixed with the old ones).
Offboard (MAVLINK.md §9)
    Position targets in LOCAL_NED (1), LOCAL_OFFSET_NED (7), BODY_NED (8: velocities rotated by the heading),
    BODY_OFFSET_NED (9) and BODY_FRD (12, as 9), or global (5 AMSL, 6 and 11 above home), honouring ``type_mask``
    per axis group: position, else velocity, else hold. Accelerations are ignored. ``SET_ATTITUDE_TARGET``
    (:mod:`fahex_sitl.sitl.attitude_offboard`): attitude or body rates with collective thrust or ``thrust_body``
    (direct body force); with the throttle ignored, roll and pitch are held **independently of position** (fully
    actuated: the position loop keeps working with lateral force); it lapses after COM_OF_LOSS_T without a new one.
GCS link loss (MAVLINK.md §11)
    Off by default (``NAV_DLL_ACT`` 0). With 1/2/3, once a GCS heartbeat has been seen, losing them for
    ``COM_DL_LOSS_T`` s (wall) while flying switches to Hold/Return/Land, once per loss, with a STATUSTEXT.
Geofence (:mod:`fahex_sitl.sitl.geofence`)
    The accepted FENCE plan (:meth:`Autopilot.set_fence`) plus ``GF_MAX_HOR_DIST``/``GF_MAX_VER_DIST`` (from home;
    0 off) are checked at every update (not predictive: the position, not the braking point). ``fence_breach`` is
    the reason while breached (SYS_STATUS clears the GEOFENCE health bit). Armed and airborne, a new breach says
    "Geofence breach: <reason>" once and takes the ``GF_ACTION`` (0 none: silent, 1 warning only, 2 Hold (default,
    as PX4), 3 Return, 4 Terminate: motors off, 5 Land); it re-arms once the vehicle is back inside.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import NamedTuple, Union

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from ..control import layout as CL
from ..mavlink.param_server import ParamStore
from ..mission.items import INT32_MAX, Mission, MissionItem
from ..model import layout as L
from ..model.battery import Battery
from ..model.rotation import quat_to_euler
from ..model.wind import WindConfig
from . import attitude_offboard as AO
from .geo import GeoPoint, LocalFrame
from .geofence import Geofence

__all__ = [
    "FlightMode", "MODE_CODES", "px4_custom_mode", "mode_from_px4", "mode_from_custom_mode", "base_mode_flags",
    "Verdict", "StatusText", "ItemReached", "CurrentItem", "ModeChanged", "ArmedChanged", "HomeChanged",
    "LandedChanged", "Event", "VehicleState", "Autopilot",
    "TAKEOFF_DETECT_M", "LAND_DETECT_S", "FORCE_ARM_MAGIC", "FORCE_ARM_QGC",
]

M = mavlink
FORCE_ARM_MAGIC = 21196   # MAV_CMD_COMPONENT_ARM_DISARM param2: force (arm or disarm, also in the air)
FORCE_ARM_QGC = 2989      # QGC "force arm"
TAKEOFF_DETECT_M = 0.3    # m above ground: airborne
LAND_DETECT_S = 0.3       # s of ground contact (simulated): landed
GROUND_PRESS_M = 0.5      # m below ground the idle target sits, so an armed vehicle on the ground stays there
TAKEOFF_DONE_M = 0.3      # m: takeoff altitude reached
YAW_ACCEPT_RAD = math.radians(10.0)
SETPOINT_FRESH_S = 0.5    # wall s: an offboard setpoint this recent means "streaming" (entry condition)
MAX_DO_ITEMS = 256        # DO items executed in one update (a DO_JUMP loop without nav items ends here)

_PX4_MAIN_ALTCTL, _PX4_MAIN_POSCTL, _PX4_MAIN_AUTO, _PX4_MAIN_OFFBOARD, _PX4_MAIN_STABILIZED = 2, 3, 4, 6, 7
_SUB_TAKEOFF, _SUB_LOITER, _SUB_MISSION, _SUB_RTL, _SUB_LAND, _SUB_FOLLOW = 2, 3, 4, 5, 6, 8
_SUB_ORBIT = 1   # POSCTL.ORBIT


class FlightMode(enum.Enum):
    """The PX4 modes we implement (value: the name PX4/QGC show)."""

    HOLD = "Hold"
    TAKEOFF = "Takeoff"
    MISSION = "Mission"
    RTL = "Return"
    LAND = "Land"
    OFFBOARD = "Offboard"
    POSITION = "Position"
    ALTITUDE = "Altitude"
    STABILIZED = "Stabilized"
    ORBIT = "Orbit"
    FOLLOW_TARGET = "Follow target"


#: Modes flown from MANUAL_CONTROL sticks (:mod:`fahex_sitl.sitl.manual`).
MANUAL_MODES = frozenset({FlightMode.POSITION, FlightMode.ALTITUDE, FlightMode.STABILIZED})


#: (main_mode, sub_mode) of each mode (``px4_custom_mode.h``).
MODE_CODES: dict[FlightMode, tuple[int, int]] = {
    FlightMode.HOLD: (_PX4_MAIN_AUTO, _SUB_LOITER),
    FlightMode.TAKEOFF: (_PX4_MAIN_AUTO, _SUB_TAKEOFF),
    FlightMode.MISSION: (_PX4_MAIN_AUTO, _SUB_MISSION),
    FlightMode.RTL: (_PX4_MAIN_AUTO, _SUB_RTL),
    FlightMode.LAND: (_PX4_MAIN_AUTO, _SUB_LAND),
    FlightMode.OFFBOARD: (_PX4_MAIN_OFFBOARD, 0),
    FlightMode.POSITION: (_PX4_MAIN_POSCTL, 0),
    FlightMode.ALTITUDE: (_PX4_MAIN_ALTCTL, 0),
    FlightMode.STABILIZED: (_PX4_MAIN_STABILIZED, 0),
    FlightMode.ORBIT: (_PX4_MAIN_POSCTL, _SUB_ORBIT),
    FlightMode.FOLLOW_TARGET: (_PX4_MAIN_AUTO, _SUB_FOLLOW),
}


def px4_custom_mode(mode: FlightMode) -> int:
    """HEARTBEAT ``custom_mode`` of a mode: ``main << 16 | sub << 24`` (Hold = 0x03040000)."""
    main, sub = MODE_CODES[mode]
    return (main << 16) | (sub << 24)


def mode_from_px4(main: int, sub: int) -> FlightMode | None:
    """The mode for a PX4 (main, sub) pair, or None if we do not implement it (MANUAL, ACRO, AUTO.READY, …)."""
    if main == _PX4_MAIN_OFFBOARD:
        return FlightMode.OFFBOARD
    if main == _PX4_MAIN_POSCTL:
        return {0: FlightMode.POSITION, _SUB_ORBIT: FlightMode.ORBIT}.get(sub)
    if main in (_PX4_MAIN_ALTCTL, _PX4_MAIN_STABILIZED):
        return FlightMode.ALTITUDE if main == _PX4_MAIN_ALTCTL else FlightMode.STABILIZED
    if main == _PX4_MAIN_AUTO:
        for mode, code in MODE_CODES.items():
            if code == (main, sub):
                return mode
    return None


def mode_from_custom_mode(custom_mode: int) -> FlightMode | None:
    """The mode for a 32-bit PX4 ``custom_mode`` (as in HEARTBEAT and the SET_MODE message)."""
    return mode_from_px4((int(custom_mode) >> 16) & 0xFF, (int(custom_mode) >> 24) & 0xFF)


def base_mode_flags(mode: FlightMode, armed: bool) -> int:
    """HEARTBEAT ``base_mode`` as PX4 sets it: CUSTOM_MODE_ENABLED always, AUTO|GUIDED|STABILIZE in auto and offboard
    modes, MANUAL_INPUT|GUIDED|STABILIZE in Position, SAFETY_ARMED when armed (disarmed Hold = 0x1D, armed 0x9D)."""
    f = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if mode == FlightMode.POSITION:
        f |= M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED
    elif mode in MANUAL_MODES:
        f |= M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
    else:
        f |= M.MAV_MODE_FLAG_AUTO_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED
    if armed:
        f |= M.MAV_MODE_FLAG_SAFETY_ARMED
    return f


# ---- results and events ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Verdict:
    """Outcome of a command: ``MAV_RESULT`` and, when refused, the reason (sent as STATUSTEXT)."""

    result: int
    text: str = ""

    @property
    def ok(self) -> bool:
        return self.result == M.MAV_RESULT_ACCEPTED


_OK = Verdict(M.MAV_RESULT_ACCEPTED)


def _denied(text: str) -> Verdict:
    return Verdict(M.MAV_RESULT_DENIED, text)


def _rejected(text: str) -> Verdict:
    return Verdict(M.MAV_RESULT_TEMPORARILY_REJECTED, text)


@dataclass(frozen=True)
class StatusText:
    """A message for the operator (STATUSTEXT)."""

    text: str
    severity: int = M.MAV_SEVERITY_INFO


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


# ---- the autopilot -----------------------------------------------------------------------------------------------
_NAV_POSITIONAL = frozenset({M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_UNLIM, M.MAV_CMD_NAV_LOITER_TIME,
                             M.MAV_CMD_NAV_LAND, M.MAV_CMD_NAV_TAKEOFF})
_AMSL_FRAMES = frozenset({M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT})


@dataclass
class _ItemRun:
    """The nav item being flown (mutable; owned by the executor)."""

    seq: int
    command: int
    target: np.ndarray          # NED (m)
    yaw: float | None           # rad, None: keep
    radius: float               # horizontal acceptance (m)
    alt_radius: float           # vertical acceptance (m)
    hold_s: float               # time to stay once arrived (s); inf: forever
    phase: str = "travel"       # travel | hold | descend | done
    t_arrived: float = math.nan


@dataclass
class _Setpoint:
    """Latest offboard position/velocity target, already in absolute local NED (None: axis group not given)."""

    pos_xy: np.ndarray | None
    pos_z: float | None
    vel_xy: np.ndarray | None
    vel_z: float | None
    yaw: float | None
    yaw_rate: float | None


class Autopilot:
    """Modes, arming, landed detection, mission execution, RTL, offboard and failsafes (module docstring).

    Parameters
    ----------
    loop : the closed loop to drive (must be at rest on the ground at the start).
    params : parameter store (:func:`fahex_sitl.sitl.params.build_param_store`); read at every update.
    frame : local tangent plane at the start position (the NED origin).
    """

    def __init__(self, loop, params: ParamStore, frame: LocalFrame):
        self.loop = loop
        self.params = params
        self.frame = frame
        o = frame.origin
        self.home = GeoPoint(o.lat_deg, o.lon_deg, o.alt_m)
        self.home_ned = np.zeros(3)
        self.mode = FlightMode.HOLD
        self.airborne = False
        self.landed_state = M.MAV_LANDED_STATE_ON_GROUND
        self.battery = Battery()
        self._battery_level = 0
        self.gps_failed = False
        self.failsafe = False
        # mission
        self.mission = Mission()
        self.current_seq = 0
        self.mission_state = M.MISSION_STATE_NO_MISSION
        self._last_seq: int | None = None      # MISSION_START param2
        self._jumps: dict[int, int] = {}
        self._item: _ItemRun | None = None
        self._mission_phase = "idle"           # idle | waiting (for arm) | takeoff | items
        self._takeoff_z = 0.0
        self._takeoff_yaw: float | None = None
        # mode-specific state
        self._phase = ""                        # Takeoff / RTL / Land sub-state
        self._rtl_z = 0.0
        self._land_xy = np.zeros(2)
        self._delay_until = math.nan
        self._speed_h = float(params["MPC_XY_CRUISE"])
        # timers
        self._t = 0.0
        self._wall = 0.0
        self._ground_since: float | None = None
        self._landed_at: float | None = None
        self._arm_wall = 0.0
        self._took_off = False
        self._gcs_seen: float | None = None
        self._gcs_lost = False
        # geofence
        self.fence = Geofence(frame)
        self.fence_breach: str | None = None
        self._fence_acted = False
        # offboard
        self._sp: _Setpoint | None = None
        self._sp_wall = -math.inf
        self._att: AO.AttitudeTarget | None = None
        self._att_wall = -math.inf
        self._att_active = False
        self._events: list[Event] = []
        self._param_rev = -1
        self.state = self._sense()
        self._apply_params()
        from .flight_tasks import make_tasks   # here: the task modules import this one
        self.tasks = make_tasks(self)          # FlightMode -> task (enter / update / leave / can_enter)
        self.manual = self.tasks[FlightMode.POSITION].sticks

    # ---- state ---------------------------------------------------------------------------------------------------
    @property
    def armed(self) -> bool:
        return self.loop.armed

    def _sense(self) -> VehicleState:
        y = self.loop.y.copy()   # one copy; the arrays of the snapshot are views of it
        qw, qx, qy, qz = y[L.QUAT].tolist()
        roll, pitch, yaw = quat_to_euler(qw, qx, qy, qz)
        return VehicleState(float(self.loop.t), y[L.POS], y[L.VEL], (qw, qx, qy, qz), roll, pitch,
                            yaw, y[L.OMEGA], y[L.ROTOR], self.loop.out[CL.O_F:CL.O_F + 6].copy(),
                            bool(self.loop.stats[4]))

    def drain_events(self) -> list[Event]:
        """Events produced by commands since the last call (update() drains them too)."""
        out, self._events = self._events, []
        return out

    def _emit(self, ev: Event) -> None:
        self._events.append(ev)

    def _say(self, text: str, severity: int = M.MAV_SEVERITY_INFO) -> None:
        self._events.append(StatusText(text, severity))

    @property
    def prearm_ok(self) -> bool:
        """Pre-arm checks: a finite state, controllers loaded (always, or we would not run), home known."""
        return not self.loop.diverged and bool(np.all(np.isfinite(self.loop.y[:13])))

    @property
    def takeoff_altitude(self) -> float:
        """Target of the current or last takeoff, m above home."""
        return float(self.home_ned[2] - self._takeoff_z)

    @property
    def agl(self) -> float:
        """Height above the (flat) ground, m."""
        return -float(self.state.pos_ned[2])

    # ---- loop commands -------------------------------------------------------------------------------------------
    def _command(self, *, pos_xy=None, vel_xy=None, pos_z: float | None = None, vel_z: float | None = None,
                 yaw: float | None = None, yaw_rate: float | None = None) -> None:
        """Write the reference targets per axis group into the command vector (C_* layout).

        An axis group without position or velocity keeps what it had.
        """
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

    def _goto(self, ned, yaw: float | None = None) -> None:
        self.loop.goto(np.asarray(ned, dtype=float), yaw)

    def _hold_here(self) -> None:
        """Hold the braking point (air) or sit at idle (ground), keeping the commanded heading."""
        st = self.state
        if not self.airborne:
            self._ground_idle()
            return
        v = st.vel_ned[:2]
        a = max(float(self.params["MPC_ACC_HOR"]), 0.1)
        stop = st.pos_ned[:2] + v * np.linalg.norm(v) / (2.0 * a)
        cmd = self.loop.cmd
        yaw = float(cmd[CL.C_YAW]) if cmd[CL.C_MODE_YAW] == 0.0 else st.yaw   # keep the heading being steered to
        self._command(pos_xy=stop, pos_z=float(st.pos_ned[2]), yaw=yaw)

    def _ground_idle(self) -> None:
        st = self.state
        self._command(pos_xy=st.pos_ned[:2], pos_z=GROUND_PRESS_M, yaw=st.yaw)

    def _reset_reference(self) -> None:
        """Snap the reference to the measured state (before a takeoff from the ground)."""
        self.loop.cmd[CL.C_RESET_REF] = 1.0

    def _descend(self, xy) -> None:
        """Hold ``xy``, descend at the landing speed profile."""
        fast = float(self.params["MPC_Z_VEL_MAX_DN"])
        slow = min(float(self.params["MPC_LAND_SPEED"]), fast)
        vz = slow if self.agl <= float(self.params["MPC_LAND_ALT2"]) else fast
        self._command(pos_xy=xy, vel_z=vz)

    def _apply_params(self) -> None:
        """Push parameter values into the closed loop when the store changed."""
        p = self.params
        if p.revision == self._param_rev:
            return
        self._param_rev = p.revision
        cmd = self.loop.cmd
        self._speed_h = min(self._speed_h, float(p["MPC_XY_VEL_MAX"]))
        self.loop.set_speed_limit(self._speed_h)
        cmd[CL.C_VMAX_UP] = float(p["MPC_Z_VEL_MAX_UP"])
        cmd[CL.C_VMAX_DN] = float(p["MPC_Z_VEL_MAX_DN"])
        cmd[CL.C_AMAX] = float(p["MPC_ACC_HOR"])
        cmd[CL.C_MAX_TILT] = math.radians(float(p["MPC_TILTMAX_AIR"]))
        cmd[CL.C_YAWRATE_MAX] = math.radians(float(p["MPC_YAWRAUTO_MAX"]))
        cmd[CL.C_FLAT_LIMIT] = float(p["FAH_FLAT_LIM"])
        cmd[CL.C_LATERAL] = float(p["FAH_LATERAL"])
        wind = WindConfig(speed=float(p["SIM_WIND_SPD"]), direction_deg=float(p["SIM_WIND_DIR"]),
                          turbulence=float(p["SIM_WIND_TURB"]), turbulence_time=float(p["SIM_WIND_TC"]))
        if wind != self.loop.wind:
            self.loop.set_wind(wind)
        mask, mul = int(p["SIM_ENGINE_FAIL"]), float(p["SIM_ENGINE_MUL"])
        health = np.array([mul if mask & (1 << i) else 1.0 for i in range(6)])
        if not np.array_equal(health, self.loop.health):
            self.loop.set_rotor_health(health)
            if mask:
                failed = [i + 1 for i in range(6) if mask & (1 << i)]
                self._say(f"SIM: rotors {failed} at {mul:.0%} thrust", M.MAV_SEVERITY_WARNING)
                # five rotors cannot make every wrench (full actuation is lost, yaw goes first): land now
                if mul < 0.5 and self.armed and self.airborne and self.mode != FlightMode.LAND:
                    self.failsafe = True
                    self._say(f"Failsafe: rotor {failed} failure, landing", M.MAV_SEVERITY_CRITICAL)
                    self._set_mode(FlightMode.LAND)

    def _set_speed(self, speed: float) -> None:
        self._speed_h = min(max(float(speed), 0.1), float(self.params["MPC_XY_VEL_MAX"]))
        self.loop.set_speed_limit(self._speed_h)

    # ---- modes ---------------------------------------------------------------------------------------------------
    def _set_mode(self, mode: FlightMode, announce: bool = True) -> None:
        """Enter a mode (no checks: callers check)."""
        prev = self.mode
        if prev == FlightMode.MISSION and mode != FlightMode.MISSION:
            if self.mission_state == M.MISSION_STATE_ACTIVE:
                self.mission_state = M.MISSION_STATE_PAUSED
            self._mission_phase = "idle"
            self._item = None
        if prev == FlightMode.OFFBOARD and mode != FlightMode.OFFBOARD:
            self._release_attitude()
        if prev in self.tasks and mode != prev:
            self.tasks[prev].leave()
        self.mode = mode
        self._phase = ""
        if mode != prev:
            self._emit(ModeChanged(mode))
            if announce:
                self._say(f"Mode: {mode.value}")
        self._enter(mode)

    def _enter(self, mode: FlightMode) -> None:
        if mode in self.tasks:
            self.tasks[mode].enter()
        elif mode == FlightMode.HOLD:
            self._hold_here()
        elif mode == FlightMode.TAKEOFF:
            self._phase = "wait"
            if self.armed:
                self._start_takeoff()
        elif mode == FlightMode.LAND:
            self._land_xy = self.state.pos_ned[:2].copy()
            self._phase = "descend" if self.airborne else "landed"
            if self.airborne:
                self._descend(self._land_xy)
            else:
                self._ground_idle()
                self._landed_at = self._t   # armed on the ground: disarm after COM_DISARM_LAND
        elif mode == FlightMode.RTL:
            self._start_rtl()
        elif mode == FlightMode.MISSION:
            self._mission_enter()
        elif mode == FlightMode.OFFBOARD:
            self._apply_setpoint()

    def set_mode(self, mode: FlightMode) -> Verdict:
        """DO_SET_MODE / SET_MODE: enter ``mode`` if allowed (DENIED with a reason otherwise)."""
        if mode == self.mode:
            return _OK
        if mode == FlightMode.MISSION and len(self.mission) == 0:
            return _denied("Mission: no mission uploaded")
        if mode == FlightMode.RTL and not self.airborne:
            return _denied("Return: not flying")
        if mode == FlightMode.LAND and not self.airborne and not self.armed:
            return _denied("Land: already landed")
        if mode == FlightMode.OFFBOARD and not self._setpoint_fresh():
            return _denied("Offboard: no setpoints streaming")
        if mode in self.tasks:
            refused = self.tasks[mode].can_enter()
            if refused:
                return _denied(refused)
        if mode == FlightMode.TAKEOFF:
            self._set_takeoff_target(float(self.params["MIS_TAKEOFF_ALT"]))
            self._takeoff_yaw = None
        self._set_mode(mode)
        return _OK

    # ---- arming --------------------------------------------------------------------------------------------------
    def arm(self, force: bool = False) -> Verdict:
        """Arm (MAV_CMD_COMPONENT_ARM_DISARM p1 = 1). See the module docstring for the rules."""
        if self.armed:
            return _OK
        if not force:
            if self.mode in (FlightMode.RTL, FlightMode.LAND):
                return _rejected(f"Arming denied: not in {self.mode.value} mode")
            if not self.prearm_ok:
                return _denied("PreArm: vehicle state not valid")
            if self.mode == FlightMode.MISSION and len(self.mission) == 0:
                return _denied("Arming denied: no valid mission")
            if self.mode == FlightMode.OFFBOARD and not self._setpoint_fresh():
                return _denied("Arming denied: no offboard setpoints")
            if self.mode in self.tasks and self.tasks[self.mode].can_enter():
                return _denied(f"Arming denied: {self.tasks[self.mode].can_enter()}")
            if not self.state.on_ground and self.agl > TAKEOFF_DETECT_M:
                return _denied("Arming denied: not on the ground")
        self.loop.arm(True)
        self._arm_wall = self._wall
        self._took_off = False
        self._landed_at = None
        self._emit(ArmedChanged(True))
        self._say("Armed" + (" (forced)" if force else ""))
        self._reset_reference()
        if self.mode == FlightMode.TAKEOFF:
            self._start_takeoff()
        elif self.mode == FlightMode.MISSION:
            self._mission_enter()
        elif self.mode == FlightMode.OFFBOARD:
            self._apply_setpoint()
        elif self.mode in self.tasks:
            self.tasks[self.mode].enter()
        else:
            self._hold_here()
        return _OK

    def disarm(self, force: bool = False, reason: str = "") -> Verdict:
        """Disarm (p1 = 0); in the air only with ``force`` (the motors stop)."""
        if not self.armed:
            return _OK
        if self.airborne and not force:
            return _denied("Disarming denied: not landed")
        self.loop.arm(False)
        self._emit(ArmedChanged(False))
        self._say("Disarmed" + (f": {reason}" if reason else (" (forced)" if force else "")))
        if self.mode in (FlightMode.RTL, FlightMode.LAND, FlightMode.TAKEOFF, FlightMode.MISSION, FlightMode.ORBIT,
                         FlightMode.FOLLOW_TARGET):
            self._set_mode(FlightMode.HOLD)
        return _OK

    # ---- takeoff -------------------------------------------------------------------------------------------------
    def takeoff(self, alt_rel_m: float, yaw: float | None = None) -> Verdict:
        """NAV_TAKEOFF: switch to Takeoff with a target ``alt_rel_m`` above home; accepted while disarmed (the climb
        starts when armed), refused below 0.5 m."""
        if not (math.isfinite(alt_rel_m) and alt_rel_m >= 0.5):
            return _denied(f"Takeoff: altitude {alt_rel_m:.1f} m too low")
        if self.mode in (FlightMode.RTL, FlightMode.LAND) and self.airborne:
            return _rejected(f"Takeoff denied in {self.mode.value}")
        self._set_takeoff_target(alt_rel_m)
        self._takeoff_yaw = yaw
        if self.mode == FlightMode.TAKEOFF:
            self._enter(FlightMode.TAKEOFF)
        else:
            self._set_mode(FlightMode.TAKEOFF)
        return _OK

    def _set_takeoff_target(self, alt_rel_m: float) -> None:
        self._takeoff_z = float(self.home_ned[2] - alt_rel_m)
        if self.airborne and float(self.state.pos_ned[2]) < self._takeoff_z:
            self._takeoff_z = float(self.state.pos_ned[2])   # already higher: complete where we are

    def _start_takeoff(self) -> None:
        st = self.state
        if not self.airborne:
            self._reset_reference()
        yaw = self._takeoff_yaw
        self._command(pos_xy=st.pos_ned[:2], pos_z=self._takeoff_z, yaw=st.yaw if yaw is None else yaw)
        self._phase = "climb"
        self._say(f"Takeoff to {self.home_ned[2] - self._takeoff_z:.1f} m")

    def _update_takeoff(self) -> None:
        if self._phase == "climb" and abs(self.state.pos_ned[2] - self._takeoff_z) < TAKEOFF_DONE_M:
            self._say("Takeoff complete")
            self._set_mode(FlightMode.HOLD, announce=True)
            self._command(pos_z=self._takeoff_z)

    # ---- land ----------------------------------------------------------------------------------------------------
    def land(self, lat: float = math.nan, lon: float = math.nan, yaw: float | None = None) -> Verdict:
        """NAV_LAND: land at the given point (NaN: here)."""
        if not self.airborne and not self.armed:
            return _denied("Land: already landed")
        if self.mode != FlightMode.LAND:
            self._set_mode(FlightMode.LAND)
        if math.isfinite(lat) and math.isfinite(lon) and not (lat == 0.0 and lon == 0.0):
            self._land_xy = self.frame.to_ned(lat, lon, self.home.alt_m)[:2]
        if yaw is not None:
            self._command(yaw=yaw)
        return _OK

    def _update_land(self) -> None:
        if self._phase == "descend":
            if self.airborne:
                self._descend(self._land_xy)
            else:
                self._phase = "landed"
                self._ground_idle()

    # ---- RTL -----------------------------------------------------------------------------------------------------
    def rtl(self) -> Verdict:
        """NAV_RETURN_TO_LAUNCH."""
        return self.set_mode(FlightMode.RTL)

    def _start_rtl(self) -> None:
        st = self.state
        if not self.airborne:
            self._phase = "landed"
            self._ground_idle()
            return
        self._rtl_z = min(float(self.home_ned[2] - float(self.params["RTL_RETURN_ALT"])), float(st.pos_ned[2]))
        self._phase = "climb"
        self._command(pos_xy=st.pos_ned[:2], pos_z=self._rtl_z)
        self._set_speed(float(self.params["MPC_XY_CRUISE"]))
        self._say(f"RTL: climb to {self.home_ned[2] - self._rtl_z:.1f} m, return")

    def _update_rtl(self) -> None:
        st = self.state
        ph = self._phase
        if ph == "climb":
            if st.pos_ned[2] - self._rtl_z < 0.5:
                self._phase = "return"
                self._command(pos_xy=self.home_ned[:2], pos_z=self._rtl_z)
        elif ph == "return":
            if np.linalg.norm(st.pos_ned[:2] - self.home_ned[:2]) < 1.0 and np.linalg.norm(st.vel_ned[:2]) < 0.5:
                delay = float(self.params["RTL_LAND_DELAY"])
                if delay != 0.0:
                    self._phase = "delay"
                    self._delay_until = st.t + (math.inf if delay < 0 else delay)
                else:
                    self._phase = "descend"
                    self._land_xy = self.home_ned[:2].copy()
                    self._say("RTL: landing")
        elif ph == "delay":
            if st.t >= self._delay_until:
                self._phase = "descend"
                self._land_xy = self.home_ned[:2].copy()
                self._say("RTL: landing")
        if self._phase == "descend":
            if self.airborne:
                self._descend(self._land_xy)
            else:
                self._phase = "landed"
                self._ground_idle()

    # ---- mission -------------------------------------------------------------------------------------------------
    def set_mission(self, mission: Mission) -> None:
        """A new plan replaced the stored one (the MAVLink side calls this after an upload, clear or preload)."""
        self.mission = mission
        self.current_seq = 0
        self._jumps = {}
        self._last_seq = None
        self.mission_state = M.MISSION_STATE_NOT_STARTED if len(mission) else M.MISSION_STATE_NO_MISSION
        if self.mode == FlightMode.MISSION:
            self._say("Mission changed: holding", M.MAV_SEVERITY_WARNING)
            self._set_mode(FlightMode.HOLD)

    def set_current(self, seq: int, reset: bool = False) -> Verdict:
        """MISSION_SET_CURRENT / DO_SET_MISSION_CURRENT: make ``seq`` current (−1 with ``reset``: keep the item);
        in Mission mode the vehicle flies to it at once."""
        n = len(self.mission)
        if seq == -1 and reset:
            seq = self.current_seq
        if not (0 <= seq < n):
            return Verdict(M.MAV_RESULT_FAILED, f"Set current: item {seq} not in mission ({n} items)")
        if reset:
            self._jumps = {}
        changed = seq != self.current_seq
        self.current_seq = int(seq)
        if self.mission_state == M.MISSION_STATE_COMPLETE:
            self.mission_state = M.MISSION_STATE_PAUSED
        if self.mode == FlightMode.MISSION and self._mission_phase == "items" and (changed or reset):
            self._begin_items(self.current_seq)
        return _OK

    def start_mission(self, first: int = 0, last: int = 0) -> Verdict:
        """MISSION_START: fly items ``first``…``last`` (``last`` ≤ ``first`` or 0: to the end)."""
        n = len(self.mission)
        if n == 0:
            return _denied("Mission: no mission uploaded")
        if not (0 <= first < n):
            return _denied(f"Mission: first item {first} not in mission ({n} items)")
        self._last_seq = int(last) if last > first and last < n else None
        self._jumps = {}
        self.current_seq = int(first)
        self._emit(CurrentItem(self.current_seq))
        self.mission_state = M.MISSION_STATE_NOT_STARTED
        if self.mode == FlightMode.MISSION:
            self._mission_enter()
        else:
            self._set_mode(FlightMode.MISSION)
        return _OK

    def _mission_enter(self) -> None:
        if len(self.mission) == 0:
            self._set_mode(FlightMode.HOLD)
            return
        if self.mission_state == M.MISSION_STATE_COMPLETE:
            self.current_seq = 0
            self._jumps = {}
            self._emit(CurrentItem(0))
        if not self.armed:
            self._mission_phase = "waiting"
            self.mission_state = (M.MISSION_STATE_PAUSED if self.mission_state == M.MISSION_STATE_PAUSED
                                  else M.MISSION_STATE_NOT_STARTED)
            return
        self.mission_state = M.MISSION_STATE_ACTIVE
        first = self.mission[self.current_seq]
        if not self.airborne and first.command != M.MAV_CMD_NAV_TAKEOFF:
            z = self._first_altitude_z(self.current_seq)
            self._takeoff_z = z
            self._mission_phase = "takeoff"
            self._reset_reference()
            st = self.state
            self._command(pos_xy=st.pos_ned[:2], pos_z=z, yaw=st.yaw)
            self._say(f"Mission: takeoff to {self.home_ned[2] - z:.1f} m")
        else:
            self._begin_items(self.current_seq)

    def _first_altitude_z(self, seq: int) -> float:
        """NED z of the first positional item at or after ``seq`` (at least 1 m up; MIS_TAKEOFF_ALT if none)."""
        for item in self.mission.items[seq:]:
            if item.command in _NAV_POSITIONAL and item.command != M.MAV_CMD_NAV_LAND:
                z = self._item_z(item)
                return min(z, self.home_ned[2] - 1.0)
        return float(self.home_ned[2] - float(self.params["MIS_TAKEOFF_ALT"]))

    def _item_z(self, item: MissionItem) -> float:
        """NED z of an item's altitude (AMSL frames 0/5, else above home)."""
        if item.frame in _AMSL_FRAMES:
            return float(-(item.z - self.frame.origin.alt_m))
        return float(self.home_ned[2] - item.z)

    def _item_xy(self, item: MissionItem) -> np.ndarray | None:
        """NED (north, east) of an item's position, None for "here" (0/0 or unset)."""
        if (item.x == 0 and item.y == 0) or item.x == INT32_MAX or item.y == INT32_MAX:
            return None
        return self.frame.to_ned(item.x * 1e-7, item.y * 1e-7, self.frame.origin.alt_m)[:2]

    def _set_current_internal(self, seq: int) -> None:
        if seq != self.current_seq:
            self.current_seq = seq
            self._emit(CurrentItem(seq))

    def _mission_complete(self, hold: bool = True) -> None:
        self.mission_state = M.MISSION_STATE_COMPLETE
        self._item = None
        self._mission_phase = "idle"
        self._say("Mission finished" + (", holding" if hold else ""))
        if hold:
            self._set_mode(FlightMode.HOLD, announce=True)

    def _reached(self, seq: int) -> None:
        self._emit(ItemReached(seq))

    def _begin_items(self, seq: int) -> None:
        """Execute DO items from ``seq`` until a nav item starts (or the mission ends)."""
        self._mission_phase = "items"
        self.mission_state = M.MISSION_STATE_ACTIVE
        st = self.state
        for _ in range(MAX_DO_ITEMS):
            if seq >= len(self.mission) or (self._last_seq is not None and seq > self._last_seq):
                self._mission_complete()
                return
            self._set_current_internal(seq)
            item = self.mission[seq]
            c = item.command
            if c == M.MAV_CMD_DO_CHANGE_SPEED:
                kind, speed = int(item.param1), float(item.param2)
                if speed == -2.0:
                    speed = float(self.params["MPC_XY_CRUISE"]) if kind in (0, 1) else math.nan
                if speed > 0.0:
                    if kind in (0, 1):
                        self._set_speed(speed)
                    elif kind == 2:
                        self.loop.cmd[CL.C_VMAX_UP] = min(speed, float(self.params["MPC_Z_VEL_MAX_UP"]))
                    elif kind == 3:
                        self.loop.cmd[CL.C_VMAX_DN] = min(speed, float(self.params["MPC_Z_VEL_MAX_DN"]))
                self._reached(seq)
                seq += 1
            elif c == M.MAV_CMD_DO_SET_HOME:
                if item.param1 == 1.0:
                    self.set_home_here()
                else:
                    xy = self._item_xy(item)
                    z = self._item_z(item)
                    if xy is not None:
                        lat, lon, alt = self.frame.to_geo((xy[0], xy[1], z))
                        self.set_home(lat, lon, alt)
                self._reached(seq)
                seq += 1
            elif c == M.MAV_CMD_DO_JUMP:
                target, repeat = int(item.param1), int(item.param2)
                left = self._jumps.get(seq, repeat)
                self._reached(seq)
                if repeat < 0 or left > 0:
                    if repeat >= 0:
                        self._jumps[seq] = left - 1
                    seq = target
                else:
                    seq += 1
            elif c == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
                self._reached(seq)
                self._mission_complete(hold=False)
                self._set_mode(FlightMode.RTL)
                return
            else:
                self._start_nav(seq, item, st)
                return
        self._say("Mission: too many DO items in a row, holding", M.MAV_SEVERITY_WARNING)
        self._mission_complete()

    def _start_nav(self, seq: int, item: MissionItem, st: VehicleState) -> None:
        c = item.command
        p = self.params
        xy = self._item_xy(item)
        here = st.pos_ned[:2].copy()
        yaw = math.radians(item.param4) if math.isfinite(item.param4) else None
        if c == M.MAV_CMD_NAV_DELAY:
            delay = float(item.param1) if item.param1 >= 0 else 0.0
            ref = self.loop.out[CL.O_REF_POS:CL.O_REF_POS + 3]
            self._item = _ItemRun(seq, c, np.array(ref, dtype=float), None, math.inf, math.inf, delay)
            self._command(pos_xy=ref[:2], pos_z=float(ref[2]))
            return
        if c == M.MAV_CMD_NAV_TAKEOFF:
            z = self._item_z(item)
            target = np.array([here[0], here[1], z])
            run = _ItemRun(seq, c, target, yaw, math.inf, TAKEOFF_DONE_M, 0.0)
            if not self.airborne:
                self._reset_reference()
            if st.pos_ned[2] <= z:   # already above: reached
                target[2] = st.pos_ned[2]
        elif c == M.MAV_CMD_NAV_LAND:
            target_xy = here if xy is None else xy
            target = np.array([target_xy[0], target_xy[1], st.pos_ned[2]])
            run = _ItemRun(seq, c, target, yaw, float(p["NAV_ACC_RAD"]), math.inf, 0.0)
            if np.linalg.norm(target_xy - here) < run.radius or not self.airborne:
                run.phase = "descend"
        else:
            radius = float(item.param2) if c == M.MAV_CMD_NAV_WAYPOINT else 0.0
            if not (math.isfinite(radius) and radius > 0.0):
                radius = float(p["NAV_ACC_RAD"])
            if c == M.MAV_CMD_NAV_WAYPOINT:
                hold = float(item.param1) if math.isfinite(item.param1) else 0.0
            elif c == M.MAV_CMD_NAV_LOITER_TIME:
                hold = float(item.param1)
            else:  # LOITER_UNLIM
                hold = math.inf
            target_xy = here if xy is None else xy
            target = np.array([target_xy[0], target_xy[1], self._item_z(item)])
            run = _ItemRun(seq, c, target, yaw, radius, float(p["NAV_MC_ALT_RAD"]), max(hold, 0.0))
        self._item = run
        if run.phase == "descend":
            self._descend(run.target[:2])
        else:
            self._command(pos_xy=run.target[:2], pos_z=float(run.target[2]), yaw=yaw)

    def _update_mission(self) -> None:
        st = self.state
        ph = self._mission_phase
        if ph == "waiting":
            return
        if ph == "takeoff":
            if abs(st.pos_ned[2] - self._takeoff_z) < float(self.params["NAV_MC_ALT_RAD"]):
                self._begin_items(self.current_seq)
            return
        run = self._item
        if ph != "items" or run is None:
            return
        if run.phase == "travel":
            dh = math.hypot(float(st.pos_ned[0] - run.target[0]), float(st.pos_ned[1] - run.target[1]))
            dz = abs(float(st.pos_ned[2] - run.target[2]))
            yaw_ok = run.yaw is None or abs(_wrap(st.yaw - run.yaw)) < YAW_ACCEPT_RAD
            if run.command == M.MAV_CMD_NAV_DELAY:
                dh, dz = 0.0, 0.0
            if dh <= run.radius and dz <= run.alt_radius and yaw_ok:
                if run.command == M.MAV_CMD_NAV_LAND:
                    run.phase = "descend"
                else:
                    run.phase = "hold"
                    run.t_arrived = st.t
                    if run.command == M.MAV_CMD_NAV_LOITER_UNLIM:
                        self._reached(run.seq)
        if run.phase == "hold":
            if st.t - run.t_arrived >= run.hold_s:
                run.phase = "done"
                self._reached(run.seq)
                self._item = None
                self._begin_items(run.seq + 1)
            return
        if run.phase == "descend":
            if self.airborne:
                self._descend(run.target[:2])
            else:
                run.phase = "done"
                self._ground_idle()
                self._reached(run.seq)
                self._mission_complete(hold=False)

    # ---- guided --------------------------------------------------------------------------------------------------
    def reposition(self, lat: float, lon: float, alt_z: float | None, yaw: float | None,
                   speed: float = -1.0) -> Verdict:
        """DO_REPOSITION: hold at a point (NaN lat/lon: here; ``alt_z`` NED z or None: current height)."""
        if not (self.armed and self.airborne):
            return _rejected("Reposition: not flying")
        if math.isfinite(lat) and math.isfinite(lon):
            xy = self.frame.to_ned(lat, lon, self.home.alt_m)[:2]
        else:
            xy = None
        if self.mode != FlightMode.HOLD:
            self._set_mode(FlightMode.HOLD)
        if speed > 0.0:
            self._set_speed(speed)
        if xy is None and alt_z is None and yaw is None:
            self._hold_here()
            return _OK
        tgt_xy = xy if xy is not None else self.loop.cmd[CL.C_POS:CL.C_POS + 2].copy()
        tgt_z = alt_z if alt_z is not None else float(self.loop.cmd[CL.C_POS + 2])
        self._command(pos_xy=tgt_xy, pos_z=min(tgt_z, 0.0), yaw=yaw)
        return _OK

    def change_speed(self, kind: int, speed: float) -> Verdict:
        """DO_CHANGE_SPEED (command): 0/1 horizontal, 2 climb, 3 descent; −1 unchanged, −2 default."""
        if speed == -1.0:
            return _OK
        if speed == -2.0:
            if kind in (0, 1):
                self._set_speed(float(self.params["MPC_XY_CRUISE"]))
            return _OK
        if not (math.isfinite(speed) and speed > 0.0):
            return _denied(f"Change speed: {speed} m/s invalid")
        if kind in (0, 1):
            self._set_speed(speed)
        elif kind == 2:
            self.loop.cmd[CL.C_VMAX_UP] = min(speed, float(self.params["MPC_Z_VEL_MAX_UP"]))
        elif kind == 3:
            self.loop.cmd[CL.C_VMAX_DN] = min(speed, float(self.params["MPC_Z_VEL_MAX_DN"]))
        else:
            return _denied(f"Change speed: type {kind} unknown")
        return _OK

    def set_home(self, lat: float, lon: float, alt: float) -> Verdict:
        """DO_SET_HOME with a position (AMSL)."""
        try:
            home = GeoPoint(lat, lon, alt)
        except ValueError as err:
            return _denied(f"Set home: {err}")
        self.home = home
        self.home_ned = self.frame.to_ned(lat, lon, alt)
        self._emit(HomeChanged())
        self._say(f"Home set to {lat:.7f}, {lon:.7f}, {alt:.1f} m")
        return _OK

    def set_home_here(self) -> Verdict:
        """DO_SET_HOME p1 = 1: home at the current position."""
        lat, lon, alt = self.frame.to_geo(self.state.pos_ned)
        return self.set_home(lat, lon, alt)

    # ---- offboard ------------------------------------------------------------------------------------------------
    def _setpoint_fresh(self) -> bool:
        return self._wall - max(self._sp_wall, self._att_wall) <= SETPOINT_FRESH_S

    def position_target(self, wall: float, frame: int, type_mask: int, pos, vel, yaw: float,
                        yaw_rate: float) -> bool:
        """SET_POSITION_TARGET_LOCAL_NED (pos in m) or, already converted to local NED, _GLOBAL_INT.

        Returns False if the frame is not supported (the setpoint is dropped).
        """
        st = self.state
        ignore = int(type_mask)
        px, py, pz = (not ignore & 1, not ignore & 2, not ignore & 4)
        vx, vy, vz = (not ignore & 8, not ignore & 16, not ignore & 32)
        pos = np.asarray(pos, dtype=float)
        vel = np.asarray(vel, dtype=float)
        cy, sy = math.cos(st.yaw), math.sin(st.yaw)
        if frame in (M.MAV_FRAME_LOCAL_NED, 5, 6, 11):    # local NED, or global converted by the caller
            p_abs = pos.copy()
            v_ned = vel.copy()
        elif frame == M.MAV_FRAME_LOCAL_OFFSET_NED:
            p_abs = st.pos_ned + pos
            v_ned = vel.copy()
        elif frame == M.MAV_FRAME_BODY_NED:
            p_abs = pos.copy()
            v_ned = np.array([cy * vel[0] - sy * vel[1], sy * vel[0] + cy * vel[1], vel[2]])
        elif frame in (M.MAV_FRAME_BODY_OFFSET_NED, 12):   # 12: MAV_FRAME_BODY_FRD
            p_abs = st.pos_ned + np.array([cy * pos[0] - sy * pos[1], sy * pos[0] + cy * pos[1], pos[2]])
            v_ned = np.array([cy * vel[0] - sy * vel[1], sy * vel[0] + cy * vel[1], vel[2]])
        else:
            return False
        if not (np.all(np.isfinite(p_abs[[i for i, f in enumerate((px, py, pz)) if f]]))
                and np.all(np.isfinite(v_ned[[i for i, f in enumerate((vx, vy, vz)) if f]]))):
            return False
        sp = _Setpoint(
            pos_xy=p_abs[:2] if (px and py) else None,
            pos_z=float(p_abs[2]) if pz else None,
            vel_xy=v_ned[:2] if (vx and vy) else None,
            vel_z=float(v_ned[2]) if vz else None,
            yaw=float(yaw) if not ignore & 1024 and math.isfinite(yaw) else None,
            yaw_rate=float(yaw_rate) if not ignore & 2048 and math.isfinite(yaw_rate) else None)
        if sp.pos_xy is None and sp.vel_xy is None:
            sp.vel_xy = np.zeros(2)
        if sp.pos_z is None and sp.vel_z is None:
            sp.vel_z = 0.0
        self._sp = sp
        self._sp_wall = wall
        if self.mode == FlightMode.OFFBOARD and self.armed:
            self._apply_setpoint()
        return True

    def attitude_target(self, wall: float, type_mask: int, q, body_yaw_rate: float, thrust: float = math.nan,
                        body_rates=(math.nan, math.nan), thrust_body=None) -> bool:
        """SET_ATTITUDE_TARGET (:mod:`fahex_sitl.sitl.attitude_offboard`): attitude or body rates, and collective
        or 3D body thrust; without thrust, roll/pitch are held independently of the position targets. Returns False
        when the target is invalid (dropped)."""
        tilt = math.radians(float(self.params["MPC_TILTMAX_AIR"]))
        tgt = AO.parse(type_mask, q, body_rates, body_yaw_rate, thrust, thrust_body, tilt, self._att)
        if tgt is None:
            return False
        if tgt is AO.NOTHING:
            return True
        self._att = tgt
        self._att_wall = wall
        if self.mode == FlightMode.OFFBOARD and self.armed:
            self._apply_attitude()
        return True

    def _apply_setpoint(self) -> None:
        sp = self._sp
        if sp is not None and self._wall - self._sp_wall <= float(self.params["COM_OF_LOSS_T"]):
            self._command(pos_xy=sp.pos_xy, vel_xy=sp.vel_xy, pos_z=sp.pos_z, vel_z=sp.vel_z, yaw=sp.yaw,
                          yaw_rate=sp.yaw_rate)
        else:
            self._hold_here()
        if self._att is not None and self._wall - self._att_wall <= float(self.params["COM_OF_LOSS_T"]):
            self._apply_attitude()

    def _apply_attitude(self) -> None:
        AO.apply(self, self._att)
        self._att_active = True

    def _release_attitude(self) -> None:
        if self._att_active:
            AO.release(self.loop)
            self._att_active = False

    def _update_offboard(self, dt: float = 0.0) -> None:
        loss = float(self.params["COM_OF_LOSS_T"])
        if self._att_active and self._att is not None and self._att.rates:
            AO.integrate_rates(self._att, dt, math.radians(float(self.params["MPC_TILTMAX_AIR"])))
            self._apply_attitude()
        if self._att_active and self._wall - self._att_wall > loss:
            self._release_attitude()
        if self._wall - max(self._sp_wall, self._att_wall) > loss:
            self._say("Offboard setpoints lost: Hold", M.MAV_SEVERITY_WARNING)
            self._set_mode(FlightMode.HOLD, announce=True)

    # ---- failsafes -----------------------------------------------------------------------------------------------
    def gcs_heartbeat(self, wall: float) -> None:
        """A HEARTBEAT from a ground station (MAV_TYPE_GCS) arrived."""
        self._gcs_seen = wall
        if self._gcs_lost:
            self._gcs_lost = False
            self.failsafe = False
            self._say("GCS connection regained")

    def _update_link_loss(self) -> None:
        act = int(self.params["NAV_DLL_ACT"])
        if act == 0 or self._gcs_seen is None or self._gcs_lost:
            return
        if self._wall - self._gcs_seen <= float(self.params["COM_DL_LOSS_T"]):
            return
        if not (self.armed and self.airborne):
            return
        self._gcs_lost = True
        self.failsafe = True
        target = {1: FlightMode.HOLD, 2: FlightMode.RTL, 3: FlightMode.LAND}.get(act, FlightMode.HOLD)
        self._say(f"Failsafe: GCS connection lost, {target.value}", M.MAV_SEVERITY_CRITICAL)
        if self.mode != target:
            self._set_mode(target)

    def sensor_failure(self, group: str, mode: str, gps: bool = False) -> None:
        """Corrupt (``mode`` ``"stuck"`` / ``"garbage"``) or restore (``"ok"``) a measurement group of the cascade
        (:meth:`ClosedLoop.set_sensor_fault`). A lost GPS is announced and, in the air, lands the vehicle: there is
        no position to hold (PX4 falls back to a descent too)."""
        self.loop.set_sensor_fault(group, "stuck_xy" if gps and mode == "stuck" else mode)
        if gps:
            self.gps_failed = mode != "ok"
        if mode == "ok":
            self._say(f"Sensor {group}{' (GPS)' if gps else ''} restored")
            return
        self._say(f"Sensor failure: {group}{' (GPS)' if gps else ''} {mode}", M.MAV_SEVERITY_CRITICAL)
        if gps and self.armed and self.airborne and self.mode != FlightMode.LAND:
            self.failsafe = True
            self._say("Failsafe: no position, landing", M.MAV_SEVERITY_CRITICAL)
            self._set_mode(FlightMode.LAND)

    def set_fence(self, plan) -> list[str]:
        """A FENCE plan was accepted (or cleared); returns the problems found building it (skipped items)."""
        self.fence = Geofence.from_plan(plan, self.frame)
        self._fence_acted = False
        for problem in self.fence.problems:
            self._say(f"Geofence: {problem}", M.MAV_SEVERITY_WARNING)
        return self.fence.problems

    def _update_geofence(self) -> None:
        p = self.params
        self.fence_breach = reason = self.fence.breached_ned(
            self.state.pos_ned, self.home_ned, max_hor_m=float(p["GF_MAX_HOR_DIST"]),
            max_ver_m=float(p["GF_MAX_VER_DIST"]))
        if reason is None:
            self._fence_acted = False
            return
        if self._fence_acted or not (self.armed and self.airborne):
            return
        self._fence_acted = True
        act = int(p["GF_ACTION"])
        if act == 0:
            return
        if act == 4:
            self._say(f"Geofence breach: {reason}, Terminate", M.MAV_SEVERITY_EMERGENCY)
            self.failsafe = True
            self.disarm(force=True, reason="flight termination (geofence)")
            return
        target = {2: FlightMode.HOLD, 3: FlightMode.RTL, 5: FlightMode.LAND}.get(act)
        what = f", {target.value}" if target is not None else ""
        self._say(f"Geofence breach: {reason}{what}", M.MAV_SEVERITY_CRITICAL)
        if target is not None:
            self.failsafe = True
            if self.mode != target or target == FlightMode.HOLD:
                self._set_mode(target)   # Hold again: brake at the current braking point

    def _battery_failsafe(self) -> None:
        """PX4-style battery failsafe: a warning at BAT_LOW_THR; at BAT_CRIT_THR the action of COM_LOW_BAT_ACT
        (1 Return, 2 Land, 3 Return then Land at BAT_EMERGEN_THR); each level announced once."""
        p = self.params
        cap = float(p["SIM_BATT_CAP_AH"]) * 1000.0
        if cap != self.battery.capacity_mah:
            self.battery.capacity_mah = cap
        soc = self.battery.remaining
        level = 0
        for lvl, name in ((1, "BAT_LOW_THR"), (2, "BAT_CRIT_THR"), (3, "BAT_EMERGEN_THR")):
            if soc <= float(p[name]):
                level = lvl
        if level <= self._battery_level:
            if soc > float(p["BAT_LOW_THR"]):
                self._battery_level = 0  # recharged (reset or a new pack)
            return
        self._battery_level = level
        label = {1: "low", 2: "critical", 3: "emergency"}[level]
        act = int(p["COM_LOW_BAT_ACT"])
        target = None
        if self.armed and self.airborne and level >= 2:
            if act == 1 or (act == 3 and level == 2):
                target = FlightMode.RTL
            elif act == 2 or (act == 3 and level == 3):
                target = FlightMode.LAND
        what = f", {target.value}" if target is not None else ""
        self._say(f"Battery {label}: {soc:.0%} remaining{what}",
                  M.MAV_SEVERITY_WARNING if level == 1 else M.MAV_SEVERITY_CRITICAL)
        if target is not None and self.mode != target:
            self.failsafe = True
            self._set_mode(target)

    # ---- update --------------------------------------------------------------------------------------------------
    def update(self, t_sim: float, wall: float) -> list[Event]:
        """Advance the state machines after the loop advanced to ``t_sim``; ``wall`` is the current wall time.

        Returns
        -------
        The events since the last call (including those of commands handled in between).
        """
        dt = max(0.0, t_sim - self._t)
        self._t = t_sim
        self._wall = wall
        self._apply_params()
        self.state = st = self._sense()
        self.battery.update(dt, st.rotor_thrust.tolist() if self.armed else ())
        self._battery_failsafe()
        self._update_landed(st)
        mode = self.mode
        if mode == FlightMode.TAKEOFF:
            self._update_takeoff()
        elif mode == FlightMode.LAND:
            self._update_land()
        elif mode == FlightMode.RTL:
            self._update_rtl()
        elif mode == FlightMode.MISSION:
            self._update_mission()
        elif mode == FlightMode.OFFBOARD:
            self._update_offboard(dt)
        elif mode in self.tasks:
            self.tasks[mode].update(dt)
        self.manual.update_loss()
        self._update_link_loss()
        self._update_geofence()
        self._update_disarm()
        self._update_landed_state()
        return self.drain_events()

    def _update_landed(self, st: VehicleState) -> None:
        agl = -float(st.pos_ned[2])
        if not self.airborne:
            if self.armed and agl > TAKEOFF_DETECT_M and not st.on_ground:
                self.airborne = True
                self._took_off = True
                self._ground_since = None
                self._landed_at = None
            return
        still = agl < 0.05 and abs(float(st.vel_ned[2])) < 0.1
        if st.on_ground or still:
            if self._ground_since is None:
                self._ground_since = st.t
            elif st.t - self._ground_since >= LAND_DETECT_S:
                self.airborne = False
                self._landed_at = st.t
                self._say("Landing detected")
        else:
            self._ground_since = None

    def _update_landed_state(self) -> None:
        if not self.airborne:
            s = M.MAV_LANDED_STATE_ON_GROUND
        elif (self.mode == FlightMode.TAKEOFF and self._phase == "climb") or (
                self.mode == FlightMode.MISSION and (self._mission_phase == "takeoff" or (
                    self._item is not None and self._item.command == M.MAV_CMD_NAV_TAKEOFF
                    and self._item.phase == "travel"))):
            s = M.MAV_LANDED_STATE_TAKEOFF
        elif (self.mode in (FlightMode.LAND, FlightMode.RTL) and self._phase == "descend") or (
                self.mode == FlightMode.MISSION and self._item is not None and self._item.phase == "descend"):
            s = M.MAV_LANDED_STATE_LANDING
        else:
            s = M.MAV_LANDED_STATE_IN_AIR
        if s != self.landed_state:
            self.landed_state = s
            self._emit(LandedChanged(s))

    def _update_disarm(self) -> None:
        if not self.armed:
            return
        p = self.params
        t_land = float(p["COM_DISARM_LAND"])
        if (not self.airborne and self._landed_at is not None and t_land >= 0.0
                and self._t - self._landed_at >= t_land):
            self._landed_at = None
            self.disarm(reason="landed")
            return
        t_pre = float(p["COM_DISARM_PRFLT"])
        if not self._took_off and t_pre > 0.0 and self._wall - self._arm_wall >= t_pre:
            self.disarm(reason="no takeoff")


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi
