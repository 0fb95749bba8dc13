"""The daemon's console (issue 13): PX4-like lines for every flight event, silenced by ``--quiet``; and its
``.tlog``: one record per packet per direction (``--tlog-per-link``: one file per link), read with pymavlink."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink import mavutil

from fahex_sitl.testing import sitl_command
from sitl_helpers import MISSIONS, command, connect, free_udp_port, mavlink, wait_heartbeat, wait_msg, warm_numba_cache

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module", autouse=True)
def _warm():
    warm_numba_cache()


def fly_square(v) -> None:
    """Arm, start the preloaded square mission and follow it to the disarm."""
    conn = v.connect()
    assert command(conn, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
    assert command(conn, mavlink.MAV_CMD_MISSION_START, 0, 0) == mavlink.MAV_RESULT_ACCEPTED
    wait_msg(conn, "HEARTBEAT", lambda m: not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED, timeout=120)
    conn.close()


def records(path):
    """Every message of a tlog (pymavlink's reader)."""
    log = mavutil.mavlink_connection(str(path))
    out = []
    while (m := log.recv_match()) is not None:
        out.append(m)
    return out


def test_console_shows_flight_events_and_tlog_has_each_packet_once(fahex_sitl):
    v = fahex_sitl(speedup=10, mission=MISSIONS / "square.waypoints")
    fly_square(v)
    assert v.stop() == 0
    lines = [ln for ln in v.log.splitlines() if re.match(r"fahex-sitl: \w+ +\[ *\d+\.\d\d s\] ", ln)]
    text = "\n".join(lines)
    for event in ["Armed", "Mode: Mission", "Takeoff detected", *[f"Mission item {i} reached"
                  for i in range(6)], "Mode: Return", "RTL: landing", "Landing detected", "Disarmed: landed"]:
        assert event in text, f"{event!r} missing from the console:\n{v.log}"
    assert text.index("Armed") < text.index("Takeoff detected") < text.index("Mission item 0 reached") < text.index("Mission item 5 reached") \
        < text.index("Landing detected") < text.index("Disarmed: landed")

    # two links (pymavlink and MAVSDK ports), one tlog: every broadcast and every telemetry message once
    recs = records(v.tlog_path)
    sent = [m for m in recs if m.get_srcSystem() == v.sysid]
    assert [m.seq for m in sent if m.get_type() == "MISSION_ITEM_REACHED"] == list(range(6))
    assert sum(m.get_type() == "STATUSTEXT" and m.text == "Armed" for m in sent) == 1
    att = [m for m in sent if m.get_type() == "ATTITUDE"]
    boots = [m.time_boot_ms for m in att]
    assert len(boots) > 50 and all(b >= a for a, b in zip(boots, boots[1:]))
    # no copy from the other link: each link encodes its own ATTITUDE, and two of them may fall in the same
    # millisecond (with the vehicle advanced in between when the loop catches up on a loaded machine), but the
    # same message (content, sequence number aside) is written once
    contents = [(m.time_boot_ms, m.roll, m.pitch, m.yaw, m.rollspeed, m.pitchspeed, m.yawspeed) for m in att]
    assert len(set(contents)) == len(contents)
    got = [m for m in recs if m.get_srcSystem() == 255]
    assert sum(m.get_type() == "COMMAND_LONG" for m in got) == 2               # ARM and MISSION_START, once each

    # and as a user reads it: pymavlink's mavlogdump.py
    dump = subprocess.run([sys.executable, str(Path(sys.executable).parent / "mavlogdump.py"), "--types",
                           "MISSION_ITEM_REACHED", str(v.tlog_path)], capture_output=True, text=True, timeout=60)
    assert [ln.split("{seq : ")[1].rstrip("}") for ln in dump.stdout.splitlines()
            if "MISSION_ITEM_REACHED" in ln] == [str(i) for i in range(6)], dump.stdout + dump.stderr


def test_tlog_per_link_has_every_packet_of_its_link_once(fahex_sitl):
    v = fahex_sitl(speedup=10, extra_args=("--tlog-per-link",))
    conn = v.connect()
    assert command(conn, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
    assert command(conn, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0) == mavlink.MAV_RESULT_ACCEPTED
    conn.close()
    assert v.stop() == 0
    assert not v.tlog_path.exists()
    for name in ("out0", "out1"):
        recs = records(v.tlog_path.with_name(f"sitl_{v.sysid}.{name}.tlog"))
        seqs = [m.get_seq() for m in recs if m.get_srcSystem() == v.sysid]
        assert len(seqs) > 20 and all((b - a) % 256 == 1 for a, b in zip(seqs, seqs[1:])), name  # none twice
        acks = [m for m in recs if m.get_type() == "COMMAND_ACK"]
        assert len(acks) == (2 if name == "out0" else 0)        # replies go to the link the command came on
        texts = [m.text for m in recs if m.get_type() == "STATUSTEXT"]
        assert texts.count("Armed") == 1 and texts.count("Disarmed") == 1   # broadcasts: on both links


def test_quiet_silences_the_console():
    port = free_udp_port()
    p = subprocess.Popen([*sitl_command(), "run", "--quiet", "--no-gcs", "--no-api", "--listen", f"127.0.0.1:{port}",
                          "--speedup", "10"], stderr=subprocess.PIPE, text=True)
    try:
        conn = connect(f"udpout:127.0.0.1:{port}")
        wait_heartbeat(conn, timeout=120)
        assert command(conn, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
        wait_msg(conn, "STATUSTEXT", lambda m: m.text == "Armed")
        assert command(conn, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0) == mavlink.MAV_RESULT_ACCEPTED
        wait_msg(conn, "STATUSTEXT", lambda m: m.text == "Disarmed")
        conn.close()
    finally:
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=30)
    assert p.returncode == 0 and err == "", err
