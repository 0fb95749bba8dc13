"""Orbit, attitude offboard, manual control and follow target in process (the autopilot and its MAVLink side on a
fake wall clock, :class:`test_sitl_protocol.Bench`): result codes, frames, signs and the failsafes, which the end to
end tests (``test_flight_modes_e2e.py``) do not reach. docs/mavlink.md describes each behaviour."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from fahex_sitl.control import layout as CL
from fahex_sitl.sitl.autopilot import offboard as AO
from fahex_sitl.sitl.autopilot.manual import expo_deadzone
from test_sitl_protocol import Bench, FlightMode, M, of_type


def attitude_target_frame(mav, type_mask: int, q, thrust: float, thrust_body) -> bytes:
    """A MAVLink 2 SET_ATTITUDE_TARGET with the ``thrust_body`` extension (pymavlink 2.4's dialect lacks it)."""
    m = M.MAVLink_set_attitude_target_message(0, 1, 1, type_mask, q, 0, 0, 0, thrust)
    buf = bytearray(m.pack(mav))
    payload = bytes(buf[10:-2]).ljust(39, b"\0") + struct.pack("<3f", *thrust_body)
    header = bytearray(buf[:10])
    header[1] = len(payload)
    crc = M.x25crc(bytes(header[1:]) + payload)
    crc.accumulate([M.MAVLink_set_attitude_target_message.crc_extra])
    return bytes(header) + payload + struct.pack("<H", crc.crc)


def _flying(alt: float = 8.0, **params) -> Bench:
    b = Bench(**params)
    assert b.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, alt)[0] == 0
    assert b.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0] == 0
    b.fly(30.0, until=lambda: b.ap.mode == FlightMode.HOLD)
    assert b.ap.mode == FlightMode.HOLD and b.ap.agl > alt - 0.5
    return b


def _texts(msgs) -> list[str]:
    return [m.text for m in of_type(msgs, "STATUSTEXT")]


# ---- orbit -----------------------------------------------------------------------------------------------------
def _orbit(b: Bench, *p: float) -> tuple[int, list]:
    """DO_ORBIT as COMMAND_LONG, the parameters not given NaN (default / here)."""
    return b.command(M.MAV_CMD_DO_ORBIT, *(list(p) + [math.nan] * (7 - len(p))))


def test_do_orbit_result_codes_frames_and_direction():
    b = Bench()
    r, out = _orbit(b, 5, 1)                    # on the ground
    assert r == M.MAV_RESULT_TEMPORARILY_REJECTED and "not flying" in _texts(out)[0]
    b = _flying()
    home = b.ap.home.alt_m
    assert _orbit(b, 5, 3)[0] == M.MAV_RESULT_DENIED        # 9 >= 1 m/s^2 x 5 m
    assert _orbit(b, 0)[0] == M.MAV_RESULT_DENIED           # no direction
    assert _orbit(b, 5, 1, 9)[0] == M.MAV_RESULT_DENIED     # yaw behaviour 9
    assert _orbit(b, 5, 1, 0, 0, math.nan, math.nan, home + 0.5)[0] == M.MAV_RESULT_DENIED
    assert b.ap.mode == FlightMode.HOLD                                         # nothing was changed
    # COMMAND_INT in a relative frame with an AMSL altitude (what MAVSDK sends): read as AMSL, as PX4 does
    r, _ = b.command_int(M.MAV_CMD_DO_ORBIT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, (-6, 1.5, 1, math.nan),
                         x=2147483647, y=2147483647, z=home + 10.0)
    assert r == M.MAV_RESULT_ACCEPTED and b.ap.mode == FlightMode.ORBIT
    orbit = b.ap.tasks[FlightMode.ORBIT]
    assert orbit.radius == 6 and orbit.v == -1.5 and orbit.z == pytest.approx(-10.0)
    center = orbit.center.copy()
    heading = b.ap.state.yaw
    msgs = b.fly(40.0)
    st = b.ap.state
    rel = st.pos_ned[:2] - center
    assert np.linalg.norm(rel) == pytest.approx(6.0, abs=0.3) and b.ap.agl == pytest.approx(10.0, abs=0.2)
    assert rel[0] * st.vel_ned[1] - rel[1] * st.vel_ned[0] < 0            # counter-clockwise (negative radius)
    assert abs(((st.yaw - heading) + math.pi) % (2 * math.pi) - math.pi) < math.radians(3)   # yaw 1: initial
    status = of_type(msgs, "ORBIT_EXECUTION_STATUS")
    assert len(status) >= 7 and status[-1].radius == -6 and status[-1].z == pytest.approx(home + 10.0, abs=1e-3)
    # NaN radius and speed keep the orbit's; NaN centre keeps the centre while orbiting; radius clipped to >= 1 m
    assert _orbit(b, math.nan, math.nan, 0, 0, math.nan, math.nan, math.nan)[0] == 0
    assert orbit.radius == 6 and orbit.v == -1.5 and np.allclose(orbit.center, center)
    # yaw behaviour 3: front along the tangent (the velocity's direction)
    assert _orbit(b, math.nan, math.nan, 3)[0] == 0
    b.fly(15.0)
    st = b.ap.state
    course = math.atan2(st.vel_ned[1], st.vel_ned[0])
    assert abs(((st.yaw - course) + math.pi) % (2 * math.pi) - math.pi) < math.radians(25)   # heading-loop lag
    assert _orbit(b, 0.2, 0.5)[0] == 0 and orbit.radius == 1.0 and orbit.v == 0.5
    b.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)
    assert b.ap.mode == FlightMode.RTL and not of_type(b.fly(2.0), "ORBIT_EXECUTION_STATUS")


# ---- attitude offboard -------------------------------------------------------------------------------------------
def _send_att(b: Bench, mask: int, q=(1, 0, 0, 0), thrust=0.0, tb=(0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0)):
    if rates != (0.0, 0.0, 0.0):
        return b.send(M.MAVLink_set_attitude_target_message(0, 1, 1, mask, list(q), *rates, thrust))
    parsed = b.rx.parse_buffer(attitude_target_frame(b.tx, mask, list(q), thrust, tb))
    assert parsed and len(parsed) == 1
    return b._out(b.mv.handle(parsed[0], b.now, 0))


def test_attitude_target_thrust_rates_and_bad_input():
    b = _flying(6.0)
    hover = AO.hover_thrust(b.loop)
    assert b.params["MPC_THR_HOVER"] == pytest.approx(hover, abs=1e-4)
    # thrust outside 0..1 and non-finite thrust_body are dropped (counted), the vehicle keeps holding
    _send_att(b, 0b111, thrust=1.5)
    _send_att(b, 0b100111, tb=(math.nan, 0, -0.1))
    assert b.mv.counters["setpoint_bad"] == 2 and b.ap.offboard.att is None
    _send_att(b, 0b111, thrust=hover)
    assert b.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0)[0] == 0
    assert b.loop.cmd[CL.C_DIRECT] == 3 and b.loop.cmd[CL.C_FORCE + 2] == pytest.approx(-b.loop.vehicle.mass * 9.81)
    # body rates with the attitude ignored: the roll target moves at 0.1 rad/s
    for _ in range(10):
        _send_att(b, 0b10000100, thrust=hover, rates=(0.1, 0.0, 0.0))
        b.fly(0.2)
    assert b.ap.offboard.att.roll == pytest.approx(0.2, abs=0.03) and math.degrees(b.ap.state.roll) > 8.0
    # thrust_body y, level: a force to the right (east), no tilt (0.69 N on 0.666 kg: 1.04 m/s^2 less drag)
    for _ in range(10):                                  # level first (the rates left it rolled)
        _send_att(b, 0b00100111, tb=(0.0, 0.0, -hover))
        b.fly(0.2)
    ve0 = float(b.ap.state.vel_ned[1])
    tilt = 0.0
    for _ in range(10):
        _send_att(b, 0b00100111, tb=(0.0, 0.01, -hover))
        b.fly(0.2)
        tilt = max(tilt, abs(b.ap.state.roll), abs(b.ap.state.pitch))
    assert float(b.ap.state.vel_ned[1]) - ve0 > 1.5 and math.degrees(tilt) < 1.0
    # throttle ignored: roll held independently of position, the position loops keep the height (no direct force)
    _send_att(b, 0b01000111, q=(1, 0, 0, 0))
    assert b.loop.cmd[CL.C_DIRECT] == 0 and b.loop.cmd[CL.C_ATT_OVR] == 1
    msgs = b.fly(30.0, until=lambda: b.ap.mode == FlightMode.HOLD)     # the stream stops: Hold after COM_OF_LOSS_T
    assert b.ap.mode == FlightMode.HOLD and any("lost" in t for t in _texts(msgs))
    assert b.loop.cmd[CL.C_DIRECT] == 0 and b.loop.cmd[CL.C_ATT_OVR] == 0


# ---- manual control ----------------------------------------------------------------------------------------------
def _sticks(b: Bench, x=0, y=0, z=500, r=0, target=1) -> list:
    return b.send(M.MAVLink_manual_control_message(target, x, y, z, r, 0))


def test_expo_deadzone_is_px4s():
    assert expo_deadzone(0.05, 0.6, 0.1) == 0.0 and expo_deadzone(1.0, 0.6, 0.1) == pytest.approx(1.0)
    x = (0.55 - 0.1) / 0.9
    assert expo_deadzone(0.55, 0.6, 0.1) == pytest.approx(0.4 * x + 0.6 * x ** 3)
    assert expo_deadzone(-0.55, 0.6, 0.1) == pytest.approx(-(0.4 * x + 0.6 * x ** 3))


def test_manual_modes_entry_gestures_and_rc_loss_exceptions():
    b = Bench(COM_RC_IN_MODE=4)
    _sticks(b)
    r, out = b.command(M.MAV_CMD_DO_SET_MODE, 1, 3, 0)
    assert r == M.MAV_RESULT_DENIED and "COM_RC_IN_MODE" in _texts(out)[0]
    assert b.mv.counters["manual_control_ignored"] == 1
    b = Bench()
    assert b.command(M.MAV_CMD_DO_SET_MODE, 1, 2, 0)[0] == M.MAV_RESULT_DENIED         # no sticks yet
    _sticks(b, target=7)                                                              # for another system
    assert b.command(M.MAV_CMD_DO_SET_MODE, 1, 2, 0)[0] == M.MAV_RESULT_DENIED
    # the arm gesture outside a manual mode is refused with PX4's reason
    msgs = []
    for _ in range(120):
        msgs += _sticks(b, z=0, r=1000)
        b.fly(0.1)
    assert not b.ap.armed and any("manual mode" in t for t in _texts(msgs))
    _sticks(b)
    assert b.command(M.MAV_CMD_DO_SET_MODE, 1, 2, 0)[0] == 0 and b.ap.mode == FlightMode.ALTITUDE
    for _ in range(120):                       # 1.2 wall s: COM_RC_ARM_HYST is 1 s of wall time
        _sticks(b, z=0, r=1000)
        b.fly(0.1)
    assert b.ap.armed
    for _ in range(20):                        # throttle up: takes off in Altitude; yaw stick: yaw rate
        _sticks(b, z=1000, r=1000)
        b.fly(0.1)
    assert b.ap.airborne and b.loop.cmd[CL.C_MODE_YAW] == 1
    assert b.loop.cmd[CL.C_YAWRATE] == pytest.approx(math.radians(150))   # full stick: MPC_MAN_Y_MAX
    for _ in range(100):                       # centred: height and heading held
        _sticks(b)
        b.fly(0.1)
    assert b.loop.cmd[CL.C_MODE_YAW] == 0 and abs(b.ap.state.vel_ned[2]) < 0.05
    b.command(M.MAV_CMD_NAV_LAND)
    b.fly(60.0, until=lambda: not b.ap.airborne)
    _sticks(b)
    assert b.command(M.MAV_CMD_DO_SET_MODE, 1, 2, 0)[0] == 0 and b.ap.armed
    for _ in range(120):                       # yaw left: disarm (on the ground)
        _sticks(b, z=0, r=-1000)
        b.fly(0.1)
    assert not b.ap.armed
    # in the air, in Hold, with COM_RCL_EXCEPT bit 1: the loss is announced, nothing else
    b = _flying(5.0, COM_RCL_EXCEPT=2)
    _sticks(b)
    msgs = b.fly(10.0)
    assert b.ap.mode == FlightMode.HOLD and "Manual control lost" in _texts(msgs)
    assert "Manual control regained" in _texts(_sticks(b))
    b.params.set("COM_RCL_EXCEPT", 0)
    b.params.set("NAV_RCL_ACT", 3)
    msgs = b.fly(10.0)
    assert b.ap.mode == FlightMode.LAND and "Failsafe: manual control lost, Land" in _texts(msgs)


# ---- follow target -----------------------------------------------------------------------------------------------
def _target(b: Bench, n: float, e: float, up: float, vel=(0.0, 0.0, 0.0)):
    lat, lon, alt = b.ap.frame.to_geo((n, e, -up))
    nan3 = [math.nan] * 3
    b.send(M.MAVLink_follow_target_message(0, 1, int(round(lat * 1e7)), int(round(lon * 1e7)), alt, list(vel),
                                           nan3, [1.0] + nan3, nan3, nan3, 0))


def test_follow_target_behind_3d_height_and_target_loss():
    b = Bench()
    assert b.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 8)[0] == M.MAV_RESULT_DENIED          # not flying
    b = _flying(5.0, FLW_TGT_DST=4.0, FLW_TGT_ALT_M=2, FLW_TGT_HT=3.0)
    _target(b, 10.0, 0.0, 2.0, vel=(1.0, 0.0, 0.0))                                    # moving north, 2 m up
    assert b.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 8)[0] == 0
    n = 10.0
    for _ in range(200):
        n += 0.1
        _target(b, n, 0.0, 2.0, vel=(1.0, 0.0, 0.0))
        b.fly(0.1)
    for _ in range(100):                                                                # it stops
        _target(b, n, 0.0, 2.0)
        b.fly(0.1)
    st = b.ap.state
    # FLW_TGT_FA 180 (default): behind a north-moving target, 4 m; 3 m above the target (FLW_TGT_ALT_M 2: 3D)
    assert st.pos_ned[0] == pytest.approx(n - 4.0, abs=0.2) and abs(st.pos_ned[1]) < 0.2
    assert b.ap.agl == pytest.approx(5.0, abs=0.2) and abs(st.yaw) < math.radians(5)   # facing it (north)
    # bad positions are dropped; no targets for TARGET_TIMEOUT_S (wall): hold where it is
    b.send(M.MAVLink_follow_target_message(0, 1, 950_000_000, 0, 0, [0] * 3, [0] * 3, [1, 0, 0, 0], [0] * 3,
                                           [0] * 3, 0))
    assert b.mv.counters["follow_target_bad"] == 1
    msgs = b.fly(40.0)
    assert "Follow target: no target, holding" in _texts(msgs) and b.ap.mode == FlightMode.FOLLOW_TARGET
    assert np.linalg.norm(b.ap.state.vel_ned) < 0.1
