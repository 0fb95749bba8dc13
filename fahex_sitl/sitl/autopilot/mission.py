"""The mission executor (AUTO.MISSION, PX4 semantics; seq 0 is a real item).

It flies the flight plan of the autopilot's mission store (:class:`~fahex_sitl.mission.store.MissionStore`, which
the mission protocol server writes the plans into) and keeps the mission's progress there: ``current_seq`` and the
mission state. It keeps no copy of either.

NAV_TAKEOFF (vertical climb; reached at altitude), NAV_WAYPOINT (acceptance radius param2, 0 → NAV_ACC_RAD; altitude
acceptance NAV_MC_ALT_RAD; heading param4, NaN keeps the heading, else the item waits until within 10°; hold param1
s), NAV_LOITER_TIME (param1 s), NAV_LOITER_UNLIM (reached on arrival, then forever), NAV_LAND (fly over the point,
descend; reached on touchdown, the mission is then complete), NAV_RETURN_TO_LAUNCH (reached when executed; switches to
Return as PX4 does), NAV_DELAY (param1 s in place), DO_CHANGE_SPEED (the DO_CHANGE_SPEED command's rules), DO_JUMP
(param1 target, param2 repeats, −1 forever; counters reset when the mission restarts) and DO_SET_HOME (param1 1:
here, else the item's position). ``MISSION_ITEM_REACHED`` is emitted once each time an item completes (after its
hold time), DO items when executed. Started on the ground, the mission first climbs to the altitude of its first
positional item. The end of the plan without Return or Land ⇒ Hold, ``mission_state`` COMPLETE. Leaving Mission mode
pauses; entering it again resumes the current item; a COMPLETE mission restarts from item 0. A new plan uploaded
while flying it ⇒ Hold (its items are not mixed with the old ones).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from ...control import layout as CL
from ...control.cascade import wrap_pi
from ...mavlink.px4_modes import FlightMode
from ...mission.items import INT32_MAX, Mission, MissionItem
from .events import OK, CurrentItem, ItemReached, Verdict, VehicleState, denied
from .nav_tasks import TAKEOFF_DONE_M, descend_or_landed
from .task import FlightTask

__all__ = ["MissionExecutor", "MAX_DO_ITEMS", "YAW_ACCEPT_RAD"]

M = mavlink
YAW_ACCEPT_RAD = math.radians(10.0)
MAX_DO_ITEMS = 256        # DO items executed in one update (a DO_JUMP loop without nav items ends here)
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


class MissionExecutor(FlightTask):
    """AUTO.MISSION (module docstring)."""

    hold_on_disarm = True

    def __init__(self, ap):
        super().__init__(ap)
        self.store = ap.missions
        self._last_seq: int | None = None      # MISSION_START param2
        self._jumps: dict[int, int] = {}
        self._item: _ItemRun | None = None
        self.phase = "idle"                    # idle | waiting (for arm) | takeoff | items
        self._takeoff_z = 0.0

    # ---- the plan ------------------------------------------------------------------------------------------------
    @property
    def mission(self) -> Mission:
        """The flight plan being executed (the store's)."""
        return self.store.mission

    @property
    def current_seq(self) -> int:
        """The current item (kept in the store)."""
        return self.store.current_seq

    @current_seq.setter
    def current_seq(self, seq: int) -> None:
        self.store.current_seq = int(seq)

    @property
    def mission_state(self) -> int:
        """``MISSION_STATE`` (kept in the store)."""
        return self.store.mission_state

    @mission_state.setter
    def mission_state(self, state: int) -> None:
        self.store.mission_state = int(state)

    def plan_changed(self) -> None:
        """A new plan replaced the store's (an upload, clear or preload): start over on it."""
        plan = self.mission
        self.current_seq = 0
        self._jumps = {}
        self._last_seq = None
        self.mission_state = M.MISSION_STATE_NOT_STARTED if len(plan) else M.MISSION_STATE_NO_MISSION
        if self.ap.mode == FlightMode.MISSION:
            self.ap.events.say("Mission changed: holding", M.MAV_SEVERITY_WARNING)
            self.ap.commander.switch(FlightMode.HOLD)

    # ---- commands ------------------------------------------------------------------------------------------------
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
        if self.ap.mode == FlightMode.MISSION and self.phase == "items" and (changed or reset):
            self._begin_items(self.current_seq)
        return OK

    def start(self, first: int = 0, last: int = 0) -> Verdict:
        """MISSION_START: fly items ``first``…``last`` (``last`` ≤ ``first`` or 0: to the end)."""
        n = len(self.mission)
        if n == 0:
            return denied("Mission: no mission uploaded")
        if not (0 <= first < n):
            return denied(f"Mission: first item {first} not in mission ({n} items)")
        self._last_seq = int(last) if last > first and last < n else None
        self._jumps = {}
        self.current_seq = int(first)
        self.ap.events.emit(CurrentItem(self.current_seq))
        self.mission_state = M.MISSION_STATE_NOT_STARTED
        if self.ap.mode == FlightMode.MISSION:
            self.enter()
        else:
            self.ap.commander.switch(FlightMode.MISSION)
        return OK

    # ---- the task ------------------------------------------------------------------------------------------------
    def can_enter(self) -> str | None:
        return "Mission: no mission uploaded" if len(self.mission) == 0 else None

    def arm_refusal(self):
        return denied("Arming denied: no valid mission") if len(self.mission) == 0 else None

    def leave(self) -> None:
        if self.mission_state == M.MISSION_STATE_ACTIVE:
            self.mission_state = M.MISSION_STATE_PAUSED
        self.phase = "idle"
        self._item = None

    @property
    def taking_off(self) -> bool:
        run = self._item
        return self.phase == "takeoff" or (run is not None and run.command == M.MAV_CMD_NAV_TAKEOFF
                                           and run.phase == "travel")

    @property
    def landing(self) -> bool:
        return self._item is not None and self._item.phase == "descend"

    def enter(self) -> None:
        ap = self.ap
        if len(self.mission) == 0:
            ap.commander.switch(FlightMode.HOLD)
            return
        if self.mission_state == M.MISSION_STATE_COMPLETE:
            self.current_seq = 0
            self._jumps = {}
            ap.events.emit(CurrentItem(0))
        if not ap.armed:
            self.phase = "waiting"
            self.mission_state = (M.MISSION_STATE_PAUSED if self.mission_state == M.MISSION_STATE_PAUSED
                                  else M.MISSION_STATE_NOT_STARTED)
            return
        self.mission_state = M.MISSION_STATE_ACTIVE
        first = self.mission[self.current_seq]
        if not ap.airborne and first.command != M.MAV_CMD_NAV_TAKEOFF:
            z = self._first_altitude_z(self.current_seq)
            self._takeoff_z = z
            ap.nav_takeoff.z = z           # the last takeoff's target (Autopilot.takeoff_altitude)
            self.phase = "takeoff"
            ap.setpoints.reset_reference()
            st = ap.state
            ap.setpoints.command(pos_xy=st.pos_ned[:2], pos_z=z, yaw=st.yaw)
            ap.events.say(f"Mission: takeoff to {ap.home_ned[2] - z:.1f} m")
        else:
            self._begin_items(self.current_seq)

    def update(self, dt: float) -> None:
        st = self.ap.state
        if self.phase == "waiting":
            return
        if self.phase == "takeoff":
            if abs(st.pos_ned[2] - self._takeoff_z) < float(self.ap.params["NAV_MC_ALT_RAD"]):
                self._begin_items(self.current_seq)
            return
        run = self._item
        if self.phase != "items" or run is None:
            return
        if run.phase == "travel" and self._arrived(run, st):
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
        if run.phase == "descend" and descend_or_landed(self.ap, run.target[:2]):
            run.phase = "done"
            self._reached(run.seq)
            self._complete(hold=False)

    @staticmethod
    def _arrived(run: _ItemRun, st: VehicleState) -> bool:
        if run.command == M.MAV_CMD_NAV_DELAY:
            return True
        dh = math.hypot(float(st.pos_ned[0] - run.target[0]), float(st.pos_ned[1] - run.target[1]))
        dz = abs(float(st.pos_ned[2] - run.target[2]))
        yaw_ok = run.yaw is None or abs(wrap_pi(st.yaw - run.yaw)) < YAW_ACCEPT_RAD
        return dh <= run.radius and dz <= run.alt_radius and yaw_ok

    # ---- items ---------------------------------------------------------------------------------------------------
    def _first_altitude_z(self, seq: int) -> float:
        """NED z of the first positional item at or after ``seq`` (at least 1 m up; MIS_TAKEOFF_ALT if none)."""
        home_z = self.ap.home_ned[2]
        for item in self.mission.items[seq:]:
            if item.command in _NAV_POSITIONAL and item.command != M.MAV_CMD_NAV_LAND:
                return min(self._item_z(item), home_z - 1.0)
        return float(home_z - float(self.ap.params["MIS_TAKEOFF_ALT"]))

    def _item_z(self, item: MissionItem) -> float:
        """NED z of an item's altitude (AMSL frames 0/5, else above home)."""
        if item.frame in _AMSL_FRAMES:
            return float(-(item.z - self.ap.frame.origin.alt_m))
        return float(self.ap.home_ned[2] - item.z)

    def _item_xy(self, item: MissionItem) -> np.ndarray | None:
        """NED (north, east) of an item's position, None for "here" (0/0 or unset)."""
        if (item.x == 0 and item.y == 0) or item.x == INT32_MAX or item.y == INT32_MAX:
            return None
        frame = self.ap.frame
        return frame.to_ned(item.x * 1e-7, item.y * 1e-7, frame.origin.alt_m)[:2]

    def _set_current_internal(self, seq: int) -> None:
        if seq != self.current_seq:
            self.current_seq = seq
            self.ap.events.emit(CurrentItem(seq))

    def _complete(self, hold: bool = True) -> None:
        self.mission_state = M.MISSION_STATE_COMPLETE
        self._item = None
        self.phase = "idle"
        self.ap.events.say("Mission finished" + (", holding" if hold else ""))
        if hold:
            self.ap.commander.switch(FlightMode.HOLD)

    def _reached(self, seq: int) -> None:
        self.ap.events.emit(ItemReached(seq))

    def _begin_items(self, seq: int) -> None:
        """Execute DO items from ``seq`` until a nav item starts (or the mission ends)."""
        self.phase = "items"
        self.mission_state = M.MISSION_STATE_ACTIVE
        for _ in range(MAX_DO_ITEMS):
            if seq >= len(self.mission) or (self._last_seq is not None and seq > self._last_seq):
                self._complete()
                return
            self._set_current_internal(seq)
            item = self.mission[seq]
            if item.command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
                self._reached(seq)
                self._complete(hold=False)
                self.ap.commander.switch(FlightMode.RTL)
                return
            nxt = self._do_item(seq, item)
            if nxt is None:
                self._start_nav(seq, item, self.ap.state)
                return
            seq = nxt
        self.ap.events.say("Mission: too many DO items in a row, holding", M.MAV_SEVERITY_WARNING)
        self._complete()

    def _do_item(self, seq: int, item: MissionItem) -> int | None:
        """Execute a DO item; the next seq, or None if ``item`` is a nav item."""
        ap, c = self.ap, item.command
        if c == M.MAV_CMD_DO_CHANGE_SPEED:
            ap.change_speed(int(item.param1), float(item.param2))   # an invalid item changes nothing
        elif c == M.MAV_CMD_DO_SET_HOME:
            if item.param1 == 1.0:
                ap.set_home_here()
            else:
                xy = self._item_xy(item)
                if xy is not None:
                    lat, lon, alt = ap.frame.to_geo((xy[0], xy[1], self._item_z(item)))
                    ap.set_home(lat, lon, alt)
        elif c == M.MAV_CMD_DO_JUMP:
            target, repeat = int(item.param1), int(item.param2)
            left = self._jumps.get(seq, repeat)
            self._reached(seq)
            if repeat < 0 or left > 0:
                if repeat >= 0:
                    self._jumps[seq] = left - 1
                return target
            return seq + 1
        else:
            return None
        self._reached(seq)
        return seq + 1

    def _start_nav(self, seq: int, item: MissionItem, st: VehicleState) -> None:
        c = item.command
        ap = self.ap
        yaw = math.radians(item.param4) if math.isfinite(item.param4) else None
        if c == M.MAV_CMD_NAV_DELAY:
            delay = float(item.param1) if item.param1 >= 0 else 0.0
            ref = ap.loop.out[CL.O_REF_POS:CL.O_REF_POS + 3]
            self._item = _ItemRun(seq, c, np.array(ref, dtype=float), None, math.inf, math.inf, delay)
            ap.setpoints.command(pos_xy=ref[:2], pos_z=float(ref[2]))
            return
        run = self._item_run(seq, item, st, yaw)
        self._item = run
        if run.phase == "descend":
            ap.setpoints.descend(run.target[:2], ap.agl)
        else:
            ap.setpoints.command(pos_xy=run.target[:2], pos_z=float(run.target[2]), yaw=yaw)

    def _item_run(self, seq: int, item: MissionItem, st: VehicleState, yaw: float | None) -> _ItemRun:
        """How a positional nav item is flown: target, acceptance, hold."""
        c, p, ap = item.command, self.ap.params, self.ap
        xy = self._item_xy(item)
        here = st.pos_ned[:2].copy()
        target_xy = here if xy is None else xy
        if c == M.MAV_CMD_NAV_TAKEOFF:
            z = self._item_z(item)
            target = np.array([here[0], here[1], z])
            if not ap.airborne:
                ap.setpoints.reset_reference()
            if st.pos_ned[2] <= z:   # already above: reached
                target[2] = st.pos_ned[2]
            return _ItemRun(seq, c, target, yaw, math.inf, TAKEOFF_DONE_M, 0.0)
        if c == M.MAV_CMD_NAV_LAND:
            target = np.array([target_xy[0], target_xy[1], st.pos_ned[2]])
            run = _ItemRun(seq, c, target, yaw, float(p["NAV_ACC_RAD"]), math.inf, 0.0)
            if np.linalg.norm(target_xy - here) < run.radius or not ap.airborne:
                run.phase = "descend"
            return run
        radius = float(item.param2) if c == M.MAV_CMD_NAV_WAYPOINT else 0.0
        if not (math.isfinite(radius) and radius > 0.0):
            radius = float(p["NAV_ACC_RAD"])
        if c == M.MAV_CMD_NAV_WAYPOINT:
            hold = float(item.param1) if math.isfinite(item.param1) else 0.0
        elif c == M.MAV_CMD_NAV_LOITER_TIME:
            hold = float(item.param1)
        else:  # LOITER_UNLIM
            hold = math.inf
        target = np.array([target_xy[0], target_xy[1], self._item_z(item)])
        return _ItemRun(seq, c, target, yaw, radius, float(p["NAV_MC_ALT_RAD"]), max(hold, 0.0))
