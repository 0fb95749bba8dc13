"""End to end with raw pymavlink over localhost UDP: ``fahex-sitl run`` as a subprocess on PX4's instance-offset API
port, a client that reads parameters, uploads the shipped square mission, arms, starts it, sees every item reached,
the return home, the landing and the disarm; then the shipped ``tools/fly_mission.py`` does the same from a
``.plan`` on the GCS link (the README's one command)."""

from __future__ import annotations

import math
import struct
import subprocess
import sys

import pytest

from fahex_sitl.mission.files import load_mission
from sitl_helpers import (
    MISSIONS, ROOT, Sitl, command, connect, download_mission, free_instance, free_udp_port, mavlink,
    read_all_params, upload_mission, wait_heartbeat, wait_msg, warm_numba_cache,
)

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module", autouse=True)
def _warm():
    warm_numba_cache()


def test_square_mission_with_raw_pymavlink(tmp_path):
    n = free_instance()
    api_remote, api_local = 14540 + n, 14580 + n
    tlog = tmp_path / "sitl.tlog"
    conn = connect(f"udpin:127.0.0.1:{api_remote}")
    with Sitl("--instance", str(n), "--no-gcs", "--tlog", str(tlog), tmp=tmp_path) as sitl:
        hb = wait_heartbeat(conn)
        assert conn.target_system == n + 1 and conn.target_component == 1               # sysid = instance + 1
        assert conn.port.getsockname()[1] == api_remote and {a[1] for a in conn.clients} == {api_local}
        assert hb.autopilot == mavlink.MAV_AUTOPILOT_PX4 and hb.type == mavlink.MAV_TYPE_HEXAROTOR

        params = read_all_params(conn)
        assert params["MIS_TAKEOFF_ALT"] == pytest.approx(2.5)
        assert struct.unpack("<i", struct.pack("<f", params["SYS_AUTOSTART"]))[0] == 6001   # bytewise int
        assert struct.unpack("<i", struct.pack("<f", params["MAV_SYS_ID"]))[0] == n + 1
        conn.mav.param_set_send(conn.target_system, 1, b"RTL_RETURN_ALT", 15.0, mavlink.MAV_PARAM_TYPE_REAL32)
        pv = wait_msg(conn, "PARAM_VALUE", lambda m: m.param_id == "RTL_RETURN_ALT")
        assert pv.param_value == 15.0

        mission = load_mission(MISSIONS / "square.waypoints")
        assert upload_mission(conn, mission) == mavlink.MAV_MISSION_ACCEPTED
        back = download_mission(conn)
        assert [it.replace(current=0) for it in mission] == list(back.items)

        assert command(conn, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
        wait_msg(conn, "HEARTBEAT", lambda m: m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        assert command(conn, mavlink.MAV_CMD_MISSION_START, 0, 0) == mavlink.MAV_RESULT_ACCEPTED

        reached, modes, landed, peak = [], set(), [], 0.0
        armed = True
        while armed:
            m = wait_msg(conn, ["MISSION_ITEM_REACHED", "HEARTBEAT", "EXTENDED_SYS_STATE", "GLOBAL_POSITION_INT"],
                         timeout=60.0)
            kind = m.get_type()
            if kind == "MISSION_ITEM_REACHED":
                reached.append(m.seq)
            elif kind == "HEARTBEAT":
                modes.add(m.custom_mode)
                armed = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            elif kind == "EXTENDED_SYS_STATE":
                if not landed or landed[-1] != m.landed_state:
                    landed.append(m.landed_state)
            else:
                peak = max(peak, m.relative_alt / 1000.0)
                last_pos = m
        assert reached == list(range(len(mission)))
        assert 0x04040000 in modes and 0x05040000 in modes            # Mission, then Return (item 5 is RTL)
        # on a loaded machine the first EXTENDED_SYS_STATE read may still be the one from before the takeoff
        start = landed.index(mavlink.MAV_LANDED_STATE_TAKEOFF)
        assert set(landed[:start]) <= {mavlink.MAV_LANDED_STATE_ON_GROUND}, landed
        assert landed[start:] == [mavlink.MAV_LANDED_STATE_TAKEOFF, mavlink.MAV_LANDED_STATE_IN_AIR,
                                  mavlink.MAV_LANDED_STATE_LANDING, mavlink.MAV_LANDED_STATE_ON_GROUND], landed
        assert peak == pytest.approx(15.0, abs=0.8)                   # RTL_RETURN_ALT as set
        assert abs(last_pos.lat - 473977420) < 100 and abs(last_pos.lon - 85455940) < 150   # home, ~1 m
        assert sitl.stop() == 0
    conn.close()
    st = sitl.stats
    assert st["reason"] == "SIGTERM" and st.get("handler_errors", 0) == 0 and st["sim_time_s"] > 0.0

    # the tlog holds both directions and pymavlink's log reader reads it
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(tlog))
    seen: dict[str, int] = {}
    while (m := log.recv_match()) is not None:
        seen[m.get_type()] = seen.get(m.get_type(), 0) + 1
    assert seen["MISSION_ITEM_REACHED"] == len(mission)                   # sent
    assert seen["MISSION_ITEM_INT"] >= 2 * len(mission)                  # received (upload) and sent (download)
    assert seen["COMMAND_LONG"] >= 2 and seen["COMMAND_ACK"] >= 2 and seen["PARAM_SET"] == 1


def test_fly_mission_tool_flies_a_plan_file(tmp_path):
    port = free_udp_port()
    with Sitl("--no-api", "--gcs-remote", f"127.0.0.1:{port}", "--param", "RTL_RETURN_ALT=12", tmp=tmp_path,
              speedup=20.0) as sitl:
        r = subprocess.run([sys.executable, str(ROOT / "tools" / "fly_mission.py"), str(MISSIONS / "square.plan"),
                            "--connect", f"udpin:127.0.0.1:{port}", "--timeout", "120"],
                           capture_output=True, text=True, timeout=180)
        assert r.returncode == 0, r.stdout + r.stderr + sitl.stderr
    out = r.stdout
    assert "success: 6/6 items reached, disarmed" in out
    for seq in range(6):
        assert f"item {seq} reached" in out
    assert math.isfinite(float(out.split("RTL_RETURN_ALT ")[1].split(" m")[0]))
