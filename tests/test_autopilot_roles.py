"""The autopilot's roles on their own (fahex_sitl/sitl/autopilot/): the typed offboard setpoint and its decoder, the
failsafe checks as actions, the mission executor as the one owner of the current item, and the setpoints as the
only writer of the loop's command vector. In process, no flight longer than a few simulated seconds."""

from __future__ import annotations

import ast
import math
import pathlib

import numpy as np
import pytest

from test_sitl_protocol import HOME, Bench, M, _hop, of_type, wp

from fahex_sitl.mavlink.px4_modes import FlightMode
from fahex_sitl.mission.items import Mission
from fahex_sitl.model.battery import Battery
from fahex_sitl.model.vehicle import default_vehicle
from fahex_sitl.sitl import autopilot
from fahex_sitl.sitl.autopilot import failsafe as FS
from fahex_sitl.sitl.autopilot.offboard import PositionSetpoint
from fahex_sitl.sitl.autopilot.geo import LocalFrame
from fahex_sitl.sitl.vehicle.offboard_messages import decode_position_target
from fahex_sitl.sitl.vehicle.params import build_param_store


IGN_POS, IGN_VEL, IGN_ACC, IGN_YAW, IGN_YAW_RATE = 7, 56, 448, 1024, 2048
NAN3 = (math.nan,) * 3


# ---- the decoder: frame and type_mask → typed setpoint ----------------------------------------------------------
def _decode(frame, mask, pos=NAN3, vel=NAN3, yaw=math.nan, yaw_rate=math.nan, here=(10.0, 20.0, -5.0),
            heading=math.pi / 2):
    return decode_position_target(frame, mask, pos, vel, yaw, yaw_rate, here=here, heading=heading)


def test_position_target_frames_become_absolute_local_ned():
    pos, vel = (1.0, 2.0, -3.0), (1.0, 0.0, 0.5)
    mask = IGN_ACC | IGN_YAW_RATE
    local = _decode(M.MAV_FRAME_LOCAL_NED, mask, pos, vel, yaw=0.3)
    assert local == PositionSetpoint((1.0, 2.0), -3.0, (1.0, 0.0), 0.5, None, 0.3, None)
    offset = _decode(M.MAV_FRAME_LOCAL_OFFSET_NED, mask, pos, vel, yaw=0.3)
    assert offset.pos_xy == (11.0, 22.0) and offset.pos_z == -8.0 and offset.vel_xy == (1.0, 0.0)
    # heading east (pi/2): body forward is NED east; rounding of cos(pi/2) ~ 6e-17, hence abs=1e-12
    body = _decode(M.MAV_FRAME_BODY_NED, mask, pos, vel)
    assert body.pos_xy == (1.0, 2.0) and body.vel_xy == pytest.approx((0.0, 1.0), abs=1e-12)
    for frame in (M.MAV_FRAME_BODY_OFFSET_NED, 12):    # 12: BODY_FRD, read as BODY_OFFSET_NED
        sp = _decode(frame, mask, pos, vel)
        assert sp.pos_xy == pytest.approx((10.0 - 2.0, 20.0 + 1.0), abs=1e-12) and sp.pos_z == -8.0
    assert _decode(M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mask, pos, vel) == local.__class__(**{**local.__dict__,
                                                                                            "yaw": None})


def test_position_target_type_mask_and_bad_fields():
    pos, vel = (1.0, 2.0, -3.0), (0.5, 0.5, 0.5)
    vel_only = _decode(M.MAV_FRAME_LOCAL_NED, IGN_POS | IGN_ACC | IGN_YAW, pos, vel, yaw_rate=0.2)
    assert (vel_only.pos_xy, vel_only.pos_z, vel_only.vel_xy, vel_only.vel_z) == (None, None, (0.5, 0.5), 0.5)
    assert vel_only.yaw is None and vel_only.yaw_rate == 0.2
    half = _decode(M.MAV_FRAME_LOCAL_NED, 1 | IGN_VEL, pos)          # x ignored: no horizontal position at all
    assert half.pos_xy is None and half.pos_z == -3.0 and half.vel_xy is None
    assert _decode(M.MAV_FRAME_LOCAL_NED, IGN_VEL, (math.nan, 2.0, -3.0)) is None     # a used field not finite
    assert _decode(M.MAV_FRAME_LOCAL_NED, IGN_POS, vel=(math.inf, 0.0, 0.0)) is None
    assert _decode(M.MAV_FRAME_LOCAL_NED, IGN_POS, (math.nan,) * 3, (0.0, 0.0, 0.0)) is not None  # unused: fine
    assert _decode(M.MAV_FRAME_GLOBAL_TERRAIN_ALT, 0, pos, vel) is None    # 10: not a frame we read
    with pytest.raises(AttributeError):
        vel_only.pos_z = 1.0    # frozen


# ---- failsafes return actions ----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def params():
    return build_param_store(default_vehicle(), sysid=1, speedup=1.0, control_hz=500, physics_hz=1000)


def test_link_loss_monitor_acts_once_per_loss(params):
    assert params.set("NAV_DLL_ACT", 2).ok
    try:
        mon = FS.LinkLossMonitor()
        assert mon.check(params, 100.0, flying=True) is None            # no GCS seen yet: nothing to lose
        mon.heartbeat(0.0)
        t_loss = float(params["COM_DL_LOSS_T"])
        assert mon.check(params, t_loss, flying=True) is None           # not yet lost
        assert mon.check(params, t_loss + 1.0, flying=False) is None    # on the ground: nothing to do
        act = mon.check(params, t_loss + 1.0, flying=True)
        assert act.mode == FlightMode.RTL and act.latch and "GCS connection lost" in act.text
        assert mon.check(params, t_loss + 2.0, flying=True) is None     # once per loss
        assert mon.heartbeat(t_loss + 3.0) is True                      # the loss ends
    finally:
        params.set("NAV_DLL_ACT", 0)


def test_geofence_monitor_actions(params):
    mon = FS.GeofenceMonitor(LocalFrame(HOME))
    home = np.zeros(3)
    assert params.set("GF_MAX_HOR_DIST", 50.0).ok
    try:
        far = np.array([60.0, 0.0, -5.0])
        assert mon.check(params, far, home, flying=False) is None and mon.breach   # breached, not flying: silent
        act = mon.check(params, far, home, flying=True)
        assert act.mode == FlightMode.HOLD and act.reenter and act.latch          # GF_ACTION 2 (default): Hold
        assert mon.check(params, far, home, flying=True) is None                  # once per breach
        assert mon.check(params, np.zeros(3), home, flying=True) is None and mon.breach is None
        assert params.set("GF_ACTION", 4).ok
        act = mon.check(params, far, home, flying=True)                           # re-armed once back inside
        assert act.terminate and act.mode is None and act.severity == M.MAV_SEVERITY_EMERGENCY
    finally:
        params.set("GF_MAX_HOR_DIST", 0.0)
        params.set("GF_ACTION", 2)


def test_battery_monitor_levels_and_actions(params):
    bat = Battery(capacity_mah=float(params["SIM_BATT_CAP_AH"]) * 1000.0)
    mon = FS.BatteryMonitor()
    assert mon.check(params, bat, True, FlightMode.HOLD) is None          # full
    bat.consumed_mah = bat.capacity_mah * (1.0 - float(params["BAT_LOW_THR"]) + 0.01)
    low = mon.check(params, bat, True, FlightMode.HOLD)
    assert "low" in low.text and low.mode is None and not low.latch and low.severity == M.MAV_SEVERITY_WARNING
    assert params.set("COM_LOW_BAT_ACT", 2).ok                            # 2: Land at critical
    try:
        bat.consumed_mah = bat.capacity_mah * (1.0 - float(params["BAT_CRIT_THR"]) + 0.01)
        crit = mon.check(params, bat, True, FlightMode.HOLD)
        assert "critical" in crit.text and crit.mode == FlightMode.LAND and crit.latch
        assert mon.check(params, bat, True, FlightMode.HOLD) is None      # each level once
        same = FS.BatteryMonitor().check(params, bat, True, FlightMode.LAND)
        assert same.mode == FlightMode.LAND and not same.latch            # already landing: nothing to latch
        assert FS.BatteryMonitor().check(params, bat, False, FlightMode.HOLD).mode is None   # on the ground
    finally:
        params.set("COM_LOW_BAT_ACT", 0)


def test_rotor_and_gps_failsafes_land_only_when_flying():
    assert FS.rotor_failure([2], 0.0, True, FlightMode.HOLD).mode == FlightMode.LAND
    assert FS.rotor_failure([2], 0.6, True, FlightMode.HOLD) is None      # 60 % thrust: still fully actuated
    assert FS.rotor_failure([2], 0.0, False, FlightMode.HOLD) is None
    assert FS.rotor_failure([2], 0.0, True, FlightMode.LAND) is None
    assert FS.gps_loss(True, FlightMode.MISSION).mode == FlightMode.LAND
    assert FS.gps_loss(False, FlightMode.MISSION) is None


# ---- the mission executor owns the current item ------------------------------------------------------------------
def test_executor_owns_current_seq_and_reads_the_servers_plan():
    b = Bench()
    ms = b.mv.mission_server
    items = [wp(*_hop(3 * i, 0), 3.0) for i in range(4)]
    assert b.upload(items) == M.MAV_MISSION_ACCEPTED
    assert b.ap.mission is ms.mission and len(b.ap.mission) == 4
    assert b.ap.set_current(2).ok
    assert ms.current_seq == 2 and ms.mission_current().seq == 2      # no event, no copy: one owner
    out = b.send(M.MAVLink_mission_set_current_message(1, 1, 3))      # the GCS sets it through the server
    assert b.ap.current_seq == 3 and of_type(out, "MISSION_CURRENT")[0].seq == 3
    with pytest.raises(ValueError):
        b.ap.set_mission(Mission.from_items(items[:1]))                # the plan lives in the server
    assert b.upload([]) == M.MAV_MISSION_ACCEPTED
    assert len(b.ap.mission) == 0 and b.ap.current_seq == 0 and b.ap.mission_state == M.MISSION_STATE_NO_MISSION


def test_standalone_autopilot_keeps_the_plan_it_is_given():
    b = Bench()
    ap = autopilot.Autopilot(b.loop, b.params, LocalFrame(HOME))     # no mission server
    plan = Mission.from_items([wp(*_hop(3, 0), 3.0)])
    ap.set_mission(plan)
    assert ap.mission is plan and ap.mission_state == M.MISSION_STATE_NOT_STARTED


# ---- one writer of the command vector ----------------------------------------------------------------------------
def _writes_to_cmd(tree: ast.AST) -> list[int]:
    """Lines that assign to ``<x>.cmd[...]`` or to a local alias of ``<x>.cmd``."""
    lines, aliases = [], set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and isinstance(node.value, ast.Attribute) and node.value.attr == "cmd":
            aliases |= {t.id for t in node.targets if isinstance(t, ast.Name)}
    for node in ast.walk(tree):
        targets = node.targets if isinstance(node, ast.Assign) else (
            [node.target] if isinstance(node, ast.AugAssign) else [])
        for t in targets:
            for sub in ast.walk(t):
                if isinstance(sub, ast.Subscript) and (
                        (isinstance(sub.value, ast.Attribute) and sub.value.attr == "cmd")
                        or (isinstance(sub.value, ast.Name) and sub.value.id in aliases)):
                    lines.append(node.lineno)
    return lines


def test_only_the_setpoints_write_the_command_vector():
    root = pathlib.Path(autopilot.__file__).parent
    found = {p.name: _writes_to_cmd(ast.parse(p.read_text())) for p in root.glob("*.py")}
    assert found["setpoints.py"], "the scan finds the writes that are there"
    assert {name: lines for name, lines in found.items() if lines and name != "setpoints.py"} == {}
