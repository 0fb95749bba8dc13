"""End to end with MAVSDK-Python 4.x (the ctypes binding over libcmavsdk, ``from mavsdk.asyncio import …``) on a
vehicle of the ``fahex_sitl`` fixture (its ``mavsdk_url``: the vehicle sends to a free port, MAVSDK listens there
with ``udpin://``, as on PX4's API link 14540+N): read parameters, upload a mission with the Mission plugin, arm, start, wait for ``is_mission_finished``, return to
launch and wait for the disarm."""

from __future__ import annotations

import asyncio

import pytest

from fahex_sitl.mission.files import load_mission
from sitl_helpers import MISSIONS, mavlink, mavsdk_autopilot, warm_numba_cache

pytestmark = pytest.mark.slow

mavsdk = pytest.importorskip("mavsdk")
from mavsdk.plugins.telemetry import LandedState  # noqa: E402


@pytest.fixture(scope="module", autouse=True)
def _warm():
    warm_numba_cache()


async def _fly(url: str) -> dict:
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.mission import MissionAsync
    from mavsdk.asyncio.plugins.param import ParamAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
    from mavsdk.plugins.mission import MissionItem, MissionPlan

    square = load_mission(MISSIONS / "square.waypoints")
    waypoints = [it for it in square if it.command == mavlink.MAV_CMD_NAV_WAYPOINT]
    result: dict = {}
    async with mavsdk_autopilot(url) as system:
        param, action = ParamAsync(system), ActionAsync(system)
        mission, telemetry = MissionAsync(system), TelemetryAsync(system)
        result["takeoff_alt"] = await param.get_param_float("MIS_TAKEOFF_ALT")
        result["autostart"] = await param.get_param_int("SYS_AUTOSTART")
        allp = await param.get_all_params()
        result["n_params"] = len(allp.float_params) + len(allp.int_params)
        await action.set_return_to_launch_altitude(12.0)
        result["rtl_alt"] = await action.get_return_to_launch_altitude()

        async def healthy():
            async for h in telemetry.subscribe_health():
                if h.is_global_position_ok and h.is_home_position_ok and h.is_armable:
                    return h
        await asyncio.wait_for(healthy(), 30.0)

        items = [MissionItem(latitude_deg=it.lat_deg, longitude_deg=it.lon_deg, relative_altitude_m=it.z,
                             speed_m_s=5.0, is_fly_through=False, loiter_time_s=0.5, acceptance_radius_m=1.5)
                 for it in waypoints]
        await mission.upload_mission(MissionPlan(items))
        downloaded = await mission.download_mission()
        result["downloaded"] = len(downloaded.mission_items)

        await action.arm()
        await mission.start_mission()
        progress: list = []

        async def watch():
            async for p in mission.subscribe_mission_progress():
                progress.append((p.current, p.total))

        watcher = asyncio.ensure_future(watch())

        async def finished():
            while not await mission.is_mission_finished():
                await asyncio.sleep(0.2)
        await asyncio.wait_for(finished(), 120.0)
        result["in_air_after_mission"] = await telemetry.in_air()
        await action.return_to_launch()

        async def disarmed():
            async for armed in telemetry.subscribe_armed():
                if not armed:
                    return
        await asyncio.wait_for(disarmed(), 120.0)
        result["landed_state"] = await telemetry.landed_state()
        watcher.cancel()
        result["progress"] = progress
        result["n_items"] = len(items)
    return result


def test_mission_with_mavsdk(fahex_sitl):
    sitl = fahex_sitl(speedup=10)
    res = asyncio.run(asyncio.wait_for(_fly(sitl.mavsdk_url), 240.0))
    assert sitl.stop() == 0
    assert res["takeoff_alt"] == pytest.approx(2.5) and res["autostart"] == 6001 and res["n_params"] >= 60
    assert res["rtl_alt"] == pytest.approx(12.0)
    assert res["downloaded"] == res["n_items"] == 4
    assert res["in_air_after_mission"] is True
    assert (res["n_items"], res["n_items"]) in res["progress"]
    assert int(res["landed_state"]) == int(LandedState.ON_GROUND)
    assert sitl.stats.get("handler_errors", 0) == 0

    # every uploaded item (MAVSDK adds a DO_CHANGE_SPEED after each waypoint) was reported reached
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(sitl.tlog_path))
    uploaded, reached, texts = set(), [], []
    while (m := log.recv_match()) is not None:
        kind = m.get_type()
        if kind == "MISSION_ITEM_INT" and m.get_srcSystem() != sitl.sysid:
            uploaded.add(m.seq)
        elif kind == "MISSION_ITEM_REACHED":
            reached.append(m.seq)
        elif kind == "STATUSTEXT":
            texts.append(m.text)
    assert len(uploaded) >= 2 * res["n_items"] and reached == sorted(uploaded)
    assert "Mode: Return" in texts and "Disarmed: landed" in texts
