"""End to end with MAVSDK-Python 4.x's plugins (and pymavlink where MAVSDK has no API) on vehicles of the
``fahex_sitl`` fixture: ``action.do_orbit`` (AMSL altitude in a frame named relative) with ORBIT_EXECUTION_STATUS,
``follow_me`` (distance, height, angle), ``offboard`` attitude with collective thrust and pymavlink's ``thrust_body``
x (lateral force, level), ``manual_control`` in Position and Altitude (plus Stabilized set by pymavlink), the stick
arm gesture and the manual control loss action. docs/mavlink.md describes each behaviour."""

from __future__ import annotations

import asyncio
import math
import time

import pytest

from sitl_helpers import mavlink, warm_numba_cache
from test_flight_modes import attitude_target_frame

pytestmark = pytest.mark.slow

mavsdk = pytest.importorskip("mavsdk")

SPEEDUP = 10.0       # simulated s per wall s (the follow_me target moves on the wall clock times this)
# Attitude offboard flies open loop in height (thrust is the client's): at 10x a client slowed by a loaded machine
# for ~1 s lets 10 simulated s pass, enough to fall back to the ground. At 2x the test's reaction window is ~4.5 s.
ATTITUDE_SPEEDUP = 2.0


@pytest.fixture(scope="module", autouse=True)
def _warm():
    warm_numba_cache()


async def _first(gen):
    async for x in gen:
        return x


async def _connect(url: str):
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    await sdk.__aenter__()
    await sdk.add_any_connection(url)
    system = await sdk.first_autopilot(timeout_s=30.0)
    assert system is not None, "MAVSDK found no autopilot"
    return sdk, system


async def _until(pred, timeout: float, step: float = 0.05):
    """Poll the async predicate until it is true (returns its value) or fail after ``timeout`` wall s."""
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        v = await pred()
        if v:
            return v
        await asyncio.sleep(step)
    raise AssertionError(f"condition not met within {timeout} s")


async def _healthy(telemetry):
    async def ok():
        h = await _first(telemetry.subscribe_health())
        return h.is_global_position_ok and h.is_home_position_ok and h.is_armable
    await _until(ok, 30.0)


def _custom_mode(conn) -> int:
    hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=5,
                         condition="HEARTBEAT.get_srcComponent() == 1")
    assert hb is not None
    return int(hb.custom_mode)


# ---- orbit and follow target: one vehicle ----------------------------------------------------------------------------
async def _follow_me(system, telemetry, here, home, res: dict) -> None:
    """follow_me: a target moving east at 1.5 m/s, followed from its right (90 deg: south of it), 5 m, 8 m up."""
    from mavsdk.asyncio.plugins.follow_me import FollowMeAsync
    from mavsdk.asyncio.plugins.param import ParamAsync
    from mavsdk.plugins.follow_me import Config, FollowMeError, TargetLocation

    follow = FollowMeAsync(system)
    await follow.set_config(Config(8.0, 5.0, 0.1, Config.FollowAltitudeMode.CONSTANT, 5.0, 90.0))
    param = ParamAsync(system)
    res["params"] = [await param.get_param_float(n) for n in ("FLW_TGT_HT", "FLW_TGT_DST", "FLW_TGT_FA")]
    await follow.start()
    lat0, lon0 = here.latitude_deg, here.longitude_deg
    speed = 1.5
    k_lon = 1.0 / (111_319.5 * math.cos(math.radians(lat0)))
    t0 = time.monotonic()
    east = 0.0
    while (dt := time.monotonic() - t0) < 30.0 / SPEEDUP:       # 30 simulated s of target motion
        east = speed * dt * SPEEDUP
        try:
            await follow.set_target_location(TargetLocation(lat0, lon0 + east * k_lon,
                                                            home.absolute_altitude_m, 0.0, speed, 0.0))
        except FollowMeError:   # NotActive until MAVSDK has seen the Follow target heartbeat
            pass
        await asyncio.sleep(0.05)
    t_end = time.monotonic() + 30.0                 # the target stops: its course (east) is kept
    while time.monotonic() < t_end:
        await follow.set_target_location(TargetLocation(lat0, lon0 + east * k_lon, home.absolute_altitude_m,
                                                        0.0, 0.0, 0.0))
        v = await _first(telemetry.subscribe_velocity_ned())
        if time.monotonic() - t_end > -29.0 and math.hypot(v.north_m_s, v.east_m_s) < 0.05:
            break                                   # settled (at least 1 wall s after the stop)
        await asyncio.sleep(0.05)
    res["mode_follow"] = (await _first(telemetry.subscribe_flight_mode()))
    pv = await _first(telemetry.subscribe_position_velocity_ned())
    att = await _first(telemetry.subscribe_attitude_euler())
    res["follow"] = (pv, att, east)


async def _orbit_then_follow(sitl) -> dict:
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
    from mavsdk.plugins.action import OrbitYawBehavior

    conn = sitl.connect()
    sdk, system = await _connect(sitl.mavsdk_url)
    res: dict = {}
    try:
        action, telemetry = ActionAsync(system), TelemetryAsync(system)
        await _healthy(telemetry)
        await action.set_takeoff_altitude(5.0)
        await action.arm()
        await action.takeoff()

        async def up():
            return (await _first(telemetry.subscribe_position())).relative_altitude_m > 4.7
        await _until(up, 30.0)
        home = await _first(telemetry.subscribe_home())
        here = await _first(telemetry.subscribe_position())
        res["center_ned"] = (await _first(telemetry.subscribe_position_velocity_ned())).position
        # MAVSDK sends the AMSL altitude in a COMMAND_INT/LONG whose frame names relative altitude: 12 m above home
        await action.do_orbit(8.0, 1.5, OrbitYawBehavior.HOLD_FRONT_TO_CIRCLE_CENTER, here.latitude_deg,
                              here.longitude_deg, home.absolute_altitude_m + 12.0)
        st = await asyncio.to_thread(conn.recv_match, type="ORBIT_EXECUTION_STATUS", blocking=True, timeout=10)
        res["status"] = st
        res["mode_orbit"] = await asyncio.to_thread(_custom_mode, conn)
        c = res["center_ned"]

        async def on_circle():     # the approach (straight to the nearest circle point) is over
            p = (await _first(telemetry.subscribe_position_velocity_ned())).position
            return abs(math.hypot(p.north_m - c.north_m, p.east_m - c.east_m) - 8.0) < 0.3
        await _until(on_circle, 60.0)
        await asyncio.sleep(5.0 / SPEEDUP)              # the tangential speed builds up at MPC_ACC_HOR
        samples = []
        t_end = time.monotonic() + 25.0 / SPEEDUP      # 25 simulated s: most of a circle (33.5 s at 1.5 m/s)
        while time.monotonic() < t_end:
            pv = await _first(telemetry.subscribe_position_velocity_ned())
            att = await _first(telemetry.subscribe_attitude_euler())
            samples.append((pv, att))
            await asyncio.sleep(0.05)
        res["orbit"] = samples

        await _follow_me(system, telemetry, here, home, res)
    finally:
        await sdk.__aexit__(None, None, None)
        conn.close()
    return res


def test_orbit_and_follow_me_with_mavsdk(fahex_sitl):
    from mavsdk.plugins.telemetry import FlightMode

    sitl = fahex_sitl(speedup=SPEEDUP)
    res = asyncio.run(asyncio.wait_for(_orbit_then_follow(sitl), 180.0))
    # ORBIT_EXECUTION_STATUS: signed radius (clockwise +), AMSL frame, centre where the vehicle was, 12 m up
    st = res["status"]
    assert st.radius == pytest.approx(8.0) and st.frame == mavlink.MAV_FRAME_GLOBAL
    assert st.z == pytest.approx(488.0 + 12.0, abs=0.01)
    assert res["mode_orbit"] == (3 << 16) | (1 << 24)                         # PX4 POSCTL.ORBIT
    c = res["center_ned"]
    late = res["orbit"]
    assert len(late) > 10
    for pv, att in late:                                                      # on the circle, at 12 m
        p = pv.position
        d = math.hypot(p.north_m - c.north_m, p.east_m - c.east_m)
        assert d == pytest.approx(8.0, abs=0.3)            # radial correction (r - d) per s, PX4's; measured < 0.05
        assert -p.down_m == pytest.approx(12.0, abs=0.3)   # the altitude loop's spread in this test: < 0.05 m
        v = pv.velocity
        assert math.hypot(v.north_m_s, v.east_m_s) == pytest.approx(1.5, abs=0.3)
        to_center = math.degrees(math.atan2(c.east_m - p.east_m, c.north_m - p.north_m))
        err = (att.yaw_deg - to_center + 180.0) % 360.0 - 180.0
        assert abs(err) < 25.0    # front to the centre; the heading loop lags the turning setpoint ~15 deg at 1.5/8
    # clockwise seen from above: the cross product of (position - centre) and velocity points down (NED z > 0)
    pv = late[-1][0]
    rx, ry = pv.position.north_m - c.north_m, pv.position.east_m - c.east_m
    assert rx * pv.velocity.east_m_s - ry * pv.velocity.north_m_s > 0.0
    # follow me
    assert res["params"] == pytest.approx([8.0, 5.0, 90.0])
    assert res["mode_follow"] == FlightMode.FOLLOW_ME
    pv, att, east = res["follow"]
    p = pv.position
    target_n, target_e = c.north_m, c.east_m + east
    assert -p.down_m == pytest.approx(8.0, abs=0.3)                             # FLW_TGT_HT above home
    # the follow point: 5 m to the right of the target's course (south of a target that moved east), kept once it
    # stopped; 0.5 m: the target's position is rounded to 1e-7 deg (1 cm) and the vehicle settles to < 0.1 m in 10 s
    assert p.north_m - target_n == pytest.approx(-5.0, abs=0.5)
    assert p.east_m - target_e == pytest.approx(0.0, abs=0.5)
    assert abs(((att.yaw_deg - 0.0) + 180.0) % 360.0 - 180.0) < 20.0            # facing the target (north)
    assert sitl.stop() == 0 and sitl.stats.get("handler_errors", 0) == 0
    # what MAVSDK sent: the AMSL altitude (488 + 12 m) in a frame that names relative altitude
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(sitl.tlog_path))
    sent = []
    while (m := log.recv_match(type=["COMMAND_INT", "COMMAND_LONG"])) is not None:
        if m.command == mavlink.MAV_CMD_DO_ORBIT and m.get_srcSystem() != sitl.sysid:
            sent.append((m.get_type(), getattr(m, "frame", None), m.z if m.get_type() == "COMMAND_INT" else m.param7))
    assert sent == [("COMMAND_INT", mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, pytest.approx(500.0))], sent


# ---- attitude offboard ---------------------------------------------------------------------------------------------
def _body_thrust(conn, hover: float) -> dict:
    """pymavlink: thrust_body x = 0.01 of the largest thrust, level attitude: a force forward (north), no tilt."""
    out: dict = {}
    q = [1.0, 0.0, 0.0, 0.0]
    mask = 0b00100111                               # rates ignored, THRUST_BODY_SET
    frame = attitude_target_frame(conn.mav, mask, q, 0.0, (0.01, 0.0, -hover))
    while conn.recv_match(blocking=False) is not None:    # what was buffered while MAVSDK flew
        pass
    conn.write(frame)
    conn.mav.command_long_send(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0)
    t_end = time.monotonic() + 10.0              # until 2 m/s gained (2 s at 1 m/s^2, less drag)
    v0 = None
    tilt = 0.0
    while time.monotonic() < t_end and not (out.get("dvx", 0.0) > 2.0 and "ack" in out):
        conn.write(frame)
        m = conn.recv_match(type=["LOCAL_POSITION_NED", "ATTITUDE", "COMMAND_ACK"], blocking=True,
                            timeout=1)
        if m is None:
            continue
        if m.get_type() == "COMMAND_ACK" and m.command == mavlink.MAV_CMD_DO_SET_MODE:
            out["ack"] = m.result
        elif m.get_type() == "LOCAL_POSITION_NED":
            v0 = m.vx if v0 is None else v0
            out["dvx"] = m.vx - v0
        elif m.get_type() == "ATTITUDE" and v0 is not None:
            tilt = max(tilt, abs(math.degrees(m.roll)), abs(math.degrees(m.pitch)))
    out["tilt"] = tilt
    return out


async def _attitude_offboard(sitl) -> dict:
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import OffboardAsync
    from mavsdk.asyncio.plugins.param import ParamAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
    from mavsdk.plugins.offboard import Attitude, AttitudeRate

    conn = sitl.connect()
    sdk, system = await _connect(sitl.mavsdk_url)
    res: dict = {}
    try:
        action, offboard = ActionAsync(system), OffboardAsync(system)
        telemetry, param = TelemetryAsync(system), ParamAsync(system)
        await _healthy(telemetry)
        hover = await param.get_param_float("MPC_THR_HOVER")
        res["hover"] = hover
        await offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 1.3 * hover))
        await action.arm()
        await offboard.start()

        async def climbing():
            return (await _first(telemetry.subscribe_position())).relative_altitude_m > 3.0
        await _until(climbing, 20.0)
        res["climbed"] = True
        # slow the climb: 0.9 x hover decelerates at 1 m/s^2, so from ~4 m/s the vehicle stops ~8 m higher and
        # would be back on the ground ~9 simulated s after this line if nobody acted (the window for the test to
        # see the climb end and roll)
        await offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.9 * hover))

        async def slow():
            return (await _first(telemetry.subscribe_velocity_ned())).down_m_s > -0.3
        await _until(slow, 20.0)
        roll = 5.0
        await offboard.set_attitude(Attitude(roll, 0.0, 0.0, hover / math.cos(math.radians(roll))))

        async def drifting():
            return (await _first(telemetry.subscribe_velocity_ned())).east_m_s > 1.0
        await _until(drifting, 30.0)
        res["rolled"] = (await _first(telemetry.subscribe_attitude_euler()), await _first(
            telemetry.subscribe_velocity_ned()))
        await offboard.set_attitude_rate(AttitudeRate(-2.5, 0.0, 0.0, hover))   # body rates: back to level

        async def levelled():
            return (await _first(telemetry.subscribe_attitude_euler())).roll_deg < 0.5
        await _until(levelled, 30.0)
        res["levelled"] = True
        await offboard.stop()                                                     # MAVSDK: Hold
        await asyncio.sleep(6.0 / ATTITUDE_SPEEDUP)
        res["after_stop"] = (await _first(telemetry.subscribe_flight_mode()),
                             await _first(telemetry.subscribe_velocity_ned()))

        res["body"] = await asyncio.to_thread(_body_thrust, conn, hover)
    finally:
        await sdk.__aexit__(None, None, None)
        conn.close()
    return res


def test_attitude_offboard_with_mavsdk_and_thrust_body(fahex_sitl):
    from mavsdk.plugins.telemetry import FlightMode

    sitl = fahex_sitl(speedup=ATTITUDE_SPEEDUP)
    res = asyncio.run(asyncio.wait_for(_attitude_offboard(sitl), 180.0))
    assert 0.05 < res["hover"] < 0.2                   # m g over the six rotors' largest collective thrust
    assert res["climbed"]                              # 1.3 x hover thrust takes off in Offboard
    att, vel = res["rolled"]
    assert att.roll_deg == pytest.approx(5.0, abs=0.5) and abs(att.pitch_deg) < 0.5
    assert vel.east_m_s > 1.0 and abs(vel.north_m_s) < 0.2   # g tan 5 deg = 0.86 m/s^2: the tilt accelerates it east
    assert res["levelled"]                                   # set_attitude_rate: -2.5 deg/s took the roll to 0
    mode, vel = res["after_stop"]
    assert mode == FlightMode.HOLD and abs(vel.down_m_s) < 0.3
    body = res["body"]
    assert body["ack"] == mavlink.MAV_RESULT_ACCEPTED
    # 0.01 x 69 N = 0.69 N on 0.666 kg: 1.04 m/s^2 north for 4 s minus drag; the attitude stays level
    assert body["dvx"] > 1.5 and body["tilt"] < 1.0
    assert sitl.stop() == 0 and sitl.stats.get("handler_errors", 0) == 0


# ---- manual control ------------------------------------------------------------------------------------------------
async def _manual(sitl) -> dict:
    from mavsdk.asyncio.plugins.manual_control import ManualControlAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    conn = sitl.connect()
    sdk, system = await _connect(sitl.mavsdk_url)
    res: dict = {}
    sticks = [0.0, 0.0, 0.5, 0.0]     # x pitch, y roll, z throttle 0..1, r yaw (MAVSDK's ranges)
    sending = True

    async def stream():
        while True:
            if sending:
                await manual.set_manual_control_input(*sticks)
            await asyncio.sleep(0.03)
    try:
        manual, telemetry = ManualControlAsync(system), TelemetryAsync(system)
        await _healthy(telemetry)
        task = asyncio.ensure_future(stream())
        await asyncio.sleep(0.3)
        await manual.start_position_control()
        res["mode_pos"] = await _first(telemetry.subscribe_flight_mode())
        sticks[:] = [0.0, 0.0, 0.0, 1.0]                  # throttle low, yaw right: the arm gesture
        await _until(lambda: _first(telemetry.subscribe_armed()), 5.0)
        sticks[:] = [0.0, 0.0, 1.0, 0.0]                  # full throttle: climb

        async def up():
            return (await _first(telemetry.subscribe_position())).relative_altitude_m > 6.0
        await _until(up, 30.0)
        sticks[:] = [1.0, 0.0, 0.5, 0.0]                  # pitch forward, throttle centred: north, height held

        async def fast():
            return (await _first(telemetry.subscribe_velocity_ned())).north_m_s > 4.5
        await _until(fast, 30.0)
        res["pos_fwd"] = (await _first(telemetry.subscribe_velocity_ned()),
                          await _first(telemetry.subscribe_attitude_euler()))
        sticks[:] = [0.0, 0.0, 0.5, 0.0]

        async def stopped():
            v = await _first(telemetry.subscribe_velocity_ned())
            return math.hypot(v.north_m_s, v.east_m_s) < 0.1
        await _until(stopped, 30.0)
        await asyncio.sleep(3.0 / SPEEDUP)
        res["pos_hold"] = await _first(telemetry.subscribe_velocity_ned())
        await manual.start_altitude_control()
        res["mode_alt"] = await _first(telemetry.subscribe_flight_mode())
        sticks[:] = [0.0, 0.5, 0.5, 0.0]                  # half roll right: tilt 15 deg, accelerates east

        async def rolled():
            return (await _first(telemetry.subscribe_velocity_ned())).east_m_s > 1.0
        await _until(rolled, 30.0)
        res["alt_roll"] = (await _first(telemetry.subscribe_attitude_euler()),
                           await _first(telemetry.subscribe_velocity_ned()))
        sticks[:] = [0.0, 0.0, 0.5, 0.0]

        async def level():
            return abs((await _first(telemetry.subscribe_attitude_euler())).roll_deg) < 1.0
        await _until(level, 30.0)
        conn.mav.command_long_send(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 7, 0, 0, 0, 0, 0)   # Stabilized
        await asyncio.sleep(3.0 / SPEEDUP)
        res["mode_stab"] = await _first(telemetry.subscribe_flight_mode())
        res["stab_vz"] = (await _first(telemetry.subscribe_velocity_ned())).down_m_s
        sending = False                                   # the joystick goes quiet: NAV_RCL_ACT 2 (Return)

        async def returning():
            return (await _first(telemetry.subscribe_flight_mode())) == res["rtl"]
        from mavsdk.plugins.telemetry import FlightMode
        res["rtl"] = FlightMode.RETURN_TO_LAUNCH
        await _until(returning, 10.0)
        res["returned"] = True
        task.cancel()
    finally:
        await sdk.__aexit__(None, None, None)
        conn.close()
    return res


def test_manual_control_with_mavsdk(fahex_sitl):
    from mavsdk.plugins.telemetry import FlightMode

    sitl = fahex_sitl(speedup=SPEEDUP)
    res = asyncio.run(asyncio.wait_for(_manual(sitl), 180.0))
    assert res["mode_pos"] == FlightMode.POSCTL
    vel, att = res["pos_fwd"]
    # full stick: toward MPC_VEL_MANUAL (5 m/s, the vehicle limit) at MPC_ACC_HOR 1 m/s^2, height held, level
    assert vel.north_m_s > 4.5 and abs(vel.east_m_s) < 0.2 and abs(vel.down_m_s) < 0.3
    # fully actuated: lateral force, not a bank. A conventional multicopter would pitch atan((m a + c2 v^2) / (m g))
    # = atan((0.67 + 0.41..0.50) / 6.53) ~ 10 deg here (a = 1 m/s^2, v = 4.5..5 m/s); the force-first split banks
    # only for the demand above the force it keeps while banking (0.7 N): at most atan((1.17 - 0.7) / 6.53) = 4.1
    # deg with the reference's limits; 5 deg allows for the guidance's tracking correction
    assert abs(att.pitch_deg) < 5.0
    v = res["pos_hold"]
    assert math.hypot(v.north_m_s, v.east_m_s) < 0.3  # sticks centred: braked (8 m at 1 m/s^2) and holding
    assert res["mode_alt"] == FlightMode.ALTCTL
    att, vel = res["alt_roll"]
    assert att.roll_deg == pytest.approx(15.0, abs=1.5)   # 0.5 of MPC_MAN_TILT_MAX (35) capped by MPC_TILTMAX_AIR 30
    assert vel.east_m_s > 1.0 and abs(vel.north_m_s) < 0.3  # g tan 15 deg = 2.6 m/s^2: it accelerates east
    assert res["mode_stab"] == FlightMode.STABILIZED
    # throttle centred = MPC_THR_HOVER: the climb rate stays small for 3 s (drag-free open loop)
    assert abs(res["stab_vz"]) < 0.5
    assert res["returned"]
    assert sitl.stop() == 0
    assert "Armed" in sitl.log and "Failsafe: manual control lost, Return" in sitl.log
