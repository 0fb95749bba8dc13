"""Link faults: the SITL behind the lossy relay (:mod:`fahex_sitl.testing.lossy_relay`).

Through 20 % loss in bursts (mean 3 datagrams), 5 % duplication, 5 % reordering and 20–30 ms delay in both
directions, with a QGC-like retrying client (``tests/gcs_retry.py``):

* a 50-item mission uploads and downloads, and the plan the vehicle stores (read back on a clean link too) is the one
  uploaded;
* one COMMAND_LONG sent with confirmation 0, 1, 2 is acknowledged every time and executed only for confirmation 0
  (counted at the relay's exit and in the vehicle's counters);
* the GCS link-loss failsafe: with NAV_DLL_ACT 0 (default) silence changes nothing; with NAV_DLL_ACT 2 and
  COM_DL_LOSS_T 3, RTL follows the last GCS heartbeat after 3 s of *wall* time (the implementation's clock), with a
  STATUSTEXT. The reaction time is measured from the vehicle's own ``.tlog`` (last GCS heartbeat received →
  STATUSTEXT sent), which the link's losses cannot disturb.
"""

from __future__ import annotations

import math
import struct
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as C

from fahex_sitl.mission.items import Mission, MissionItem
from fahex_sitl.testing.lossy_relay import Impairment, LossyRelay
from gcs_retry import RetryingGcs
from sitl_helpers import Sitl, connect, free_udp_port, mavlink, wait_heartbeat, wait_msg, warm_numba_cache

pytestmark = pytest.mark.slow

LAT, LON = 473977420, 85455940
LOSSY = Impairment(loss=0.2, burst=3.0, dup=0.05, reorder=0.05, delay_ms=20.0, jitter_ms=10.0)
HOLD, RTL = 0x03040000, 0x05040000            # PX4 custom_mode of AUTO.LOITER and AUTO.RTL
GCS_ID = (245, 190)


@pytest.fixture(scope="module", autouse=True)
def _warm():
    warm_numba_cache()


class Taps:
    """Records what the relay actually delivered: ``(direction, wall time, parsed message)``."""

    def __init__(self) -> None:
        self.parsers = {"up": C.MAVLink(None), "down": C.MAVLink(None)}
        self.log: list[tuple[str, float, object]] = []

    def __call__(self, direction: str, wall: float, data: bytes) -> None:
        p = self.parsers[direction]
        p.robust_parsing = True
        for m in p.parse_buffer(data) or []:
            self.log.append((direction, wall, m))

    def of(self, direction: str, kind: str) -> list[tuple[float, object]]:
        return [(t, m) for d, t, m in list(self.log) if d == direction and m.get_type() == kind]


def fifty_items() -> Mission:
    items = [MissionItem(0, C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, C.MAV_CMD_NAV_TAKEOFF, 0, 1, 0.0, 0.0, 0.0,
                         math.nan, 0, 0, 10.0)]
    for k in range(1, 49):
        if k % 7 == 0:
            items.append(MissionItem(0, C.MAV_FRAME_MISSION, C.MAV_CMD_DO_CHANGE_SPEED, 0, 1, 1.0, 2.0 + k / 10,
                                     -1.0, 0.0, 0, 0, 0.0))
        else:
            items.append(MissionItem(0, C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, C.MAV_CMD_NAV_WAYPOINT, 0, 1,
                                     float(k % 3), 1.5, 0.0, math.nan if k % 2 else float(k),
                                     LAT + 37 * k, LON + (k % 5) * 53, 10.0 + 0.25 * k))
    items.append(MissionItem(0, C.MAV_FRAME_MISSION, C.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 1, 0, 0, 0, 0, 0, 0, 0.0))
    return Mission.from_items(items)


def _sitl(tmp_path, *extra: str):
    port = free_udp_port()
    return port, Sitl("--no-gcs", "--no-api", "--listen", f"127.0.0.1:{port}", "--param", "MIS_TAKEOFF_ALT=8",
                      "--param", "COM_DISARM_PRFLT=-1", "--tlog", str(tmp_path / "run.tlog"), *extra, tmp=tmp_path)


def test_mission_upload_and_download_survive_lossy_link(tmp_path):
    port, sitl = _sitl(tmp_path)
    mission = fifty_items()
    assert len(mission) == 50
    with sitl, LossyRelay(("127.0.0.1", 0), ("127.0.0.1", port), LOSSY, seed=1) as relay:
        conn = connect(f"udpout:127.0.0.1:{relay.listen_addr[1]}", *GCS_ID)
        wait_heartbeat(conn)
        gcs = RetryingGcs(conn)
        t0 = time.monotonic()
        assert gcs.upload(mission) == C.MAV_MISSION_ACCEPTED
        t_up = time.monotonic() - t0
        t0 = time.monotonic()
        down = gcs.download()
        t_down = time.monotonic() - t0
        assert down.items == tuple(it.replace(current=0) for it in mission)
        # read back on a clean link by a second GCS: the stored plan is the uploaded one
        clean = RetryingGcs(connect(f"udpout:127.0.0.1:{port}", 246, 190))
        wait_heartbeat(clean.conn)
        assert clean.download().items == down.items
        st = relay.snapshot()
        print(f"\nlossy link: upload {t_up:.1f} s, download {t_down:.1f} s, client re-sends {gcs.stats.resends}, "
              f"restarts {gcs.stats.restarts}; relay {st}")
        for d in ("up", "down"):
            assert st[d]["dropped"] > 0 and st[d]["duplicated"] > 0 and st[d]["reordered"] > 0
            assert 0.05 < st[d]["loss_rate"] < 0.4
        assert sitl.stop() == 0
    assert sitl.stats.get("handler_errors", 0) == 0


def test_repeated_command_is_acked_each_time_and_executed_once(tmp_path):
    taps = Taps()
    port, sitl = _sitl(tmp_path)
    with sitl, LossyRelay(("127.0.0.1", 0), ("127.0.0.1", port), LOSSY, seed=2, tap=taps) as relay:
        conn = connect(f"udpout:127.0.0.1:{relay.listen_addr[1]}", *GCS_ID)
        wait_heartbeat(conn)
        gcs = RetryingGcs(conn)
        # NAV_TAKEOFF to 8 m, disarmed: accepted (mode Takeoff); then the same ARM command three times
        takeoff = (0, 0, 0, math.nan, math.nan, math.nan, math.nan)
        assert gcs.command_acked(C.MAV_CMD_NAV_TAKEOFF, takeoff, 0) == C.MAV_RESULT_ACCEPTED
        results = [gcs.command_acked(C.MAV_CMD_COMPONENT_ARM_DISARM, (1,), conf) for conf in (0, 1, 2)]
        assert results == [C.MAV_RESULT_ACCEPTED] * 3
        # ... and takeoff's duplicates while climbing: acknowledged, no new takeoff
        assert [gcs.command_acked(C.MAV_CMD_NAV_TAKEOFF, takeoff, conf) for conf in (1, 2)] == [0, 0]
        hb = wait_msg(conn, "HEARTBEAT", lambda m: m.custom_mode == HOLD and m.base_mode & 128, timeout=60.0,
                      keepalive=True)
        assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        assert sitl.stop() == 0
    delivered = [m for _, m in taps.of("up", "COMMAND_LONG")]
    first = sum(1 for m in delivered if m.confirmation == 0)
    repeats = sum(1 for m in delivered if m.confirmation > 0)
    acks = taps.of("down", "COMMAND_ACK")
    st = sitl.stats
    print(f"\ncommands delivered: {first} with confirmation 0, {repeats} repeats; acks delivered {len(acks)}; "
          f"vehicle: {st['mav_commands']} commands, {st['mav_commands_duplicate']} recognised as duplicates")
    assert st["mav_commands"] == len(delivered)                  # every delivered command reached the handler
    assert st["mav_commands_duplicate"] == repeats               # ... every repeat was answered from the cache
    assert st["mav_commands"] - st["mav_commands_duplicate"] == first     # only first sends executed
    assert len(acks) >= 5 and all(m.result == 0 for _, m in acks)


def _tlog(path):
    """``(wall time, message)`` of every packet in a tlog."""
    log = mavutil.mavlink_connection(str(path), dialect="common")
    out = []
    while True:
        m = log.recv_match()
        if m is None:
            return out
        out.append((m._timestamp, m))


def _silence(conn, seconds: float) -> None:
    """Send nothing for ``seconds`` while still reading what arrives."""
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        conn.recv_match(blocking=True, timeout=0.05)


def _set_param(gcs: RetryingGcs, name: str, value: int) -> None:
    """PARAM_SET of an INT32 parameter (bytewise, as PX4 ground stations send it) until PARAM_VALUE confirms."""
    c = gcs.conn
    wire = struct.unpack("<f", struct.pack("<i", int(value)))[0]
    for _ in range(40):
        c.mav.param_set_send(c.target_system, c.target_component, name.encode(), wire, C.MAV_PARAM_TYPE_INT32)
        m = gcs.recv("PARAM_VALUE", 0.3)
        if m is not None and m.param_id == name:
            if struct.unpack("<i", struct.pack("<f", m.param_value))[0] == int(value):
                return
    raise TimeoutError(f"{name} not set")


def test_gcs_link_loss_failsafe_through_lossy_link(tmp_path):
    port, sitl = _sitl(tmp_path, "--param", "COM_DL_LOSS_T=3")
    with sitl, LossyRelay(("127.0.0.1", 0), ("127.0.0.1", port), LOSSY, seed=3) as relay:
        conn = connect(f"udpout:127.0.0.1:{relay.listen_addr[1]}", *GCS_ID)
        wait_heartbeat(conn)
        gcs = RetryingGcs(conn)
        assert gcs.command_acked(C.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, math.nan, math.nan, math.nan, math.nan), 0) == 0
        assert gcs.command_acked(C.MAV_CMD_COMPONENT_ARM_DISARM, (1,), 0) == 0
        wait_msg(conn, "HEARTBEAT", lambda m: m.custom_mode == HOLD and m.base_mode & 128, timeout=60.0,
                 keepalive=True)
        # NAV_DLL_ACT 0 (default): 5 s without heartbeats change nothing
        t_quiet0 = time.time()
        _silence(conn, 5.0)
        hb = wait_msg(conn, "HEARTBEAT", timeout=10.0, keepalive=True)
        assert hb.custom_mode == HOLD and hb.base_mode & 128
        t_quiet1 = time.time()
        # NAV_DLL_ACT 2 (Return): silence ⇒ RTL after COM_DL_LOSS_T
        _set_param(gcs, "NAV_DLL_ACT", 2)
        wait_msg(conn, "HEARTBEAT", timeout=10.0, keepalive=True)
        t_stop = time.time()
        wait_msg(conn, "HEARTBEAT", lambda m: m.custom_mode == RTL, timeout=30.0)   # no keepalive: silent
        t_seen = time.time()
        assert sitl.stop() == 0
    log = _tlog(tmp_path / "run.tlog")
    gcs_hb = [t for t, m in log if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == GCS_ID[0]]
    texts = [(t, m.text) for t, m in log if m.get_type() == "STATUSTEXT"]
    lost = [(t, s) for t, s in texts if "GCS connection lost" in s]
    assert not [s for t, s in lost if t < t_quiet1], "NAV_DLL_ACT 0 must not trigger"
    assert len(lost) == 1, lost
    t_fs = lost[0][0]
    last_hb = max(t for t in gcs_hb if t < t_fs)
    reaction = t_fs - last_hb
    quiet_gap = max(b - a for a, b in zip(gcs_hb, gcs_hb[1:]) if t_quiet0 - 1 < a < t_quiet1)
    print(f"\nfailsafe: NAV_DLL_ACT 0: {quiet_gap:.2f} s without GCS heartbeat, no action; NAV_DLL_ACT 2: "
          f"'{lost[0][1]}' {reaction:.3f} s (wall) after the last GCS heartbeat received (COM_DL_LOSS_T 3); "
          f"client saw RTL {t_seen - t_stop:.2f} s after its last heartbeat")
    assert quiet_gap > 3.5
    assert 3.0 <= reaction <= 3.3
    modes = [m.custom_mode for t, m in log if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1 and t > t_fs]
    assert modes and modes[0] == RTL
