"""MAV_CMD_INJECT_FAILURE beyond the motors: sensors, GPS and the MAVLink signal, on the protocol
bench (no sockets)."""

import math

import numpy as np
import pytest

from test_sitl_protocol import Bench  # noqa: E402

from fahex_sitl.sitl.autopilot import FlightMode

M = pytest.importorskip("pymavlink.dialects.v20.common")


def _hover(**params) -> Bench:
    b = Bench(SYS_FAILURE_EN=1, **params)
    assert b.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 8.0)[0] == 0
    assert b.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0] == 0
    b.fly(30.0, until=lambda: b.ap.mode == FlightMode.HOLD)
    return b


def _inject(b, unit, kind, inst=0):
    return b.command(M.MAV_CMD_INJECT_FAILURE, unit, kind, inst)[0]


def test_gps_lost_is_reported_and_the_vehicle_lands():
    b = _hover()
    assert _inject(b, M.FAILURE_UNIT_SENSOR_GPS, M.FAILURE_TYPE_OFF) == M.MAV_RESULT_ACCEPTED
    b.fly(0.1)
    assert b.ap.mode == FlightMode.LAND
    b.fly(12.0)
    gps = [m for _, m in b.sent if m.get_type() == "GPS_RAW_INT"]
    status = [m for _, m in b.sent if m.get_type() == "SYS_STATUS"]
    assert gps[-1].fix_type == M.GPS_FIX_TYPE_NO_FIX
    assert not status[-1].onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_GPS
    b.fly(60.0, until=lambda: not b.ap.armed)
    # it came down upright, without its position (the altitude still came from the barometer)
    assert not b.ap.armed and b.loop.stats[3] < 1.5 and math.degrees(b.loop.stats[1]) < 20.0


def test_gyro_garbage_is_flagged_and_ok_restores():
    b = _hover()
    assert _inject(b, M.FAILURE_UNIT_SENSOR_GYRO, M.FAILURE_TYPE_GARBAGE) == M.MAV_RESULT_ACCEPTED
    b.fly(12.0)  # > one SYS_STATUS period of wall time at the bench's 10x
    status = [m for _, m in b.sent if m.get_type() == "SYS_STATUS"]
    assert not status[-1].onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_3D_GYRO
    assert b.loop.faults[3] == 2.0
    assert _inject(b, M.FAILURE_UNIT_SENSOR_GYRO, M.FAILURE_TYPE_OK) == M.MAV_RESULT_ACCEPTED
    assert np.all(b.loop.faults == 0.0)
    texts = [m.text for _, m in b.sent if m.get_type() == "STATUSTEXT"]
    assert any("Sensor failure: rates garbage" in t for t in texts) and any("restored" in t for t in texts)


def test_mavlink_signal_lost_drops_both_ways_until_restored():
    b = _hover(NAV_DLL_ACT=0)
    assert _inject(b, M.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL, M.FAILURE_TYPE_OFF) == M.MAV_RESULT_ACCEPTED
    n = len(b.sent)
    b.send(M.MAVLink_param_request_read_message(1, 1, b"SYS_AUTOSTART", -1))
    b.fly(2.0)
    assert len(b.sent) == n                      # nothing went out, not even telemetry
    assert b.mv.counters["rx_dropped_signal_lost"] >= 1
    assert _inject(b, M.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL, M.FAILURE_TYPE_OK) == M.MAV_RESULT_ACCEPTED
    b.fly(1.0)
    assert len(b.sent) > n


def test_unsupported_units_are_refused():
    b = _hover()
    assert _inject(b, M.FAILURE_UNIT_SYSTEM_RC_SIGNAL, M.FAILURE_TYPE_OFF) == M.MAV_RESULT_UNSUPPORTED
    assert _inject(b, M.FAILURE_UNIT_SENSOR_GYRO, M.FAILURE_TYPE_SLOW) == M.MAV_RESULT_UNSUPPORTED
