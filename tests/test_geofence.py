"""Geofence: fence geometry from a FENCE plan, and enforcement on the protocol bench (no sockets).

Measured (test_breach_returns_and_stays_near_the_fence, 5 m/s cruise, MPC_ACC_HOR 1 m/s²): the breach is reported in
the same 20 ms update the vehicle crosses the fence; the overshoot beyond it is the braking distance (see the
assertions for the bounds; the figures are printed with ``pytest -s``).
"""

import math

import numpy as np
import pytest

from test_sitl_protocol import Bench, HOME  # noqa: E402  (autopilot + MAVLink vehicle, fake wall clock)

from fahex_sitl.mission.items import MissionItem
from fahex_sitl.sitl.autopilot.geo import LocalFrame
from fahex_sitl.sitl.autopilot.geofence import Geofence, point_in_polygon
from fahex_sitl.sitl.autopilot import FlightMode

M = pytest.importorskip("pymavlink.dialects.v20.common")

FRAME = LocalFrame(HOME)
G = M.MAV_FRAME_GLOBAL


def _ll(n: float, e: float) -> tuple[int, int]:
    lat, lon, _ = FRAME.to_geo_e7([n, e, 0.0])
    return lat, lon


def _vertex(seq, n, e, k, incl=True):
    lat, lon = _ll(n, e)
    cmd = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION if incl else M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
    return MissionItem(seq, G, cmd, param1=k, x=lat, y=lon, mission_type=1)


def _circle(seq, n, e, r, incl=True):
    lat, lon = _ll(n, e)
    cmd = M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION if incl else M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
    return MissionItem(seq, G, cmd, param1=r, x=lat, y=lon, mission_type=1)


def _polygon(seq0, pts, incl=True):
    return [_vertex(seq0 + i, n, e, len(pts), incl) for i, (n, e) in enumerate(pts)]


def _at(fence, n, e, **kw):
    lat, lon, _ = FRAME.to_geo([n, e, 0.0])
    return fence.breached(lat, lon, **kw)


# ---- geometry ----------------------------------------------------------------------------------------------------
def test_point_in_polygon_concave():
    # an L shape: the notch (5, 5)..(10, 10) is outside
    verts = np.array([[0, 0], [10, 0], [10, 5], [5, 5], [5, 10], [0, 10]], dtype=float)
    assert point_in_polygon(2, 2, verts) and point_in_polygon(8, 2, verts) and point_in_polygon(2, 8, verts)
    assert not point_in_polygon(8, 8, verts) and not point_in_polygon(-1, 2, verts) and not point_in_polygon(11, 1,
                                                                                                             verts)
    assert point_in_polygon(10, 2, verts) and point_in_polygon(0, 0, verts)   # edges and vertices are inside


def test_inclusion_polygon_and_circle():
    square = _polygon(0, [(-10, -10), (10, -10), (10, 10), (-10, 10)])
    f = Geofence.from_plan(square, FRAME)
    assert len(f.polygons) == 1 and not f.problems
    assert _at(f, 0, 0) is None and _at(f, 9.5, -9.5) is None
    assert _at(f, 11, 0) == "outside the fence" and _at(f, 0, -10.5) is not None
    # a second inclusion zone (circle far east): inside either one is fine
    f = Geofence.from_plan(square + [_circle(4, 0, 50, 5)], FRAME)
    assert _at(f, 0, 52) is None and _at(f, 0, 56) is not None and _at(f, 0, 30) is not None
    c = Geofence.from_plan([_circle(0, 0, 0, 20)], FRAME)
    assert _at(c, 19.5, 0) is None and _at(c, 14, 14) is None and _at(c, 15, 15) is not None


def test_exclusion_zones():
    f = Geofence.from_plan([_circle(0, 0, 0, 100)] + _polygon(1, [(20, 20), (30, 20), (30, 30)], incl=False)
                           + [_circle(4, -40, 0, 5, incl=False)], FRAME)
    assert _at(f, 0, 0) is None
    assert _at(f, 28, 22) == "in an exclusion zone"     # inside the triangle
    assert _at(f, 22, 28) is None                            # the other side of its hypotenuse
    assert _at(f, -42, 1) == "in an exclusion zone" and _at(f, -46, 0) is None
    assert _at(f, 0, 101) == "outside the fence"
    # only exclusion zones: everywhere else is allowed
    f = Geofence.from_plan([_circle(0, 0, 0, 5, incl=False)], FRAME)
    assert _at(f, 1000, 1000) is None and _at(f, 1, 1) is not None


def test_two_polygons_in_a_row_and_malformed_groups():
    a = _polygon(0, [(0, 0), (5, 0), (0, 5)])
    b = _polygon(3, [(100, 100), (105, 100), (100, 105)])
    f = Geofence.from_plan(a + b, FRAME)
    assert len(f.polygons) == 2 and _at(f, 1, 1) is None and _at(f, 101, 101) is None and _at(f, 50, 50)
    short = _polygon(0, [(0, 0), (5, 0), (0, 5), (5, 5)])[:3]     # says 4 vertices, has 3
    f = Geofence.from_plan(short + [_circle(3, 0, 0, 1)], FRAME)
    assert not f.polygons and len(f.circles) == 1 and f.problems


def test_limits_from_home():
    f = Geofence.from_plan([], FRAME)
    assert f.empty and _at(f, 500, 0) is None
    assert _at(f, 30, 40, max_hor_m=40.0) == "dist 50 m > 40 m"
    assert f.breached_ned([0, 0, -25], max_ver_m=20.0) == "height 25 m > 20 m"
    assert f.breached_ned([0, 0, -15], max_ver_m=20.0) is None
    assert f.breached_ned([10, 0, -25], home_ned=[10, 0, -10], max_hor_m=5, max_ver_m=20.0) is None


# ---- on the bench ------------------------------------------------------------------------------------------------
def _upload_fence(b: Bench, items) -> int:
    out = b.send(M.MAVLink_mission_count_message(1, 1, len(items), 1))
    for _ in range(len(items) + 1):
        ack = [m for m in out if m.get_type() == "MISSION_ACK"]
        if ack:
            assert ack[0].mission_type == 1
            return ack[0].type
        (req,) = [m for m in out if m.get_type() == "MISSION_REQUEST_INT"]
        assert req.mission_type == 1
        out = b.send(items[req.seq].to_mission_item_int(1, 1))
    raise AssertionError("fence upload did not end")


def _texts(b: Bench) -> list[str]:
    return [m.text for _, m in b.sent if m.get_type() == "STATUSTEXT"]


def _fly_out(b: Bench, north: float = 40.0, until=None, limit_s: float = 25.0):
    assert b.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 6.0)[0] == 0
    assert b.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0] == 0
    b.fly(20.0, until=lambda: b.ap.mode == FlightMode.HOLD)
    lat, lon = _ll(north, 0.0)
    r, _ = b.command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, (-1, 1, 0, math.nan),
                         lat, lon, 6.0)
    assert r == 0
    crossed = detected = None
    peak = 0.0
    t_end = b.loop.t + limit_s
    while b.loop.t < t_end:
        n0 = len(b.sent)
        b.fly(0.02)
        d = float(np.hypot(*b.ap.state.pos_ned[:2]))
        peak = max(peak, d)
        if crossed is None and d > 20.0:
            crossed = b.loop.t
        if detected is None and any(m.get_type() == "STATUSTEXT" and m.text.startswith("Geofence breach")
                                    for _, m in b.sent[n0:]):
            detected = b.loop.t
        if until is not None and until():
            break
    return crossed, detected, peak


def test_breach_returns_and_stays_near_the_fence():
    b = Bench(GF_ACTION=3, RTL_RETURN_ALT=8.0)
    assert _upload_fence(b, [_circle(0, 0, 0, 20.0)]) == M.MAV_MISSION_ACCEPTED
    assert len(b.ap.fence.circles) == 1
    crossed, detected, peak = _fly_out(b, until=lambda: b.ap.mode == FlightMode.RTL and b.ap.fence_breach is None)
    assert crossed is not None and detected is not None
    delay = detected - crossed
    texts = _texts(b)
    breaches = [t for t in texts if t.startswith("Geofence breach")]
    assert breaches == ["Geofence breach: outside the fence, Return"], texts
    assert b.ap.mode == FlightMode.RTL and b.ap.failsafe
    # telemetry: the GEOFENCE health bit dropped while outside, and is back inside
    status = [m for _, m in b.sent if m.get_type() == "SYS_STATUS"]
    bits = [bool(m.onboard_control_sensors_health & M.MAV_SYS_STATUS_GEOFENCE) for m in status]
    assert bits[0] and not all(bits)
    _, out = b.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_SYS_STATUS)
    ss = [m for m in out if m.get_type() == "SYS_STATUS"]
    assert ss and ss[0].onboard_control_sensors_health & M.MAV_SYS_STATUS_GEOFENCE
    # v²/(2a) = 12.5 m at 5 m/s and 1 m/s²: the reference generator brakes within that
    print(f"\ngeofence: detection delay {delay * 1000:.0f} ms, overshoot {peak - 20.0:.1f} m beyond the fence")
    assert delay <= 0.021
    assert peak < 20.0 + 14.0
    # it returns home and lands, and the breach is announced once only
    b.fly(60.0, until=lambda: not b.ap.armed)
    assert not b.ap.armed and np.hypot(*b.ap.state.pos_ned[:2]) < 1.5
    assert len([t for t in _texts(b) if t.startswith("Geofence breach")]) == 1


def test_breach_hold_by_default_and_health_bit():
    b = Bench()
    assert int(b.params["GF_ACTION"]) == 2
    assert _upload_fence(b, [_circle(0, 0, 0, 20.0)]) == M.MAV_MISSION_ACCEPTED
    _, detected, peak = _fly_out(b, until=lambda: b.ap.fence_breach is not None, limit_s=15.0)
    assert detected is not None and b.ap.mode == FlightMode.HOLD
    b.fly(10.0)
    assert b.ap.mode == FlightMode.HOLD and b.ap.fence_breach is not None
    d = float(np.hypot(*b.ap.state.pos_ned[:2]))
    assert 20.0 < d < 34.0 and np.linalg.norm(b.ap.state.vel_ned) < 0.3   # stopped at the braking point
    status = [m for _, m in b.sent if m.get_type() == "SYS_STATUS"]
    assert not status[-1].onboard_control_sensors_health & M.MAV_SYS_STATUS_GEOFENCE
    assert any(t == "Geofence breach: outside the fence, Hold" for t in _texts(b))


def test_no_fence_nothing_happens_and_clearing_removes_it():
    b = Bench(GF_ACTION=3)
    _, detected, peak = _fly_out(b, limit_s=14.0)
    assert detected is None and peak > 38.0 and b.ap.mode == FlightMode.HOLD and not b.ap.failsafe
    assert not any("Geofence" in t for t in _texts(b))
    status = [m for _, m in b.sent if m.get_type() == "SYS_STATUS"]
    assert all(m.onboard_control_sensors_health & M.MAV_SYS_STATUS_GEOFENCE for m in status)
    # a fence uploaded then cleared (MISSION_COUNT 0) is gone
    assert _upload_fence(b, [_circle(0, 0, 0, 5.0)]) == M.MAV_MISSION_ACCEPTED
    assert b.ap.fence.circles
    assert _upload_fence(b, []) == M.MAV_MISSION_ACCEPTED
    assert b.ap.fence.empty
    b.fly(1.0)
    assert b.ap.mode == FlightMode.HOLD and not any("Geofence" in t for t in _texts(b))


def test_fence_downloads_and_capability_advertised():
    b = Bench()
    items = _polygon(0, [(-30, -30), (30, -30), (30, 30), (-30, 30)]) + [_circle(4, 0, 0, 5, incl=False)]
    assert _upload_fence(b, items) == M.MAV_MISSION_ACCEPTED
    (cnt,) = [m for m in b.send(M.MAVLink_mission_request_list_message(1, 1, 1)) if m.get_type() == "MISSION_COUNT"]
    assert cnt.count == 5 and cnt.mission_type == 1
    got = [b.send(M.MAVLink_mission_request_int_message(1, 1, s, 1))[0] for s in range(5)]
    assert [(m.command, m.x, m.y) for m in got] == [(it.command, it.x, it.y) for it in items]
    assert len(b.ap.fence.polygons) == 1 and len(b.ap.fence.circles) == 1
    r, out = b.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    (av,) = [m for m in out if m.get_type() == "AUTOPILOT_VERSION"]
    assert av.capabilities & M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE


def test_max_height_limit_lands():
    b = Bench(GF_ACTION=5, GF_MAX_VER_DIST=4.0)
    assert b.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 6.0)[0] == 0
    assert b.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0] == 0
    b.fly(20.0, until=lambda: b.ap.mode == FlightMode.LAND)
    assert b.ap.mode == FlightMode.LAND
    assert any(t.startswith("Geofence breach: ") and "height" in t and t.endswith("> 4 m, Land") for t in _texts(b))
    assert b.ap.agl < 6.0


def test_terminate_stops_the_motors():
    b = Bench(GF_ACTION=4, GF_MAX_VER_DIST=4.0)
    assert b.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 6.0)[0] == 0
    assert b.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0] == 0
    b.fly(20.0, until=lambda: not b.ap.armed)
    assert not b.ap.armed and b.ap.airborne and 4.0 < b.ap.agl < 5.0
    assert any(t.startswith("Geofence breach: height") and t.endswith("Terminate") for t in _texts(b))
