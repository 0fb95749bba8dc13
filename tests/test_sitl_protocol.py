"""The SITL's MAVLink side and vehicle logic exercised without sockets.

A GCS-side ``MAVLink`` packs every message the test sends and a vehicle-side one packs every message the vehicle
returns, both parsed back, so the bytes are real MAVLink 2 frames. Wall time is a fake clock; simulated time is the
real closed loop, advanced in 20 ms chunks (at 10× the wall clock, as ``--speedup 10``).
"""

from __future__ import annotations

import math
import os

os.environ.setdefault("MAVLINK20", "1")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as M  # noqa: E402

from fahex_sitl.control import layout as CL  # noqa: E402
from fahex_sitl.mission.items import Mission, MissionItem  # noqa: E402
from fahex_sitl.sitl.process.pacer import Pacer, chunk_ticks  # noqa: E402
from fahex_sitl.sitl.vehicle.clock import BootClock  # noqa: E402
from fahex_sitl.sitl.autopilot.geo import DEFAULT_HOME, LocalFrame, parse_home  # noqa: E402
from fahex_sitl.sitl.vehicle.mavlink_vehicle import CAPABILITIES, FLIGHT_SW_VERSION  # noqa: E402
from fahex_sitl.sitl.process.stack import build_stack  # noqa: E402
from fahex_sitl.sitl.autopilot import (  # noqa: E402
    FlightMode, mode_from_custom_mode, px4_custom_mode,
)

from sitl_helpers import MISSIONS as ROOT_MISSIONS  # noqa: E402

GCS = (245, 190)
HOME = DEFAULT_HOME
LAT0, LON0 = HOME.lat_e7, HOME.lon_e7


class FakeTime:
    def __init__(self):
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


class Bench:
    """The daemon's stack (:func:`build_stack`: closed loop, autopilot, MAVLink vehicle) on a fake wall clock, with
    helpers to talk and to fly; ``params`` are set at start-up as ``--param`` does."""

    def __init__(self, n_links: int = 1, speedup: float = 10.0, payload: bool = False, **params):
        self.time = FakeTime()
        self.clock = BootClock(source=self.time, unix_source=lambda: 1.7e9 + self.time.t)
        self.stack = build_stack(home=HOME, sysid=1, speedup=speedup, params=params.items(), payload=payload,
                                 n_links=n_links, clock=self.clock)
        self.loop, self.params, self.ap = self.stack.loop, self.stack.params, self.stack.autopilot
        self.mv, self.winch = self.stack.mav, self.stack.winch
        self.tx = M.MAVLink(None, srcSystem=GCS[0], srcComponent=GCS[1])
        self.rx = M.MAVLink(None)
        self.vtx = M.MAVLink(None, srcSystem=1, srcComponent=1)
        self.speedup = speedup
        self.sent: list = []   # everything the vehicle sent, (link, msg)

    @property
    def now(self) -> float:
        return self.clock.now()

    def _out(self, outs) -> list:
        msgs = []
        for link, m in outs:
            back = self.rx.parse_buffer(m.pack(self.vtx))
            assert back and len(back) == 1, m
            msgs.append(back[0])
            self.sent.append((link, back[0]))
        return msgs

    def send(self, msg, link: int = 0) -> list:
        parsed = self.rx.parse_buffer(msg.pack(self.tx))
        assert parsed and len(parsed) == 1
        return self._out(self.mv.handle(parsed[0], self.now, link))

    def command(self, cmd: int, *p: float, confirmation: int = 0) -> tuple[int, list]:
        p = list(p) + [0.0] * (7 - len(p))
        out = self.send(M.MAVLink_command_long_message(1, 1, cmd, confirmation, *p))
        acks = [m for m in out if m.get_type() == "COMMAND_ACK"]
        assert len(acks) == 1 and acks[0].command == cmd, out
        assert (acks[0].target_system, acks[0].target_component) == GCS
        return acks[0].result, out

    def command_int(self, cmd: int, frame: int, p=(0, 0, 0, 0), x=0, y=0, z=0.0) -> tuple[int, list]:
        out = self.send(M.MAVLink_command_int_message(1, 1, frame, cmd, 0, 0, *p, x, y, z))
        acks = [m for m in out if m.get_type() == "COMMAND_ACK"]
        assert len(acks) == 1, out
        return acks[0].result, out

    def tick(self, wall_dt: float = 0.001) -> list:
        self.time.t += wall_dt
        return self._out(self.mv.tick(self.now))

    def fly(self, sim_s: float, until=None) -> list:
        """Advance ``sim_s`` of simulated time (wall advances at 1/speedup); returns what the vehicle sent."""
        msgs = []
        for _ in range(int(round(sim_s / 0.02))):
            self.loop.advance_ticks(10)
            self.time.t += 0.02 / self.speedup
            ev = self.ap.update(self.loop.t, self.now)
            msgs += self._out(self.mv.tick(self.now, ev))
            if until is not None and until():
                break
        return msgs

    def upload(self, items) -> int:
        mission = Mission.from_items(items)
        out = self.send(M.MAVLink_mission_count_message(1, 1, len(mission), 0))
        for _ in range(len(mission) + 1):
            req = [m for m in out if m.get_type() == "MISSION_REQUEST_INT"]
            ack = [m for m in out if m.get_type() == "MISSION_ACK"]
            if ack:
                return ack[0].type
            out = self.send(mission[req[0].seq].to_mission_item_int(1, 1))
        raise AssertionError("upload did not end")


def wp(lat_e7: int, lon_e7: int, alt: float, cmd: int = M.MAV_CMD_NAV_WAYPOINT, p=(0.0, 0.0, 0.0, math.nan),
       frame: int = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT) -> MissionItem:
    return MissionItem(0, frame, cmd, 0, 1, *p, lat_e7, lon_e7, alt)


def do(cmd: int, *p: float) -> MissionItem:
    p = list(p) + [0.0] * (4 - len(p))
    return MissionItem(0, M.MAV_FRAME_MISSION, cmd, 0, 1, *p, 0, 0, 0.0)


def of_type(msgs, kind):
    return [m for m in msgs if m.get_type() == kind]


# ---- clock, pacer, geo -------------------------------------------------------------------------------------------
def test_boot_clock_is_one_monotonic_base():
    ft = FakeTime()
    c = BootClock(source=ft)
    ft.t += 12.375
    assert c.time_boot_ms() == 12375 and c.time_usec() == 12375000 and c.time_ns() == 12375000000
    ft.t -= 0.001
    assert c.now() == pytest.approx(12.374)


def test_pacer_sleep_debt_and_forgiveness():
    p = Pacer(10.0, max_lag_s=0.2)
    assert p.wait(0.0, 0.0) == 0.0                      # anchors
    assert p.wait(1.0, 0.0) == pytest.approx(0.1)      # 1 s of sim is due 0.1 s of wall later at 10x
    assert p.wait(1.0, 0.1) == 0.0
    assert p.wait(1.0, 0.5) == 0.0 and p.overruns == 1  # 0.4 s late: debt forgiven, re-anchored
    assert p.wait(1.5, 0.5) == pytest.approx(0.05)
    assert Pacer(0.0).wait(1e9, 0.0) == 0.0             # as fast as possible
    assert chunk_ticks(1.0, 0.002) == 2 and chunk_ticks(10.0, 0.002) == 10 and chunk_ticks(0.0, 0.002) == 20


def test_geodetic_round_trip_and_scale():
    f = LocalFrame(HOME)
    ned = f.to_ned(HOME.lat_deg + 0.001, HOME.lon_deg + 0.001, HOME.alt_m + 20.0)
    assert ned[0] == pytest.approx(111.2, abs=0.2) and ned[1] == pytest.approx(75.4, abs=0.2)
    assert ned[2] == pytest.approx(-20.0)
    lat, lon, alt = f.to_geo(ned)
    assert (lat, lon, alt) == pytest.approx((HOME.lat_deg + 0.001, HOME.lon_deg + 0.001, HOME.alt_m + 20.0),
                                            abs=1e-9)
    h = parse_home("-35.363261,149.165230,584,353")
    assert h.yaw_deg == 353 and h.alt_m == 584
    with pytest.raises(ValueError):
        parse_home("95,0,0")
    with pytest.raises(ValueError):
        parse_home("1,2")


# ---- heartbeat and modes -----------------------------------------------------------------------------------------
def test_heartbeat_identity_and_px4_modes():
    b = Bench()
    hb = b._out([(None, b.mv.heartbeat(b.now))])[0]
    assert (hb.type, hb.autopilot, hb.mavlink_version) == (M.MAV_TYPE_HEXAROTOR, M.MAV_AUTOPILOT_PX4, 3)
    assert hb.base_mode == 0x1D and hb.custom_mode == 0x03040000 and hb.system_status == M.MAV_STATE_STANDBY
    assert mavutil.mode_string_v10(hb) == "LOITER"
    names = {FlightMode.HOLD: "LOITER", FlightMode.TAKEOFF: "TAKEOFF", FlightMode.MISSION: "MISSION",
             FlightMode.RTL: "RTL", FlightMode.LAND: "LAND", FlightMode.OFFBOARD: "OFFBOARD",
             FlightMode.POSITION: "POSCTL"}
    for mode, name in names.items():
        cm = px4_custom_mode(mode)
        assert mode_from_custom_mode(cm) == mode
        assert mavutil.interpret_px4_mode(0, cm) == name
    assert px4_custom_mode(FlightMode.MISSION) == 0x04040000 and px4_custom_mode(FlightMode.OFFBOARD) == 0x00060000
    r, out = b.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert r == M.MAV_RESULT_ACCEPTED
    hbs = of_type(out, "HEARTBEAT")
    assert len(hbs) == 1 and hbs[0].base_mode == 0x9D and hbs[0].system_status == M.MAV_STATE_ACTIVE


def test_do_set_mode_px4_layout_and_set_mode_message():
    b = Bench()
    r, _ = b.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 4)           # Mission without a mission
    assert r == M.MAV_RESULT_DENIED
    r, _ = b.command(M.MAV_CMD_DO_SET_MODE, 1, 1, 0)           # MANUAL: not implemented
    assert r == M.MAV_RESULT_UNSUPPORTED
    r, _ = b.command(M.MAV_CMD_DO_SET_MODE, 0, 4, 3)           # no CUSTOM_MODE_ENABLED flag
    assert r == M.MAV_RESULT_UNSUPPORTED
    r, _ = b.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0)           # Offboard without setpoints
    assert r == M.MAV_RESULT_DENIED
    b.send(M.MAVLink_set_position_target_local_ned_message(0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0b110111111000,
                                                           0, 0, -2, 0, 0, 0, 0, 0, 0, 0, 0))
    r, out = b.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0)
    assert r == M.MAV_RESULT_ACCEPTED and b.ap.mode == FlightMode.OFFBOARD
    assert of_type(out, "HEARTBEAT")[0].custom_mode == 0x00060000
    # SET_MODE message (QGC's PX4 path): no ACK ever, the heartbeat is the acknowledgement
    out = b.send(M.MAVLink_set_mode_message(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0x03040000))
    assert not of_type(out, "COMMAND_ACK") and b.ap.mode == FlightMode.HOLD
    assert of_type(out, "HEARTBEAT")[0].custom_mode == 0x03040000


# ---- commands ----------------------------------------------------------------------------------------------------
def test_unsupported_commands_and_addressing():
    b = Bench()
    for cmd in (M.MAV_CMD_DO_SET_SERVO, M.MAV_CMD_PREFLIGHT_CALIBRATION, 31000, 65000):
        r, _ = b.command(cmd, 1, 2, 3)
        assert r == M.MAV_RESULT_UNSUPPORTED
    r, _ = b.command(M.MAV_CMD_REQUEST_MESSAGE, 397)          # COMPONENT_INFORMATION: not produced → fast NACK
    assert r == M.MAV_RESULT_UNSUPPORTED
    assert b.send(M.MAVLink_command_long_message(7, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)) == []
    assert b.send(M.MAVLink_command_long_message(1, 5, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)) == []
    assert not b.ap.armed
    # target 0:0 (MAVProxy before it knows the vehicle) is accepted
    out = b.send(M.MAVLink_command_long_message(0, 0, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    assert of_type(out, "COMMAND_ACK")[0].result == M.MAV_RESULT_ACCEPTED and b.ap.armed


def test_duplicate_commands_are_acked_without_reexecution():
    b = Bench()
    args = (0, 0, 0, 0, 47.3979, 8.5457, 500.0)
    r1, out1 = b.command(M.MAV_CMD_DO_SET_HOME, *args)
    assert r1 == M.MAV_RESULT_ACCEPTED and len(of_type(out1, "HOME_POSITION")) == 1
    r2, out2 = b.command(M.MAV_CMD_DO_SET_HOME, *args, confirmation=1)     # a retry: same ACK, not executed
    assert r2 == r1 and not of_type(out2, "HOME_POSITION")
    r3, out3 = b.command(M.MAV_CMD_DO_SET_HOME, *args, confirmation=0)     # a new command: executed again
    assert r3 == r1 and len(of_type(out3, "HOME_POSITION")) == 1
    # arming twice is idempotent too
    assert b.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0] == M.MAV_RESULT_ACCEPTED
    assert b.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, confirmation=1)[0] == M.MAV_RESULT_ACCEPTED
    assert b.mv.counters["commands_duplicate"] == 2


@pytest.mark.parametrize("p7,frame,expect,note", [
    (math.nan, None, 2.5, False),           # MAVSDK-PX4: NaN → MIS_TAKEOFF_ALT
    (498.0, None, 10.0, False),             # QGC-PX4: AMSL (home 488 m)
    (10.0, None, 10.0, True),               # MAVProxy "takeoff 10": relative, with a STATUSTEXT
    (25.0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 25.0, False),
    (518.0, M.MAV_FRAME_GLOBAL_INT, 30.0, False),
])
def test_takeoff_param7_rules(p7, frame, expect, note):
    b = Bench()
    if frame is None:
        r, out = b.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, p7)
    else:
        r, out = b.command_int(M.MAV_CMD_NAV_TAKEOFF, frame, (0, 0, 0, math.nan), 0, 0, p7)
    assert r == M.MAV_RESULT_ACCEPTED and b.ap.mode == FlightMode.TAKEOFF   # accepted while disarmed (QGC)
    assert b.ap.takeoff_altitude == pytest.approx(expect)
    texts = [m.text for m in of_type(out, "STATUSTEXT")]
    assert any("taken as height above home" in t for t in texts) == note


def test_takeoff_then_land_landed_states_and_auto_disarm():
    b = Bench()
    assert b.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 498.0)[0] == 0
    assert b.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0] == 0
    msgs = b.fly(20.0, until=lambda: b.ap.mode == FlightMode.HOLD)
    assert b.ap.mode == FlightMode.HOLD and b.ap.agl == pytest.approx(10.0, abs=0.4)
    states = [m.landed_state for m in of_type(msgs, "EXTENDED_SYS_STATE")]
    assert M.MAV_LANDED_STATE_TAKEOFF in states and states[-1] == M.MAV_LANDED_STATE_IN_AIR
    r, _ = b.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    assert r == M.MAV_RESULT_DENIED and b.ap.armed                             # not in the air
    assert b.command(M.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, 0)[0] == 0
    msgs = b.fly(40.0, until=lambda: not b.ap.armed)
    assert not b.ap.armed and b.ap.mode == FlightMode.HOLD
    states = [m.landed_state for m in of_type(msgs, "EXTENDED_SYS_STATE")]
    assert states[0] == M.MAV_LANDED_STATE_LANDING and states[-1] == M.MAV_LANDED_STATE_ON_GROUND
    assert b.loop.stats[3] < 1.0                                              # touchdown speed, m/s
    assert any("landed" in m.text for m in of_type(msgs, "STATUSTEXT"))


def test_preflight_auto_disarm_is_on_wall_clock():
    b = Bench(COM_DISARM_PRFLT=10.0)
    assert b.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0] == 0
    b.fly(90.0, until=lambda: not b.ap.armed)        # 90 s of sim = 9 s of wall at 10x: still armed
    assert b.ap.armed
    b.fly(20.0, until=lambda: not b.ap.armed)
    assert not b.ap.armed


def test_arming_rules():
    b = Bench()
    assert b.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 4)[0] == M.MAV_RESULT_DENIED
    b.ap.mode = FlightMode.LAND                                        # forced into Land on the ground
    r, out = b.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert r == M.MAV_RESULT_TEMPORARILY_REJECTED and of_type(out, "STATUSTEXT")
    r, _ = b.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196)         # force
    assert r == M.MAV_RESULT_ACCEPTED and b.ap.armed
    b.fly(0.1)
    assert b.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0)[0] == M.MAV_RESULT_ACCEPTED


# ---- telemetry ---------------------------------------------------------------------------------------------------
def test_set_message_interval_rates_and_get_interval():
    b = Bench()
    att = M.MAVLINK_MSG_ID_ATTITUDE
    assert b.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, att, 20000)[0] == M.MAV_RESULT_ACCEPTED     # 50 Hz
    assert b.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_VFR_HUD, -1)[0] == 0       # off
    assert b.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_GPS_RAW_INT, 100000)[0] == 0
    assert b.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 12345, 1000)[0] == M.MAV_RESULT_UNSUPPORTED
    t0 = b.now
    msgs = []
    while b.now - t0 < 10.0:
        msgs += b.tick(0.003)
    n = {k: len(of_type(msgs, k)) for k in ("ATTITUDE", "VFR_HUD", "GPS_RAW_INT", "HEARTBEAT",
                                            "GLOBAL_POSITION_INT")}
    assert abs(n["ATTITUDE"] - 500) <= 2 and n["VFR_HUD"] == 0 and abs(n["GPS_RAW_INT"] - 100) <= 1
    assert abs(n["HEARTBEAT"] - 10) <= 1 and abs(n["GLOBAL_POSITION_INT"] - 100) <= 1
    r, out = b.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, att)
    assert r == 0 and of_type(out, "MESSAGE_INTERVAL")[0].interval_us == 20000
    r, out = b.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_VFR_HUD)
    assert of_type(out, "MESSAGE_INTERVAL")[0].interval_us == -1
    assert b.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_VFR_HUD, 0)[0] == 0        # default
    r, out = b.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_VFR_HUD)
    assert of_type(out, "MESSAGE_INTERVAL")[0].interval_us == 250000


def test_intervals_are_per_link_and_legacy_data_stream():
    b = Bench(n_links=2)
    b.send(M.MAVLink_request_data_stream_message(1, 1, M.MAV_DATA_STREAM_EXTRA1, 2, 1), link=1)
    t0 = b.now
    b.sent.clear()
    while b.now - t0 < 5.0:
        b.tick(0.005)
    att = [(ln, m) for ln, m in b.sent if m.get_type() == "ATTITUDE"]
    assert abs(sum(1 for ln, _ in att if ln == 0) - 100) <= 1      # link 0 keeps 20 Hz
    assert abs(sum(1 for ln, _ in att if ln == 1) - 10) <= 1       # link 1 now 2 Hz


def test_request_message_acks_before_the_message():
    b = Bench()
    r, out = b.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    kinds = [m.get_type() for m in out]
    assert r == 0 and kinds.index("COMMAND_ACK") < kinds.index("AUTOPILOT_VERSION")
    av = of_type(out, "AUTOPILOT_VERSION")[0]
    assert av.capabilities & CAPABILITIES == CAPABILITIES
    for bit in (M.MAV_PROTOCOL_CAPABILITY_MISSION_INT, M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
                M.MAV_PROTOCOL_CAPABILITY_MAVLINK2, M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE):
        assert av.capabilities & bit
    assert av.flight_sw_version == FLIGHT_SW_VERSION == (1 << 24) | (15 << 16) | 0xFF and av.uid != 0
    r, out = b.command(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)
    assert r == 0 and of_type(out, "AUTOPILOT_VERSION")
    r, out = b.command(M.MAV_CMD_GET_HOME_POSITION)
    hp = of_type(out, "HOME_POSITION")[0]
    assert (hp.latitude, hp.longitude, hp.altitude) == (LAT0, LON0, 488000)
    r, out = b.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION)
    assert r == 0 and of_type(out, "HOME_POSITION")


def test_sys_status_health_and_telemetry_content():
    """Every telemetry message, asked for as a GCS does (MAV_CMD_REQUEST_MESSAGE), and what it says at rest."""
    b = Bench()
    b.fly(0.1)

    def requested(mid: int):
        r, out = b.command(M.MAV_CMD_REQUEST_MESSAGE, mid)
        assert r == M.MAV_RESULT_ACCEPTED, mid
        got = [m for m in out if m.get_msgId() == mid]
        assert len(got) == 1, (mid, out)
        return got[0]

    ss = requested(M.MAVLINK_MSG_ID_SYS_STATUS)
    for bit in (M.MAV_SYS_STATUS_SENSOR_3D_GYRO, M.MAV_SYS_STATUS_SENSOR_3D_ACCEL, M.MAV_SYS_STATUS_SENSOR_3D_MAG,
                M.MAV_SYS_STATUS_SENSOR_GPS, M.MAV_SYS_STATUS_PREARM_CHECK):
        assert ss.onboard_control_sensors_present & bit and ss.onboard_control_sensors_health & bit
    assert ss.onboard_control_sensors_health & M.MAV_SYS_STATUS_GEOFENCE
    assert ss.voltage_battery > 15000 and ss.battery_remaining == 100
    for mid in b.mv.rates:
        requested(mid)
    g = requested(M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT)
    assert (g.lat, g.lon, g.alt, g.relative_alt) == (LAT0, LON0, 488000, 0)
    gps = requested(M.MAVLINK_MSG_ID_GPS_RAW_INT)
    assert gps.fix_type >= 3 and gps.satellites_visible >= 6
    act = requested(M.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS)
    assert act.active == 0x3F


def test_timesync_ping_and_ftp_nak():
    b = Bench()
    out = b.send(M.MAVLink_timesync_message(0, 123456789))
    assert out[0].get_type() == "TIMESYNC" and out[0].ts1 == 123456789 and out[0].tc1 == b.clock.time_ns()
    assert b.send(M.MAVLink_timesync_message(5, 6)) == []
    out = b.send(M.MAVLink_ping_message(42, 7, 0, 0))
    assert (out[0].time_usec, out[0].seq, out[0].target_system, out[0].target_component) == (42, 7, *GCS)
    payload = [0] * 251
    payload[0:4] = [9, 0, 0, 4]             # seq 9, session 0, OpenFileRO
    out = b.send(M.MAVLink_file_transfer_protocol_message(0, 1, 1, payload))
    ftp = out[0]
    assert ftp.get_type() == "FILE_TRANSFER_PROTOCOL" and (ftp.target_system, ftp.target_component) == GCS
    assert ftp.payload[0] == 10 and ftp.payload[3] == 129 and ftp.payload[4] == 1 and ftp.payload[5] == 4
    assert ftp.payload[12] == 10            # FileNotFound


def test_parameters_px4_names_and_sim_knobs():
    b = Bench()
    names = b.params.names
    for n in ("MIS_TAKEOFF_ALT", "RTL_RETURN_ALT", "SYS_AUTOSTART", "MAV_SYS_ID", "COM_DISARM_LAND",
              "COM_DL_LOSS_T", "NAV_DLL_ACT", "MPC_XY_VEL_MAX", "SIM_WIND_SPD", "SIM_WIND_DIR", "SIM_WIND_TURB",
              "SIM_SPEEDUP", "SIM_ENGINE_FAIL", "SIM_ENGINE_MUL", "CAL_GYRO0_ID", "RC_MAP_ROLL", "COM_FLTMODE6",
              "BAT1_SOURCE", "RTL_LAND_DELAY", "RTL_DESCEND_ALT", "COM_RC_LOSS_T", "NAV_RCL_ACT",
              "COM_LOW_BAT_ACT", "SYS_AUTOCONFIG", "COM_RC_IN_MODE"):
        assert n in names, n
    assert "_HASH_CHECK" not in names and b.params["SYS_AUTOSTART"] == 6001
    out = b.send(M.MAVLink_param_set_message(1, 1, b"SYS_AUTOSTART", 0.0, M.MAV_PARAM_TYPE_INT32))
    assert of_type(out, "PARAM_VALUE") and b.params["SYS_AUTOSTART"] == 6001          # read-only, answered
    b.send(M.MAVLink_param_set_message(1, 1, b"SIM_WIND_SPD", 4.0, M.MAV_PARAM_TYPE_REAL32))
    b.send(M.MAVLink_param_set_message(1, 1, b"SIM_WIND_DIR", 90.0, M.MAV_PARAM_TYPE_REAL32))
    b.send(M.MAVLink_param_set_message(1, 1, b"SIM_ENGINE_FAIL", np.frombuffer(np.int32(4).tobytes(), "<f4")[0],
                                       M.MAV_PARAM_TYPE_INT32))
    b.fly(0.04)
    assert b.loop.wind.speed == 4.0 and b.loop.wind_mean[1] == pytest.approx(-4.0)
    assert list(b.loop.health) == [1, 1, 0, 1, 1, 1]


# ---- mission executor --------------------------------------------------------------------------------------------
def _hop(dn: float, de: float) -> tuple[int, int]:
    lat, lon, _ = LocalFrame(HOME).to_geo((dn, de, 0))
    return int(round(lat * 1e7)), int(round(lon * 1e7))


def test_mission_on_ground_takes_off_and_runs_do_items_jumps_and_ends_in_hold():
    b = Bench()
    a, c = _hop(4, 0), _hop(4, 4)
    items = [wp(*a, 5.0),                                            # 0 (no takeoff item: implicit takeoff)
             do(M.MAV_CMD_DO_CHANGE_SPEED, 1, 2.0),                  # 1
             wp(*c, 5.0, p=(0.5, 1.0, 0, 90.0)),                     # 2 hold 0.5 s, radius 1, heading 90°
             do(M.MAV_CMD_DO_JUMP, 0, 1),                            # 3 jump to 0 once
             wp(*a, 6.0, cmd=M.MAV_CMD_NAV_LOITER_TIME, p=(1.0, 0, 0, math.nan)),   # 4
             MissionItem(0, M.MAV_FRAME_MISSION, M.MAV_CMD_NAV_DELAY, 0, 1, 1.0, 0, 0, 0, 0, 0, 0.0),  # 5
             do(M.MAV_CMD_DO_SET_HOME, 1)]                           # 6
    assert b.upload(items) == M.MAV_MISSION_ACCEPTED
    assert b.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0] == 0
    r, out = b.command(M.MAV_CMD_MISSION_START, 0, 0)
    assert r == 0
    msgs = out + b.fly(120.0, until=lambda: b.ap.mission_state == M.MISSION_STATE_COMPLETE)
    reached = [m.seq for m in of_type(msgs, "MISSION_ITEM_REACHED")]
    assert reached == [0, 1, 2, 3, 0, 1, 2, 3, 4, 5, 6]
    assert b.ap.mode == FlightMode.HOLD and b.ap.airborne
    assert b.loop.cmd[CL.C_VMAX_H] == pytest.approx(2.0)              # DO_CHANGE_SPEED applied
    assert math.degrees(b.loop.cmd[CL.C_YAW]) == pytest.approx(90.0)  # heading of item 2 kept (NaN = keep)
    hp = of_type(msgs, "HOME_POSITION")[-1]
    assert hp.altitude == pytest.approx(494000, abs=500)              # DO_SET_HOME at 6 m
    mc = of_type(msgs, "MISSION_CURRENT")[-1]
    assert mc.mission_state == M.MISSION_STATE_COMPLETE and mc.seq == 6 and mc.total == 7


def test_qgc_start_mission_flow_mission_mode_then_arm():
    b = Bench()
    a = _hop(3, 0)
    assert b.upload([wp(*a, 3.0)]) == 0
    out = b.send(M.MAVLink_set_mode_message(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0x04040000))   # QGC: mode ...
    assert b.ap.mode == FlightMode.MISSION and not of_type(out, "COMMAND_ACK")
    b.fly(1.0)
    assert not b.ap.airborne and b.ap.mission_state == M.MISSION_STATE_NOT_STARTED       # waits for the arm
    assert b.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0] == 0                         # ... then arm
    msgs = b.fly(40.0, until=lambda: b.ap.mission_state == M.MISSION_STATE_COMPLETE)
    assert [m.seq for m in of_type(msgs, "MISSION_ITEM_REACHED")] == [0] and b.ap.airborne
    assert b.ap.mode == FlightMode.HOLD and b.ap.agl == pytest.approx(3.0, abs=0.5)


def test_set_current_and_pause_resume():
    b = Bench()
    a, c = _hop(6, 0), _hop(6, 6)
    assert b.upload([wp(*a, 4.0, cmd=M.MAV_CMD_NAV_TAKEOFF), wp(*a, 4.0), wp(*c, 4.0)]) == 0
    out = b.send(M.MAVLink_mission_set_current_message(1, 1, 2))
    assert of_type(out, "MISSION_CURRENT")[0].seq == 2 and b.ap.current_seq == 2
    r, out = b.command(M.MAV_CMD_DO_SET_MISSION_CURRENT, 9)
    assert r == M.MAV_RESULT_FAILED
    assert b.command(M.MAV_CMD_DO_SET_MISSION_CURRENT, 0)[0] == 0
    assert b.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0] == 0
    assert b.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 4)[0] == 0
    b.fly(30.0, until=lambda: b.ap.current_seq == 1)
    assert b.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 3)[0] == 0                   # pause (Hold)
    assert b.ap.mission_state == M.MISSION_STATE_PAUSED
    assert b.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 4)[0] == 0                   # resume
    msgs = b.fly(60.0, until=lambda: b.ap.mission_state == M.MISSION_STATE_COMPLETE)
    assert [m.seq for m in of_type(msgs, "MISSION_ITEM_REACHED")] == [1, 2]


def test_rtl_climbs_returns_lands_and_disarms():
    b = Bench(RTL_RETURN_ALT=8.0)
    assert b.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 5.0)[0] == 0
    assert b.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0] == 0
    b.fly(20.0, until=lambda: b.ap.mode == FlightMode.HOLD)
    lat, lon = _hop(8, -6)
    r, _ = b.command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                         (-1, 1, 0, math.nan), lat, lon, 5.0)
    assert r == 0
    b.fly(20.0)
    assert np.allclose(b.ap.state.pos_ned, [8, -6, -5], atol=0.3)
    assert b.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)[0] == 0
    peak = 0.0
    for _ in range(100):
        b.fly(1.0)
        peak = max(peak, b.ap.agl)
        if not b.ap.armed:
            break
    assert not b.ap.armed and peak == pytest.approx(8.0, abs=0.6)
    assert np.linalg.norm(b.ap.state.pos_ned[:2]) < 1.0


# ---- offboard and failsafes --------------------------------------------------------------------------------------
def _offboard_bench():
    b = Bench()
    assert b.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 4.0)[0] == 0
    assert b.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0] == 0
    b.fly(20.0, until=lambda: b.ap.mode == FlightMode.HOLD)
    pos_only = 0b110111111000

    def stream(s, x, y, z, roll=None):
        for _ in range(int(round(s / 0.1))):
            b.send(M.MAVLink_set_position_target_local_ned_message(0, 1, 1, M.MAV_FRAME_LOCAL_NED, pos_only,
                                                                   x, y, z, 0, 0, 0, 0, 0, 0, 0, 0))
            if roll is not None:
                q = [math.cos(roll / 2), math.sin(roll / 2), 0.0, 0.0]
                b.send(M.MAVLink_set_attitude_target_message(0, 1, 1, 0b01000111, q, 0, 0, 0, 0.5))
            b.fly(1.0)   # 1 s sim = 0.1 s wall: setpoints at 10 Hz of wall time
    return b, stream


def test_offboard_setpoints_attitude_override_and_setpoint_loss():
    b, stream = _offboard_bench()
    stream(0.3, 0, 0, -4)
    assert b.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0)[0] == 0
    stream(0.5, 3, 2, -5)
    assert list(b.loop.cmd[CL.C_POS:CL.C_POS + 3]) == [3, 2, -5] and b.loop.cmd[CL.C_MODE_XY] == 0
    assert b.ap.state.pos_ned[0] > 0.5                                            # it goes there
    b.send(M.MAVLink_set_position_target_local_ned_message(0, 1, 1, M.MAV_FRAME_LOCAL_OFFSET_NED, 0b110111111000,
                                                           1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0))
    assert b.loop.cmd[CL.C_POS] == pytest.approx(b.ap.state.pos_ned[0] + 1)     # offset from where it is
    # velocity target in BODY_NED (rotated by the heading), z held: per-axis type_mask
    b.send(M.MAVLink_set_position_target_local_ned_message(0, 1, 1, M.MAV_FRAME_BODY_NED, 0b110111000111,
                                                           0, 0, 0, 1.0, 0.0, 0.0, 0, 0, 0, 0, 0))
    assert b.loop.cmd[CL.C_MODE_XY] == 1 and b.loop.cmd[CL.C_VEL] == pytest.approx(math.cos(b.ap.state.yaw))
    stream(0.5, 3, 2, -5)
    stream(1.0, 3, 2, -5, roll=math.radians(6))                                   # roll held by attitude target
    assert b.loop.cmd[CL.C_ATT_OVR] == 1 and b.loop.cmd[CL.C_ROLL] == pytest.approx(math.radians(6))
    assert math.degrees(b.ap.state.roll) == pytest.approx(6, abs=1.0)
    msgs = b.fly(20.0, until=lambda: b.ap.mode == FlightMode.HOLD)                 # setpoints stop
    assert b.ap.mode == FlightMode.HOLD and any("lost" in m.text for m in of_type(msgs, "STATUSTEXT"))
    assert b.loop.cmd[CL.C_ATT_OVR] == 0                                           # attitude released


def test_offboard_step_settles_and_roll_override_holds_position():
    # (a reference accelerating at 2 m/s^2, beyond the lateral force, makes the vehicle bank in every manoeuvre and
    # can end in a limit cycle; the reference keeps m a inside the force, 1 m/s^2)
    b, stream = _offboard_bench()
    stream(0.3, 0, 0, -4)
    assert b.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0)[0] == 0
    stream(2.0, 3, 2, -4)
    assert np.allclose(b.ap.state.pos_ned, [3, 2, -4], atol=0.3)
    stream(1.0, 3, 2, -4, roll=math.radians(6))
    assert np.allclose(b.ap.state.pos_ned, [3, 2, -4], atol=0.5)


def test_gcs_link_loss_failsafe_is_off_by_default_and_triggers_when_enabled():
    for act, expect in ((0, FlightMode.HOLD), (2, FlightMode.RTL)):
        b = Bench(NAV_DLL_ACT=act, COM_DL_LOSS_T=3)
        b.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
        assert b.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 4.0)[0] == 0
        assert b.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0] == 0
        msgs = b.fly(50.0)                                                         # 5 s wall without heartbeat
        assert b.ap.mode == expect, act
        assert any("GCS connection lost" in m.text for m in of_type(msgs, "STATUSTEXT")) == (act != 0)


# ---- command line → daemon configuration ------------------------------------------------------------------------
def test_run_command_line_ports_instance_home_and_errors(tmp_path):
    from fahex_sitl.cli import build_parser, main
    from fahex_sitl.config import ConfigError
    from fahex_sitl.sitl.process.daemon import SitlDaemon
    from fahex_sitl.sitl.process.run_args import config_from_args

    p = build_parser()
    cfg = config_from_args(p.parse_args(["run", "--instance", "3", "--home=-35.363261,149.165230,584,90",
                                         "--out", "127.0.0.1:9999", "--listen", "20999", "--param",
                                         "RTL_RETURN_ALT=12", "--speedup", "0"]))
    links = {lc.name: (lc.bind, lc.remote) for lc in cfg.links}
    assert links["gcs"] == (("0.0.0.0", 18573), ("127.0.0.1", 14550))      # PX4: 18570+N -> 14550
    assert links["api"] == (("0.0.0.0", 14583), ("127.0.0.1", 14543))      # PX4: 14580+N -> 14540+N
    assert links["out0"] == (("0.0.0.0", 0), ("127.0.0.1", 9999))
    assert links["listen0"] == (("0.0.0.0", 20999), None)
    assert cfg.sysid == 4 and cfg.home.yaw_deg == 90 and cfg.speedup == 0
    assert cfg.params == (("RTL_RETURN_ALT", 12.0),)
    assert not any(lc.trusted for lc in cfg.links)
    cfg = config_from_args(p.parse_args(["run", "--listen", "20999", "--signing-setup-link", "listen0"]))
    assert [lc.name for lc in cfg.links if lc.trusted] == ["listen0"]
    with pytest.raises(ConfigError, match="no such link"):
        config_from_args(p.parse_args(["run", "--signing-setup-link", "listen0"]))
    for bad in (["--instance", "300"], ["--speedup", "-1"], ["--home", "91,0,0"], ["--out", "host:notaport"],
                ["--param", "RTL_RETURN_ALT"], ["--no-gcs", "--no-api"]):
        with pytest.raises(ConfigError):
            config_from_args(p.parse_args(["run", *bad]))
    wpl = tmp_path / "bad.waypoints"
    wpl.write_text("QGC WPL 110\n0\t1\t3\t16\t0\t0\t0\t0\t95.0\t8.5\t10\t1\n")
    assert main(["run", "--no-gcs", "--no-api", "--listen", "127.0.0.1:0", "--mission", str(wpl)]) == 2
    # a daemon built (not run) from such a configuration: identity, start heading, parameters
    args = ["run", "--instance", "3", "--no-gcs", "--no-api", "--listen", "127.0.0.1:0",
            "--home=-35.363261,149.165230,584,90", "--param", "RTL_RETURN_ALT=12", "--mission",
            str(ROOT_MISSIONS / "square.plan"), "--quiet"]
    d = SitlDaemon(config_from_args(p.parse_args(args)))
    try:
        assert d.mav.sysid == 4 and d.params["MAV_SYS_ID"] == 4 and d.params["RTL_RETURN_ALT"] == 12.0
        assert math.degrees(d.autopilot.state.yaw) == pytest.approx(90.0)
        assert len(d.mav.mission_server.mission) == 6 and d.autopilot.mission_state == M.MISSION_STATE_NOT_STARTED
        assert d.frame.origin.alt_m == 584
    finally:
        for ln in d.links:
            ln.close()
