"""Flight logs in one process: the ULog writer read back by pyulog, a flown arm → disarm logged by the
:class:`FlightLogger`, and the LOG_* protocol (:class:`LogServer`) listing, downloading and erasing it."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from fahex_sitl.control import layout as CL
from fahex_sitl.logging.flight_log import TOPICS, FlightLogger, log_path_for
from fahex_sitl.logging.ulog import ULogWriter
from fahex_sitl.mavlink.log_server import LOG_DATA_LEN, LogServer, list_logs
from fahex_sitl.model.vehicle import default_vehicle
from fahex_sitl.sim import ClosedLoop
from fahex_sitl.sitl.autopilot.geo import DEFAULT_HOME, LocalFrame
from fahex_sitl.sitl.vehicle.params import build_param_store
from fahex_sitl.sitl.autopilot import Autopilot
from sitl_helpers import test_controllers

pyulog = pytest.importorskip("pyulog")

UNIX0 = 1.7e9 + 3723.0     # 2023-11-14 23:15:23 UTC, a fake UTC clock


def test_ulog_writer_round_trip(tmp_path):
    path = tmp_path / "x.ulg"
    w = ULogWriter(path, 1000)
    t = w.add_topic("vehicle_attitude", [("uint64_t", "timestamp"), ("float[4]", "q"), ("bool", "ok"),
                                         ("char[4]", "tag"), ("double", "lat")])
    w.add_info("sys_name", "PX4")
    w.add_info("time_ref_utc", -3600, "int32_t")
    w.add_param("MIS_TAKEOFF_ALT", 2.5, is_int=False)
    w.add_param("SYS_AUTOSTART", 6001, is_int=True)
    for i in range(20):
        w.write(t, [1000 + 1000 * i, 1.0, 0.0, 0.0, float(i), i % 2 == 0, b"ab", 47.0 + 1e-9 * i])
    w.log("WARNING", "low battery", 5000)
    with pytest.raises(RuntimeError, match="definitions"):
        w.add_param("LATE", 1, is_int=True)
    w.close()
    u = pyulog.ULog(str(path))
    d = u.get_dataset("vehicle_attitude").data
    assert u.start_timestamp == 1000 and u.last_timestamp == 20000
    assert list(d["q[3]"]) == [float(i) for i in range(20)] and list(d["ok"][:3]) == [1, 0, 1]
    assert d["lat"][19] == 47.0 + 1e-9 * 19      # double precision survives
    assert u.msg_info_dict["sys_name"] == "PX4" and u.msg_info_dict["time_ref_utc"] == -3600
    assert u.initial_parameters == {"MIS_TAKEOFF_ALT": 2.5, "SYS_AUTOSTART": 6001}
    [m] = u.logged_messages
    assert (m.timestamp, m.message, m.log_level_str()) == (5000, "low battery", "WARNING")


def test_topic_records_pack_many_samples_as_write_packs_one(tmp_path):
    # the logger packs its samples in blocks (Topic.records); the bytes must be those of one write per sample
    fields = [("uint64_t", "timestamp"), ("float[3]", "xyz"), ("bool", "ok"), ("uint8_t", "n"), ("double", "lat")]
    one, block = ULogWriter(tmp_path / "one.ulg", 0), ULogWriter(tmp_path / "block.ulg", 0)
    t1, t2 = one.add_topic("t", fields), block.add_topic("t", fields)
    rows = [(1000 * i, 0.1 * i, -2.5, 1e-7 * i, i % 3 == 0, i, 47.0 + 1e-9 * i) for i in range(7)]
    for r in rows:
        one.write(t1, r)
    a = np.array(rows, dtype=np.float64)
    block.write_raw(t2.records([a[:, 0], a[:, 1:4], a[:, 4] > 0.5, a[:, 5], a[:, 6]]).tobytes())
    one.close()
    block.close()
    assert (tmp_path / "one.ulg").read_bytes() == (tmp_path / "block.ulg").read_bytes()


def _data_timestamps(path) -> list[tuple[str, int]]:
    """(kind, timestamp) of every D and L message, in file order (the ULog layout: uint16 size, uint8 type)."""
    raw = path.read_bytes()
    i, out = 16, []
    while i + 3 <= len(raw):
        size, kind = struct.unpack_from("<HB", raw, i)
        body = raw[i + 3:i + 3 + size]
        if kind == ord("D"):
            out.append(("D", struct.unpack_from("<Q", body, 2)[0]))
        elif kind == ord("L"):
            out.append(("L", struct.unpack_from("<Q", body, 1)[0]))
        i += 3 + size
    return out


@pytest.mark.parametrize("fields, match", [
    ([("float", "x")], "first field"),
    ([("uint64_t", "timestamp"), ("float16", "x")], "unknown field type"),
    ([("uint64_t", "timestamp"), ("float[0]", "x")], "array length"),
])
def test_ulog_writer_refuses_bad_formats(tmp_path, fields, match):
    w = ULogWriter(tmp_path / "bad.ulg", 0)
    with pytest.raises(ValueError, match=match):
        w.add_topic("t", fields)
    w.close()


class _Vehicle:
    """A real closed loop and autopilot with a flight logger, advanced by hand (autopilot updates every 20 ms)."""

    def __init__(self, log_dir, loop: ClosedLoop | None = None):
        v = default_vehicle() if loop is None else loop.vehicle
        self.loop = ClosedLoop(v, test_controllers(v)) if loop is None else loop
        self.params = build_param_store(v, sysid=1, speedup=10.0, control_hz=500, physics_hz=1000)
        self.ap = Autopilot(self.loop, self.params, LocalFrame(DEFAULT_HOME))
        self.unix = UNIX0
        self.log = FlightLogger(self.ap, self.params, log_dir, unix_time=lambda: self.unix, sw_version=7)
        self.wall = 0.0

    def fly(self, sim_s: float, until=None) -> None:
        for _ in range(int(round(sim_s / 0.02))):
            self.loop.advance_ticks(10)
            self.wall += 0.002
            self.ap.update(self.loop.t, self.wall)
            self.log.update(self.loop.t)
            if until is not None and until():
                return


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    """One flight: 1 s on the ground, arm, takeoff to 2.5 m, land, auto-disarm; then a second, short arming."""
    log_dir = tmp_path_factory.mktemp("logs")
    v = _Vehicle(log_dir)
    v.fly(1.0)
    assert v.ap.arm().ok
    t_arm = v.loop.t
    assert v.ap.takeoff(2.5).ok
    v.fly(8.0, until=lambda: -v.ap.state.pos_ned[2] > 2.3)
    v.fly(1.0)
    assert v.ap.land().ok
    v.fly(20.0, until=lambda: not v.ap.armed)
    assert not v.ap.armed
    t_disarm = v.loop.t
    v.fly(0.5)
    first = v.log.finished[-1]
    v.unix += 60.0
    assert v.ap.arm().ok
    v.fly(0.4)
    assert v.ap.disarm().ok
    v.fly(0.1)
    return v, first, t_arm, t_disarm


def test_records_and_log_strings_are_in_time_order_in_the_file(flown):
    # samples are packed in blocks, topic by topic; the file still holds them in the order they were taken
    v, first, _t_arm, _t_disarm = flown
    stamps = _data_timestamps(first)
    assert sum(k == "D" for k, _ in stamps) > 1000 and any(k == "L" for k, _ in stamps)
    ts = [t for _, t in stamps]
    assert all(a <= b for a, b in zip(ts, ts[1:]))


def test_a_flight_writes_one_ulog_per_arming(flown):
    v, first, t_arm, t_disarm = flown
    assert [p.name for p in v.log.finished] == ["23_15_23.ulg", "23_16_23.ulg"]
    assert first.parent.name == "2023-11-14" and not v.log.active
    u = pyulog.ULog(str(first))
    names = {d.name for d in u.data_list}
    assert names == set(TOPICS)
    # the log spans the armed period (one autopilot update, 20 ms, either side)
    assert u.start_timestamp * 1e-6 == pytest.approx(t_arm, abs=0.021)
    assert u.last_timestamp * 1e-6 == pytest.approx(t_disarm, abs=0.021)
    lpos = u.get_dataset("vehicle_local_position").data
    assert -lpos["z"].min() > 2.3 and abs(lpos["z"][-1]) < 0.2           # took off and landed
    dt = np.diff(u.get_dataset("vehicle_attitude").data["timestamp"]) * 1e-6
    # 50 ms asked, sampled on the 20 ms update grid: 40 or 60 ms apart, 50 ms on average (1 µs rounding)
    assert np.all((np.abs(dt - 0.04) < 2e-6) | (np.abs(dt - 0.06) < 2e-6))
    assert dt.mean() == pytest.approx(0.05, abs=0.002)
    motors = u.get_dataset("actuator_motors").data
    f_max = v.loop.vehicle.f_max
    hover = v.loop.vehicle.mass * 9.81 / (6 * f_max)      # each rotor's share of the weight
    assert 0.9 * hover < motors["control[0]"].max() <= 1.0 and math.isnan(motors["control[6]"][0])
    rot = u.get_dataset("rotor_status").data
    assert np.allclose(rot["thrust_n[2]"] / f_max, u.get_dataset("actuator_motors").data["control[2]"],
                       atol=1e-6)   # float32 of the same number
    status = u.get_dataset("vehicle_status").data
    assert set(status["nav_state"]) >= {17, 18} and status["arming_state"][0] == 2   # takeoff, land; armed
    sp = u.get_dataset("vehicle_local_position_setpoint").data
    assert sp["z"].min() == pytest.approx(-2.5, abs=0.05)
    assert u.get_dataset("payload_status").data["attached"].max() == 0     # flown without the payload
    assert u.initial_parameters["MIS_TAKEOFF_ALT"] == pytest.approx(2.5)
    assert u.msg_info_dict["sys_name"] == "PX4" and u.msg_info_dict["ver_sw_release"] == 7
    gps = u.get_dataset("vehicle_gps_position").data
    assert gps["time_utc_usec"][0] * 1e-6 == pytest.approx(UNIX0, abs=0.05)

    # loaded as PX4 Flight Review loads a log (its topic filter, string errors ignored) and read as it reads them
    fr = pyulog.ULog(str(first), ["vehicle_gps_position", "vehicle_local_position", "vehicle_attitude",
                                  "vehicle_attitude_setpoint", "vehicle_status", "actuator_motors",
                                  "vehicle_thrust_setpoint", "battery_status"], disable_str_exceptions=True)
    assert fr.msg_info_dict["ver_data_format"] >= 2         # Flight Review then reads latitude_deg, not lat
    g = fr.get_dataset("vehicle_gps_position").data
    assert g["latitude_deg"][0] == pytest.approx(DEFAULT_HOME.lat_deg, abs=1e-6)
    assert g["altitude_msl_m"][0] == pytest.approx(DEFAULT_HOME.alt_m, abs=0.5)
    modes = [m for _t, m in fr.get_dataset("vehicle_status").list_value_changes("nav_state")]
    assert modes[:3] == [17, 4, 18]       # Takeoff, Hold (takeoff done), Land: Flight Review's mode bar


def test_sdlog_mode_off_writes_nothing(tmp_path):
    v = _Vehicle(tmp_path)
    assert v.params.set("SDLOG_MODE", -1).ok
    assert v.ap.arm().ok
    v.fly(0.2)
    assert v.ap.disarm().ok
    v.fly(0.1)
    assert v.log.finished == [] and list(tmp_path.iterdir()) == []


def test_log_names_do_not_collide(tmp_path):
    p = log_path_for(tmp_path, UNIX0)
    p.parent.mkdir(parents=True)
    p.write_bytes(b"")
    assert log_path_for(tmp_path, UNIX0).name == "23_15_23_1.ulg"


def _msg(m, src=(245, 190)):
    """A message as if received (its source set)."""
    mav = M.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
    return mav.parse_char(m.pack(mav))


def _pump(srv: LogServer, t0: float, seconds: float = 5.0) -> list:
    out, t = [], t0
    while srv.busy() and t < t0 + seconds:
        t += 0.005
        out += srv.tick(t)
    return out


def test_log_protocol_lists_downloads_and_erases(flown, tmp_path):
    v, first, *_ = flown
    srv = LogServer(first.parent.parent, active=lambda: None)
    srv.handle(_msg(M.MAVLink_log_request_list_message(1, 1, 0, 0xFFFF)), 0.0)
    entries = _pump(srv, 0.0)
    assert [(e.id, e.num_logs, e.last_log_num) for e in entries] == [(0, 2, 1), (1, 2, 1)]
    assert entries[0].size == first.stat().st_size and entries[0].time_utc == int(UNIX0)
    # a whole log in one request, then a middle part, as MAVSDK asks for it chunk by chunk
    srv.handle(_msg(M.MAVLink_log_request_data_message(1, 1, 0, 0, 0xFFFFFFFF)), 1.0)
    data = _pump(srv, 1.0, 60.0)
    blob = b"".join(bytes(d.data[:d.count]) for d in data)
    assert blob == first.read_bytes()
    assert all(d.count == LOG_DATA_LEN for d in data[:-1]) and [d.ofs for d in data[:3]] == [0, 90, 180]
    srv.handle(_msg(M.MAVLink_log_request_data_message(1, 1, 0, 900, 200)), 70.0)
    part = _pump(srv, 70.0)
    assert [(d.ofs, d.count) for d in part] == [(900, 90), (990, 90), (1080, 20)]
    srv.handle(_msg(M.MAVLink_log_request_data_message(1, 1, 0, 10 ** 9, 90)), 80.0)
    [end] = _pump(srv, 80.0)
    assert end.count == 0                 # past the end: an empty LOG_DATA
    srv.handle(_msg(M.MAVLink_log_request_data_message(1, 1, 7, 0, 90)), 90.0)
    assert _pump(srv, 90.0) == [] and srv.counters["log_data_bad_id"] == 1   # unknown id: ignored, as PX4
    srv.handle(_msg(M.MAVLink_log_request_end_message(1, 1)), 91.0)
    assert not srv.busy()
    # erase keeps the log being written; with no log left the list is one entry with num_logs 0
    import shutil

    root = tmp_path / "copy"
    shutil.copytree(first.parent.parent, root)
    active = list_logs(root)[1]
    srv = LogServer(root, active=lambda: active)
    srv.handle(_msg(M.MAVLink_log_erase_message(1, 1)), 0.0)
    assert list_logs(root) == [active]
    srv = LogServer(root)
    srv.handle(_msg(M.MAVLink_log_erase_message(1, 1)), 0.0)
    assert list_logs(root) == [] and list(root.iterdir()) == []
    srv.handle(_msg(M.MAVLink_log_request_list_message(1, 1, 0, 0xFFFF)), 1.0)
    [e] = _pump(srv, 1.0)
    assert (e.id, e.num_logs) == (0, 0)


def test_the_vehicle_serves_logs_and_ftp_on_the_link_asked(flown):
    """MavlinkVehicle with the daemon's file services: LOG_* and FTP answered on the link they came on, the FTP root
    with the parameter file and the mission as a plan (read back by the mission-file parser), FTP in
    AUTOPILOT_VERSION."""
    from fahex_sitl.mavlink.ftp_server import OP
    from fahex_sitl.mission.files import parse_plan
    from fahex_sitl.mission.items import Mission, MissionItem
    from fahex_sitl.sitl.vehicle.clock import BootClock
    from fahex_sitl.sitl.vehicle.mavlink_vehicle import MavlinkVehicle
    from fahex_sitl.sitl.process.stack import file_services

    v, first, *_ = flown
    wall = [100.0]
    clock = BootClock(source=lambda: wall[0])
    mav = MavlinkVehicle(v.ap, v.params, clock, sysid=1, n_links=2)
    logger, mav.file_services = file_services(v.ap, v.params, first.parent.parent, sysid=1)
    item = MissionItem(0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0.0, 2.0, 0.0,
                       math.nan, DEFAULT_HOME.lat_e7 + 1000, DEFAULT_HOME.lon_e7, 12.0)
    assert mav.preload(Mission.from_items([item]))[0]
    assert mav.autopilot_version(0.0).capabilities & M.MAV_PROTOCOL_CAPABILITY_FTP

    def ftp(opcode, data=b"", seq=5, offset=0):
        payload = struct.pack("<HBBBBBBI", seq, 0, OP[opcode], len(data), 0, 0, 0, offset) + data.ljust(239, b"\0")
        outs = mav.handle(_msg(M.MAVLink_file_transfer_protocol_message(0, 1, 1, list(payload))), clock.now(), 1)
        [(link, reply)] = [(ln, m) for ln, m in outs if m.get_type() == "FILE_TRANSFER_PROTOCOL"]
        assert link == 1 and (reply.target_system, reply.target_component) == (245, 190)
        r = bytes(reply.payload)
        return r[3], r[12:12 + r[4]]

    def fetch(path: bytes) -> bytes:
        op, size = ftp("OpenFileRO", path)
        assert op == OP["ACK"], path
        blob = b""
        while len(blob) < struct.unpack("<I", size)[0]:
            blob += ftp("ReadFile", offset=len(blob))[1]
        assert ftp("TerminateSession")[0] == OP["ACK"]
        return blob

    op, listing = ftp("ListDirectory", b"/")
    names = [e.split(b"\t")[0] for e in listing.split(b"\0") if e]
    assert op == OP["ACK"] and names == [b"Dlog", b"Fmission.plan", b"Fparameters.params"]
    plan, _home = parse_plan(fetch(b"/mission.plan").decode())
    assert len(plan) == 1 and plan[0].x == DEFAULT_HOME.lat_e7 + 1000 and plan[0].z == pytest.approx(12.0)
    params = fetch(b"/fs/microsd/parameters.params").decode()
    assert "1\t1\tSDLOG_MODE\t0\t6" in params and "\tMIS_TAKEOFF_ALT\t2.5" in params
    assert fetch(b"/log/" + first.parent.name.encode() + b"/" + first.name.encode()) == first.read_bytes()
    # the log protocol on link 0: entries come from the protocol timer, on that link only
    assert mav.handle(_msg(M.MAVLink_log_request_list_message(1, 1, 0, 0xFFFF)), clock.now(), 0) == []
    entries = []
    for _ in range(20):
        wall[0] += 0.01
        entries += [(ln, m) for ln, m in mav.tick(clock.now()) if m.get_type() == "LOG_ENTRY"]
    assert [(ln, m.id, m.num_logs) for ln, m in entries] == [(0, 0, 2), (0, 1, 2)]
    assert mav.next_due() >= clock.now()     # nothing streams any more: no busy timer


def test_payload_status_reports_the_cable_payload(tmp_path):
    """With the paper's cable payload hanging still under a hovering vehicle: the winch's cable length, the tension of
    the hanging mass and the payload's position, in a log pyulog reads."""
    from fahex_sitl.model import layout as L
    from fahex_sitl.model.params import WinchProfile, initial_state

    v = default_vehicle()
    y0 = initial_state(pos_ned=(0.0, 0.0, -5.0))
    loop = ClosedLoop(v, test_controllers(v), payload=True, winch=WinchProfile(1.0, 2.0, 0.2, 1.0), ground=False,
                      state=y0)
    loop.cmd[CL.C_POS:CL.C_POS + 3] = y0[L.POS]
    loop.arm(True)
    loop.advance(2.0)            # the pay-out (0.2 s .. 1.2 s) is over, the payload hangs still
    vehicle = _Vehicle(tmp_path, loop=loop)   # its autopilot senses the hovering, armed vehicle
    vehicle.log.update(loop.t)   # armed: the log opens and takes its first sample
    vehicle.log.close()
    (path,) = vehicle.log.finished
    d = pyulog.ULog(str(path)).get_dataset("payload_status").data
    m_payload = float(loop.p[L.P_PAY_M])
    assert d["attached"][0] == 1 and d["cable_length_m"][0] == pytest.approx(2.0)
    assert d["tension_n"][0] == pytest.approx(m_payload * 9.81, rel=0.01)   # hanging still: m g (measured 0.04 %)
    assert d["cable_direction[2]"][0] == pytest.approx(1.0, abs=1e-6)       # straight down
    assert d["payload_position[2]"][0] == pytest.approx(loop.y[2] + 2.0, abs=1e-4)


def test_a_log_that_cannot_be_written_stops_logging_not_the_vehicle(tmp_path):
    blocker = tmp_path / "not_a_dir"
    blocker.write_text("")
    lines = []
    v = _Vehicle(blocker)
    v.log.announce = lines.append
    assert v.ap.arm().ok
    v.fly(0.2)
    assert v.ap.armed and v.log.errors == 1 and not v.log.active and v.log.finished == []
    assert lines and lines[0].startswith("[logger] cannot write the log")


def test_the_log_is_complete_before_the_disarm_is_sent(tmp_path):
    """The daemon hands the logger what it is about to send: the disarm's messages go into the log and the log is
    closed (its size final) before any client hears of the disarm and asks for the list."""
    from fahex_sitl.sitl.vehicle.clock import BootClock
    from fahex_sitl.sitl.vehicle.mavlink_vehicle import MavlinkVehicle

    v = _Vehicle(tmp_path)
    mav = MavlinkVehicle(v.ap, v.params, BootClock(source=lambda: v.wall), sysid=1)
    v.fly(0.1)
    mav.handle(_msg(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)),
               v.wall, 0)
    v.log.before_send(mav.take_announcements(), v.loop.t)
    v.fly(0.3)
    assert v.log.active
    outs = mav.handle(_msg(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0,
                                                          0)), v.wall, 0)
    assert any(m.get_type() == "HEARTBEAT" for _ln, m in outs)     # the disarm's broadcast, about to go out
    v.log.before_send(mav.take_announcements(), v.loop.t)
    assert not v.log.active
    [path] = v.log.finished
    size = path.stat().st_size
    v.fly(0.2)
    assert path.stat().st_size == size
    u = pyulog.ULog(str(path))
    texts = [m.message for m in u.logged_messages]
    assert "Armed" in texts and "Disarmed" in texts        # both, though each was said before/after the log's life
    assert u.get_dataset("vehicle_status").data["arming_state"][-1] == 1      # the last record: disarmed
