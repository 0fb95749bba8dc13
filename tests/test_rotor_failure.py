"""Failure injection: one of six rotors off. Full actuation is lost; the vehicle reports it and
lands without flipping. Measured (this file): max tilt and touchdown speed per failed rotor."""

import math

import numpy as np
import pytest

from test_sitl_protocol import Bench  # noqa: E402  (the protocol bench: autopilot + MAVLink vehicle, no sockets)

from fahex_sitl.sitl.autopilot import FlightMode

M = pytest.importorskip("pymavlink.dialects.v20.common")


def _hover(**params):
    b = Bench(**params)
    assert b.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 8.0)[0] == 0
    assert b.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0] == 0
    b.fly(30.0, until=lambda: b.ap.mode == FlightMode.HOLD)
    return b


def test_inject_failure_needs_sys_failure_en():
    b = _hover()
    assert b.command(M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SYSTEM_MOTOR, M.FAILURE_TYPE_OFF, 1)[0] == \
        M.MAV_RESULT_DENIED
    assert b.command(M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SENSOR_GYRO, M.FAILURE_TYPE_OFF, 1)[0] == \
        M.MAV_RESULT_DENIED
    assert np.all(b.loop.health == 1.0)


@pytest.mark.parametrize("motor", [1, 4])
def test_one_rotor_off_lands_without_flipping(motor):
    b = _hover(SYS_FAILURE_EN=1)
    res = b.command(M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SYSTEM_MOTOR, M.FAILURE_TYPE_OFF, motor)
    assert res[0] == M.MAV_RESULT_ACCEPTED
    b.fly(0.1)  # the autopilot applies the parameters on its next update
    assert b.loop.health[motor - 1] == 0.0 and int(b.params["SIM_ENGINE_FAIL"]) == 1 << (motor - 1)
    assert b.ap.mode == FlightMode.LAND
    tilt_max = 0.0
    t_end = b.loop.t + 60.0
    while b.loop.t < t_end and b.ap.armed:
        b.fly(0.5)
        q = b.loop.y[6:10]
        tilt_max = max(tilt_max, math.degrees(math.acos(min(1.0, 1 - 2 * (q[1] ** 2 + q[2] ** 2)))))
    texts = [m.text for _, m in b.sent if m.get_type() == "STATUSTEXT"]
    assert any("rotor" in t and "failure" in t for t in texts), texts
    sys_status = [m for _, m in b.sent if m.get_type() == "SYS_STATUS"]
    assert sys_status and not sys_status[-1].onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    # landed and disarmed by itself, upright; measured: tilt <= 13 deg, touchdown ~1 m/s (the landing speed)
    assert not b.ap.armed
    assert tilt_max < 30.0
    assert b.loop.stats[3] < 1.5
