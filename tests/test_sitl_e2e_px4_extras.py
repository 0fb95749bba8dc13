"""End to end on one vehicle flying the Sect. 5.1 payload (``--payload``): the telemetry streams served on request,
the winch component (compid 169), geofence uploads and MISSION_CURRENT (docs/mavlink.md), with MAVSDK-Python 4.x's
plugins (telemetry IMU, geofence, winch) and raw pymavlink where MAVSDK has no plugin."""

from __future__ import annotations

import asyncio
import math
import time

import pytest

from fahex_sitl import testing
from sitl_helpers import command, connect, mavlink as C, mavsdk_autopilot, wait_heartbeat, wait_msg, warm_numba_cache

pytestmark = pytest.mark.slow
mavsdk = pytest.importorskip("mavsdk")

G = 9.80665
LAT0, LON0 = 47.397742, 8.545594


@pytest.fixture(scope="module")
def vehicle(tmp_path_factory):
    warm_numba_cache()
    v = testing.Sitl(speedup=5, sysid=1, workdir=tmp_path_factory.mktemp("px4_extras"), extra_args=("--payload",))
    v.start()
    yield v
    v.stop()


async def _first(gen, timeout=10.0):
    async def take():
        async for x in gen:
            return x
    return await asyncio.wait_for(take(), timeout)


async def _mavsdk_session(url: str) -> dict:
    from mavsdk.asyncio.plugins.geofence import GeofenceAsync
    from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
    from mavsdk.plugins.mission_raw import MissionItem as RawItem
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
    from mavsdk.asyncio.plugins.winch import WinchAsync
    from mavsdk.plugins.geofence import Circle, FenceType, GeofenceData, Point, Polygon

    out: dict = {}
    async with mavsdk_autopilot(url) as system:
        tel, fence, winch = TelemetryAsync(system), GeofenceAsync(system), WinchAsync(system)
        # telemetry IMU: HIGHRES_IMU, SCALED_IMU and RAW_IMU, each asked for with SET_MESSAGE_INTERVAL
        await tel.set_rate_imu(20.0)
        await tel.set_rate_scaled_imu(10.0)
        await tel.set_rate_raw_imu(10.0)
        out["imu"] = await _first(tel.subscribe_imu())
        out["scaled_imu"] = await _first(tel.subscribe_scaled_imu())
        out["raw_imu"] = await _first(tel.subscribe_raw_imu())
        # geofence plugin: a polygon and a circle (MAVSDK itself refuses a zero radius: INVALID_ARGUMENT, not sent)
        d = 0.0005
        square = [Point(LAT0 - d, LON0 - d), Point(LAT0 - d, LON0 + d), Point(LAT0 + d, LON0 + d),
                  Point(LAT0 + d, LON0 - d)]
        await fence.upload_geofence(GeofenceData(polygons=[Polygon(square, FenceType.INCLUSION)],
                                                 circles=[Circle(Point(LAT0 + d, LON0), 20.0, FenceType.EXCLUSION)]))
        back = await fence.download_geofence()
        out["fence"] = (len(back.polygons), [round(c.radius, 3) for c in back.circles])
        # mission_raw's fence upload sends what it is given: a zero-radius circle, as PX4 stores it
        lat, lon = int(LAT0 * 1e7), int(LON0 * 1e7)
        raw = [RawItem(0, 0, C.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, 1, 0, 0.0, 0, 0, 0, lat, lon, 0.0, 1),
               RawItem(1, 0, C.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 0, 0, 300.0, 0, 0, 0, lat, lon, 0.0, 1)]
        await MissionRawAsync(system).upload_geofence(raw)
        out["raw_fence"] = [(it.command, it.param1) for it in await MissionRawAsync(system).download_geofence()]
        # the winch: pay out 1 m at 0.5 m/s, hold, retract (then it locks), lock again, a bad instance
        start = await _first(winch.subscribe_status())
        await winch.relative_length_control(1, 1.0, 0.5)

        async def until(cond, timeout=20.0):
            async def wait():
                async for s in winch.subscribe_status():
                    if cond(s):
                        return s
            return await asyncio.wait_for(wait(), timeout)
        moving = await until(lambda s: s.status_flags.moving)
        out_long = await until(lambda s: s.line_length_m >= start.line_length_m + 0.99 and not s.status_flags.moving)
        await winch.hold(1)
        await winch.retract(1)
        locked = await until(lambda s: s.status_flags.locked and s.status_flags.fully_retracted)
        await winch.lock(1)
        out["winch"] = (start, moving, out_long, locked)
        try:
            await winch.relax(7)
            out["bad_instance"] = None
        except Exception as err:  # noqa: BLE001 - MAVSDK raises WinchError(FAILED) for a DENIED command
            out["bad_instance"] = err
    return out


def test_mavsdk_imu_geofence_and_winch(vehicle):
    r = asyncio.run(_mavsdk_session(vehicle.mavsdk_url))
    raw = r["raw_imu"]                                # MAVSDK passes RAW_IMU's counts through: here mG, mrad/s
    assert raw.acceleration_frd.down_m_s2 == -1000 and raw.angular_velocity_frd.down_rad_s == 0
    for key in ("imu", "scaled_imu"):                 # at rest on the ground, level: the accelerometer reads -g
        imu = r[key]
        # SCALED/RAW_IMU carry mG integers: 1 mG = 0.0098 m/s² of rounding
        assert abs(imu.acceleration_frd.down_m_s2 + G) < 0.02, (key, imu.acceleration_frd.down_m_s2)
        assert abs(imu.acceleration_frd.forward_m_s2) < 0.02 and abs(imu.angular_velocity_frd.down_rad_s) < 0.01
        assert imu.magnetic_field_frd.down_gauss > 0.3            # the fixed Earth field, 0.424 G down
    assert r["fence"] == (1, [20.0])
    assert r["raw_fence"] == [(C.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, 0.0), (C.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 300.0)]
    start, moving, out_long, locked = r["winch"]
    assert start.status_flags.healthy and start.status_flags.fully_retracted
    assert 0.0 < moving.speed_m_s <= 0.5 + 1e-3            # the asked rate is the peak speed
    assert abs(out_long.line_length_m - (start.line_length_m + 1.0)) < 0.01
    assert locked.line_length_m == pytest.approx(start.line_length_m, abs=0.01)
    assert start.tension_kg >= 0.0        # on the ground the model's cable carries nothing (tests/test_winch.py: in the air)
    assert r["bad_instance"] is not None


def _counts(conn, kinds: set[str], seconds: float) -> dict[str, int]:
    """How many of each message kind the vehicle (sysid 1) sent in ``seconds`` of wall time."""
    n = dict.fromkeys(kinds, 0)
    t0 = time.monotonic()
    while time.monotonic() - t0 < seconds:
        m = conn.recv_match(type=list(kinds), blocking=True, timeout=0.1)
        if m is not None and m.get_srcSystem() == 1:
            n[m.get_type()] += 1
    return n


def _upload_fence(conn, items) -> int:
    """A FENCE plan by the mission protocol → the MISSION_ACK type."""
    conn.mav.mission_count_send(1, 1, len(items), C.MAV_MISSION_TYPE_FENCE)
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        m = conn.recv_match(type=["MISSION_REQUEST_INT", "MISSION_ACK"], blocking=True, timeout=0.5)
        if m is None:
            continue
        if m.get_type() == "MISSION_ACK":
            return m.type
        frame, cmd, p1, lat, lon = items[m.seq]
        conn.mav.mission_item_int_send(1, 1, m.seq, frame, cmd, 0, 1, p1, 0, 0, 0, lat, lon, 0.0,
                                       C.MAV_MISSION_TYPE_FENCE)
    raise TimeoutError("no MISSION_ACK")


def test_pymavlink_streams_winch_component_fence_codes_and_mission_current(vehicle):
    conn = connect(vehicle.pymavlink_url)
    wait_heartbeat(conn, timeout=30, sysid=1)
    # the winch is its own component: HEARTBEAT and WINCH_STATUS from compid 169
    hb = wait_msg(conn, "HEARTBEAT", lambda m: m.get_srcComponent() == 169, timeout=10)
    assert hb.type == C.MAV_TYPE_WINCH and hb.autopilot == C.MAV_AUTOPILOT_INVALID
    ws = wait_msg(conn, "WINCH_STATUS", timeout=10)
    assert ws.get_srcComponent() == 169 and ws.status & 1     # healthy
    # streams at the asked rate (wall clock): 25 Hz and 5 Hz, counted over 3 s
    conn.target_component = 1
    asked = {"HIGHRES_IMU": 25.0, "ODOMETRY": 25.0, "ALTITUDE": 5.0, "ESTIMATOR_STATUS": 5.0, "WIND_COV": 5.0,
             "WINCH_STATUS": 5.0, "VFR_HUD": 5.0, "SERVO_OUTPUT_RAW": 5.0, "ACTUATOR_OUTPUT_STATUS": 5.0,
             "ATTITUDE_QUATERNION": 25.0, "SCALED_IMU": 5.0}
    for kind, hz in asked.items():
        mid = getattr(C, f"MAVLINK_MSG_ID_{kind}")
        assert command(conn, C.MAV_CMD_SET_MESSAGE_INTERVAL, mid, 1e6 / hz) == C.MAV_RESULT_ACCEPTED, kind
    counts = _counts(conn, set(asked), 3.0)
    for kind, hz in asked.items():
        # the schedule is exact on average; a 3 s window on a loaded 2-core machine: within 20 %
        assert abs(counts[kind] / 3.0 - hz) <= 0.2 * hz, (kind, counts[kind] / 3.0, hz)
    for kind in asked:                                          # back to the defaults (HIGHRES_IMU: off)
        command(conn, C.MAV_CMD_SET_MESSAGE_INTERVAL, getattr(C, f"MAVLINK_MSG_ID_{kind}"), 0)
    time.sleep(0.3)
    while conn.recv_match(blocking=False) is not None:        # what was already on its way
        pass
    assert _counts(conn, {"HIGHRES_IMU", "WINCH_STATUS"}, 1.0)["HIGHRES_IMU"] == 0
    # MISSION_CURRENT without a mission: total UINT16_MAX, NO_MISSION, mission_mode 2 (not in mission mode)
    mc = wait_msg(conn, "MISSION_CURRENT", timeout=10)
    assert (mc.total, mc.mission_state, mc.mission_mode) == (65535, C.MISSION_STATE_NO_MISSION, 2)
    # fences: PX4's rules and result codes
    lat, lon = int(LAT0 * 1e7), int(LON0 * 1e7)
    F = C.MAV_FRAME_GLOBAL_INT
    circle0 = [(F, C.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 0.0, lat, lon)]
    assert _upload_fence(conn, circle0) == C.MAV_MISSION_ACCEPTED
    two = [(F, C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, 2.0, lat, lon)] * 2
    assert _upload_fence(conn, two) == C.MAV_MISSION_ERROR                   # PX4: "too few vertices"
    terrain = [(C.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT, C.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 5.0, lat, lon)]
    assert _upload_fence(conn, terrain) == C.MAV_MISSION_UNSUPPORTED_FRAME
    assert _upload_fence(conn, []) == C.MAV_MISSION_ACCEPTED
    # DO_WINCH to the autopilot (compid 1) is not the winch's: UNSUPPORTED there
    assert command(conn, C.MAV_CMD_DO_WINCH, 1, C.WINCH_HOLD) == C.MAV_RESULT_UNSUPPORTED
    conn.target_component = 169
    assert command(conn, C.MAV_CMD_DO_WINCH, 1, 42) == C.MAV_RESULT_UNSUPPORTED           # no such action
    assert command(conn, C.MAV_CMD_DO_WINCH, 1, C.WINCH_RATE_CONTROL, 0, math.nan) == C.MAV_RESULT_DENIED
    assert command(conn, C.MAV_CMD_DO_WINCH, 1, C.WINCH_LOAD_PAYLOAD) == C.MAV_RESULT_ACCEPTED
    # a status sent before the winch has begun to move may still show 0.1 m: wait for one that has moved and stopped
    ws = wait_msg(conn, "WINCH_STATUS", lambda m: m.status & 8192 and not m.status & 4 and m.line_length > 0.15,
                  timeout=10)
    assert abs(ws.line_length - 0.6) < 0.01                  # shortest 0.1 m + 0.5 m to present the hook
    assert command(conn, C.MAV_CMD_DO_WINCH, 1, C.WINCH_LOCK) == C.MAV_RESULT_DENIED   # not retracted
    conn.close()
