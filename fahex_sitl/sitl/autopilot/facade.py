""":class:`Autopilot`: the vehicle's behaviour, composed of one object per role (docs/mavlink.md for the modes).

It drives a closed loop through :class:`~.setpoints.Setpoints` only, owns no socket and reads no clock:
:meth:`Autopilot.update` is fed the simulated time (vehicle behaviour: hold times, delays, auto-disarm after landing)
and the wall time (protocol-side timers: offboard setpoint loss, GCS link loss, auto-disarm before takeoff, which
waits for a human). Commands are method calls returning a :class:`~.events.Verdict`; what happened is returned as
:data:`~.events.Event` values that the MAVLink side turns into messages. Nothing here knows MAVLink framing.

Roles: :mod:`.commander` (modes, arming), :mod:`.setpoints` (the command vector), :mod:`.land_detector`,
:mod:`.nav_tasks` (Hold, Takeoff, Land, Return), :mod:`.mission` (the executor), :mod:`.offboard`, :mod:`.failsafe`,
:mod:`.guided` (reposition, speed, home) and the stick / orbit / follow modes (:mod:`.flight_tasks`).
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink

from ...control import layout as CL
from ...mavlink.param_server import ParamStore
from ...mavlink.px4_modes import FlightMode
from ...mission.items import Mission
from ...model import layout as L
from ...model.battery import Battery
from ...model.rotation import quat_to_euler
from ...mission.store import MissionStore
from ...sim.layout import ST_ON_GROUND
from . import failsafe as FS, guided
from .commander import Commander
from .envelope import altitude_refusal, outside
from .events import OK, AutopilotStatus, EventLog, Verdict, VehicleState, denied, rejected
from .flight_tasks import make_tasks
from .geo import LocalFrame
from .land_detector import LandDetector
from .mission import MissionExecutor
from .nav_tasks import HoldTask, LandTask, RtlTask, TakeoffTask
from .offboard import AttitudeTarget, OffboardTask, PositionSetpoint
from .setpoints import Setpoints
from .sim_params import sync_world

__all__ = ["Autopilot"]

M = mavlink


class Autopilot:
    """Modes, arming, landed detection, mission execution, RTL, offboard and failsafes, one role each.

    Parameters
    ----------
    loop : the closed loop to drive (must be at rest on the ground at the start).
    params : parameter store (:func:`fahex_sitl.sitl.vehicle.params.build_param_store`); read at every update.
    frame : local tangent plane at the start position (the NED origin).
    missions : the mission store the vehicle's plans are uploaded into (the mission server writes it); None: a
        store of the autopilot's own, whose plan :meth:`set_mission` installs.
    """

    def __init__(self, loop, params: ParamStore, frame: LocalFrame, missions: MissionStore | None = None):
        self.loop = loop
        self.params = params
        self.frame = frame
        self._own_store = missions is None
        self.missions = MissionStore() if missions is None else missions
        self.events = EventLog()
        self.setpoints = Setpoints(loop, params)
        self.detector = LandDetector(self.events)
        self.commander = Commander(self)
        self.home_ref = guided.Home(frame, self.events)
        self.battery = Battery()
        self.gps_failed = False
        self.link_monitor = FS.LinkLossMonitor()
        self.fence_monitor = FS.GeofenceMonitor(frame)
        self.battery_monitor = FS.BatteryMonitor()
        self.t = 0.0          # simulated time of the last update
        self.wall = 0.0       # wall time of the last update
        self._param_rev = -1
        self.state = self._sense()
        self.nav_takeoff = TakeoffTask(self)
        self.executor = MissionExecutor(self)
        self.offboard = OffboardTask(self)
        self.tasks = {FlightMode.HOLD: HoldTask(self), FlightMode.TAKEOFF: self.nav_takeoff,
                      FlightMode.LAND: LandTask(self), FlightMode.RTL: RtlTask(self),
                      FlightMode.MISSION: self.executor, FlightMode.OFFBOARD: self.offboard, **make_tasks(self)}
        self.manual = self.tasks[FlightMode.POSITION].sticks
        self._apply_params()

    # ---- state ---------------------------------------------------------------------------------------------------
    @property
    def mode(self) -> FlightMode:
        """The flight mode (assigning it sets it without entering it, as a test fixture does)."""
        return self.commander.mode

    @mode.setter
    def mode(self, mode: FlightMode) -> None:
        self.commander.mode = mode

    armed = property(lambda self: self.loop.armed, doc="Motors armed.")
    airborne = property(lambda self: self.detector.airborne, doc="The landed detector's verdict.")
    landed_state = property(lambda self: self.detector.landed_state, doc="MAV_LANDED_STATE.")
    home = property(lambda self: self.home_ref.point, doc="Home (GeoPoint, AMSL).")
    home_ned = property(lambda self: self.home_ref.ned, doc="Home in the local NED frame (m).")
    mission = property(lambda self: self.executor.mission, doc="The flight plan being executed.")
    current_seq = property(lambda self: self.executor.current_seq, doc="The mission's current item.")
    mission_state = property(lambda self: self.executor.mission_state, doc="MISSION_STATE.")
    fence = property(lambda self: self.fence_monitor.fence, doc="The geofence in force.")
    fence_breach = property(lambda self: self.fence_monitor.breach, doc="Why the fence is breached, or None.")
    prearm_ok = property(lambda self: self.commander.prearm_ok, doc=Commander.prearm_ok.__doc__)

    @property
    def failsafe(self) -> bool:
        """A failsafe acted (cleared when the operator's link is back)."""
        return self.commander.failsafe

    @failsafe.setter
    def failsafe(self, value: bool) -> None:
        self.commander.failsafe = bool(value)

    def status(self) -> AutopilotStatus:
        """What the autopilot reports of itself now (mode, arming, failsafe, landed state, checks, home)."""
        cmd, home = self.commander, self.home_ref
        return AutopilotStatus(cmd.mode, self.loop.armed, cmd.failsafe, self.detector.landed_state, cmd.prearm_ok,
                               self.gps_failed, self.fence_monitor.breach is None, home.point, home.ned)

    @property
    def takeoff_altitude(self) -> float:
        """Target of the current or last takeoff, m above home."""
        return float(self.home_ned[2] - self.nav_takeoff.z)

    @property
    def agl(self) -> float:
        """Height above the (flat) ground, m."""
        return -float(self.state.pos_ned[2])

    def _sense(self) -> VehicleState:
        y = self.loop.y.copy()   # one copy; the arrays of the snapshot are views of it
        qw, qx, qy, qz = y[L.QUAT].tolist()
        roll, pitch, yaw = quat_to_euler(qw, qx, qy, qz)
        return VehicleState(float(self.loop.t), y[L.POS], y[L.VEL], (qw, qx, qy, qz), roll, pitch,
                            yaw, y[L.OMEGA], y[L.ROTOR], self.loop.out[CL.O_F:CL.O_F + 6].copy(),
                            bool(self.loop.stats[ST_ON_GROUND]))

    def drain_events(self) -> list:
        """Events produced by commands since the last call (update() drains them too)."""
        return self.events.drain()

    # ---- commands ------------------------------------------------------------------------------------------------
    def set_mode(self, mode: FlightMode) -> Verdict:
        """DO_SET_MODE / SET_MODE: enter ``mode`` if allowed (DENIED with a reason otherwise)."""
        return self.commander.set_mode(mode)

    def arm(self, force: bool = False) -> Verdict:
        """Arm (MAV_CMD_COMPONENT_ARM_DISARM p1 = 1), :mod:`.commander`."""
        return self.commander.arm(force)

    def disarm(self, force: bool = False, reason: str = "") -> Verdict:
        """Disarm (p1 = 0); in the air only with ``force`` (the motors stop)."""
        return self.commander.disarm(force, reason)

    def takeoff(self, alt_rel_m: float, yaw: float | None = None) -> Verdict:
        """NAV_TAKEOFF: switch to Takeoff with a target ``alt_rel_m`` above home; accepted while disarmed (the climb
        starts when armed), refused below 0.5 m and outside the altitude envelope (:mod:`.envelope`)."""
        if not (math.isfinite(alt_rel_m) and alt_rel_m >= 0.5):
            return denied(f"Takeoff: altitude {alt_rel_m:.1f} m too low")
        refusal = altitude_refusal("Takeoff", self.home.alt_m + alt_rel_m, self.frame.origin.alt_m)
        if refusal is not None:
            return denied(refusal)
        if self.mode in (FlightMode.RTL, FlightMode.LAND) and self.airborne:
            return rejected(f"Takeoff denied in {self.mode.value}")
        self.nav_takeoff.set_target(alt_rel_m)
        self.nav_takeoff.yaw = yaw
        self.commander.switch(FlightMode.TAKEOFF)
        return OK

    def land(self, lat: float = math.nan, lon: float = math.nan, yaw: float | None = None) -> Verdict:
        """NAV_LAND: land at the given point (NaN: here)."""
        if not self.airborne and not self.armed:
            return denied("Land: already landed")
        if self.mode != FlightMode.LAND:
            self.commander.switch(FlightMode.LAND)
        if math.isfinite(lat) and math.isfinite(lon) and not (lat == 0.0 and lon == 0.0):
            self.tasks[FlightMode.LAND].xy = self.frame.to_ned(lat, lon, self.home.alt_m)[:2]
        if yaw is not None:
            self.setpoints.command(yaw=yaw)
        return OK

    def rtl(self) -> Verdict:
        """NAV_RETURN_TO_LAUNCH."""
        return self.set_mode(FlightMode.RTL)

    def set_mission(self, mission: Mission) -> None:
        """A new flight plan: installed in the autopilot's own store, or, with a shared store, the one just
        installed there (the MAVLink side calls this after an upload, clear or preload; any other plan is a
        ValueError: plans are installed in the store)."""
        if mission is not self.missions.mission:
            if not self._own_store:
                raise ValueError("the plan belongs to the mission store: install it there (MissionServer.set_plan)")
            self.missions.replace(mission)
        self.executor.plan_changed()

    def set_current(self, seq: int, reset: bool = False) -> Verdict:
        """MISSION_SET_CURRENT / DO_SET_MISSION_CURRENT (:meth:`.mission.MissionExecutor.set_current`)."""
        return self.executor.set_current(seq, reset)

    def start_mission(self, first: int = 0, last: int = 0) -> Verdict:
        """MISSION_START: fly items ``first``…``last`` (``last`` ≤ ``first`` or 0: to the end)."""
        return self.executor.start(first, last)

    def reposition(self, lat: float, lon: float, alt_z: float | None, yaw: float | None,
                   speed: float = -1.0) -> Verdict:
        """DO_REPOSITION (:func:`.guided.reposition`)."""
        return guided.reposition(self, lat, lon, alt_z, yaw, speed)

    def change_speed(self, kind: int, speed: float) -> Verdict:
        """DO_CHANGE_SPEED, command and mission item (:func:`.guided.change_speed`)."""
        return guided.change_speed(self, kind, speed)

    def set_home(self, lat: float, lon: float, alt: float) -> Verdict:
        """DO_SET_HOME with a position (AMSL)."""
        return self.home_ref.set(lat, lon, alt)

    def set_home_here(self) -> Verdict:
        """DO_SET_HOME p1 = 1: home at the current position."""
        return self.home_ref.set_here(self.state.pos_ned)

    # ---- offboard ------------------------------------------------------------------------------------------------
    def offboard_setpoint(self, wall: float, sp: PositionSetpoint) -> bool:
        """A typed offboard position/velocity setpoint (:mod:`.offboard`; decoded from SET_POSITION_TARGET_* by
        :mod:`fahex_sitl.sitl.vehicle.offboard_messages`). Returns False, and the setpoint is dropped, for a position
        below the ground or above the ceiling (:mod:`.envelope`)."""
        if sp.pos_z is not None and outside(sp.pos_z):
            return False
        self.offboard.position(wall, sp)
        return True

    def offboard_attitude(self, wall: float, tgt: AttitudeTarget) -> None:
        """A typed attitude target (:mod:`fahex_sitl.sitl.vehicle.offboard_messages` reads SET_ATTITUDE_TARGET)."""
        self.offboard.attitude(wall, tgt)

    # ---- failsafe inputs -----------------------------------------------------------------------------------------
    def gcs_heartbeat(self, wall: float) -> None:
        """A HEARTBEAT from a ground station (MAV_TYPE_GCS) arrived."""
        if self.link_monitor.heartbeat(wall):
            self.commander.failsafe = False
            self.events.say("GCS connection regained")

    def sensor_failure(self, group: str, mode: str, gps: bool = False) -> None:
        """Corrupt (``mode`` ``"stuck"`` / ``"garbage"``) or restore (``"ok"``) a measurement group of the cascade
        (:meth:`ClosedLoop.set_sensor_fault`). A lost GPS is announced and, in the air, lands the vehicle
        (:func:`.failsafe.gps_loss`)."""
        self.loop.set_sensor_fault(group, "stuck_xy" if gps and mode == "stuck" else mode)
        if gps:
            self.gps_failed = mode != "ok"
        what = f"{group}{' (GPS)' if gps else ''}"
        if mode == "ok":
            self.events.say(f"Sensor {what} restored")
            return
        self.events.say(f"Sensor failure: {what} {mode}", M.MAV_SEVERITY_CRITICAL)
        if gps:
            self.commander.apply(FS.gps_loss(self._flying, self.mode))

    def set_fence(self, plan) -> list[str]:
        """A FENCE plan was accepted (or cleared); returns the problems found building it (skipped items)."""
        problems = self.fence_monitor.set_plan(plan)
        for problem in problems:
            self.events.say(f"Geofence: {problem}", M.MAV_SEVERITY_WARNING)
        return problems

    @property
    def _flying(self) -> bool:
        return self.armed and self.airborne

    # ---- update --------------------------------------------------------------------------------------------------
    def _apply_params(self) -> None:
        """Push parameter values into the closed loop when the store changed."""
        if self.params.revision == self._param_rev:
            return
        self._param_rev = self.params.revision
        self.setpoints.apply_limits()
        rotors = sync_world(self.loop, self.params)
        if rotors is not None and rotors[0]:
            mask, mul = rotors
            failed = [i + 1 for i in range(6) if mask & (1 << i)]
            self.events.say(f"SIM: rotors {failed} at {mul:.0%} thrust", M.MAV_SEVERITY_WARNING)
            self.commander.apply(FS.rotor_failure(failed, mul, self._flying, self.mode))

    def update(self, t_sim: float, wall: float) -> list:
        """Advance the state machines after the loop advanced to ``t_sim``; ``wall`` is the current wall time.

        Returns
        -------
        The events since the last call (including those of commands handled in between).
        """
        dt = max(0.0, t_sim - self.t)
        self.t = t_sim
        self.wall = wall
        self._apply_params()
        self.state = st = self._sense()
        self.battery.update(dt, st.rotor_thrust.tolist() if self.armed else ())
        self.commander.apply(self.battery_monitor.check(self.params, self.battery, self._flying, self.mode))
        self.detector.update(st, self.armed)
        self.tasks[self.mode].update(dt)
        self.commander.apply(self.manual.check_loss())
        self.commander.apply(self.link_monitor.check(self.params, wall, self._flying))
        self.commander.apply(self.fence_monitor.check(self.params, st.pos_ned, self.home_ned, self._flying))
        self.commander.auto_disarm()
        task = self.tasks[self.mode]
        self.detector.update_state(task.taking_off, task.landing)
        return self.drain_events()
