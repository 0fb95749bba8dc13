"""Battery model and low-battery failsafe, on the protocol bench (no sockets)."""

import math

import pytest

from test_sitl_protocol import Bench  # noqa: E402  (autopilot + MAVLink vehicle on a fake wall clock)

from fahex_sitl.sitl.autopilot import FlightMode

M = pytest.importorskip("pymavlink.dialects.v20.common")


def _hover_on_small_pack(act: int) -> Bench:
    # 0.05 Ah: about 40 s of hover at ~75 W, so the thresholds come quickly
    b = Bench(SIM_BATT_CAP_AH=0.05, COM_LOW_BAT_ACT=act)
    assert b.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 6.0)[0] == 0
    assert b.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0] == 0
    return b


def _texts(b: Bench) -> list[str]:
    return [m.text for _, m in b.sent if m.get_type() == "STATUSTEXT"]


def test_critical_battery_lands_and_telemetry_shows_the_sag():
    b = _hover_on_small_pack(act=2)
    b.fly(80.0, until=lambda: b.ap.mode == FlightMode.LAND)
    assert b.ap.mode == FlightMode.LAND
    texts = _texts(b)
    assert any(t.startswith("Battery low") for t in texts), texts
    assert any(t.startswith("Battery critical") and "Land" in t for t in texts), texts
    b.fly(60.0, until=lambda: not b.ap.armed)
    assert not b.ap.armed
    bat = [m for _, m in b.sent if m.get_type() == "BATTERY_STATUS"]
    sys_status = [m for _, m in b.sent if m.get_type() == "SYS_STATUS"]
    assert bat and sys_status
    assert sys_status[-1].battery_remaining <= 7
    # voltage sagged from a full 4-cell pack (16.8 V open circuit) as the charge went
    assert sys_status[0].voltage_battery > sys_status[-1].voltage_battery + 1500


def test_warning_only_by_default():
    b = _hover_on_small_pack(act=0)
    b.fly(60.0, until=lambda: b.ap.battery.remaining < 0.05)
    assert b.ap.mode == FlightMode.HOLD and b.ap.armed
    assert any(t.startswith("Battery critical") for t in _texts(b))
