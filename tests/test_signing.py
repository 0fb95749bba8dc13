"""MAVLink 2 message signing: with a key set, only correctly signed packets with fresh timestamps
are obeyed; unsigned, wrongly signed and replayed packets are rejected and counted; a signed pymavlink ground
station works as before."""

from __future__ import annotations

import hashlib
import json
import time

import pytest

from sitl_helpers import Sitl, command, connect, free_udp_port, mavlink, read_all_params, wait_heartbeat, warm_numba_cache

pytestmark = pytest.mark.slow

PASSPHRASE = "fahex test key"
KEY = hashlib.sha256(PASSPHRASE.encode()).digest()  # MAVProxy's 'signing setup <passphrase>' key


@pytest.fixture(scope="module", autouse=True)
def _warm():
    warm_numba_cache()


def _signed(url: str, key: bytes, link_id: int = 1):
    conn = connect(url)
    conn.setup_signing(key, sign_outgoing=True, link_id=link_id)
    return conn


def test_signed_link_rejects_unsigned_forged_and_replayed(tmp_path):
    port = free_udp_port()
    with Sitl("--no-gcs", "--no-api", "--listen", f"127.0.0.1:{port}", "--signing-key", PASSPHRASE,
              tmp=tmp_path) as sitl:
        url = f"udpout:127.0.0.1:{port}"
        good = _signed(url, KEY)
        good.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        hb = wait_heartbeat(good, timeout=30)
        assert hb.get_signed()                         # the vehicle signs what it sends
        params = read_all_params(good)
        assert "SYS_AUTOSTART" in params
        assert command(good, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == \
            mavlink.MAV_RESULT_ACCEPTED

        # unsigned and wrongly signed: no answer at all
        for bad in (connect(url, sysid=246), _signed(url, hashlib.sha256(b"wrong").digest(), link_id=2)):
            for _ in range(5):
                bad.mav.command_long_send(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                          mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
                bad.mav.param_request_read_send(1, 1, b"SYS_AUTOSTART", -1)
            deadline = time.monotonic() + 2.0
            while time.monotonic() < deadline:
                m = bad.recv_match(type=["COMMAND_ACK", "PARAM_VALUE"], blocking=True, timeout=0.2)
                assert m is None or m.target_system != bad.mav.srcSystem, m

        # a replay: the same signed bytes sent again (same link id and timestamp) are rejected (counted below)
        msg = good.mav.command_long_encode(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                           mavlink.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0)
        raw = msg.pack(good.mav)
        for _ in range(4):  # the first is fresh, the next three are replays
            good.write(raw)
            time.sleep(0.1)
        time.sleep(0.5)
        sitl.stop()
    stats = json.loads(sitl.stats_path.read_text())
    # 10 unsigned + 10 wrongly signed + 3 replays, all rejected (without the replay check it would be 20)
    assert stats["signing_rejected"] == 23
    assert stats["signing_bad"] >= 13
    assert stats["signing_good"] >= 4  # heartbeat, parameter list, command, the fresh copy of the replayed packet


def test_setup_signing_turns_it_on(tmp_path):
    """On a link the operator trusts (``--signing-setup-link``), an unsigned SETUP_SIGNING turns signing on."""
    port = free_udp_port()
    with Sitl("--no-gcs", "--no-api", "--listen", f"127.0.0.1:{port}", "--signing-setup-link", "listen0",
              tmp=tmp_path):
        url = f"udpout:127.0.0.1:{port}"
        gcs = connect(url)
        gcs.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        wait_heartbeat(gcs, timeout=30)
        ts = int((time.time() - 1420070400) * 1e5)
        gcs.mav.setup_signing_send(1, 1, list(KEY), ts)
        gcs.setup_signing(KEY, sign_outgoing=True, link_id=3)
        time.sleep(0.5)
        assert command(gcs, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == \
            mavlink.MAV_RESULT_ACCEPTED
        unsigned = connect(url, sysid=247)
        unsigned.mav.param_request_read_send(1, 1, b"SYS_AUTOSTART", -1)
        deadline = time.monotonic() + 1.5
        while time.monotonic() < deadline:
            m = unsigned.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.2)
            assert m is None or m.get_signed(), "an unsigned request was answered"


def test_mavproxy_signed_flies_as_before(fahex_sitl, tmp_path):
    # MAVProxy's 'signing setup <passphrase>' signs with SHA-256(passphrase): the same key as the fixture's
    from test_sitl_e2e_mavproxy import Shell, mavproxy_command

    state = tmp_path / "mavproxy"
    state.mkdir()
    phrase = "fahexkey"  # MAVProxy splits its command line at spaces: one word
    sitl = fahex_sitl(speedup=10, signing_key=phrase)
    assert sitl.key == hashlib.sha256(phrase.encode()).digest()
    mp = Shell([*mavproxy_command(), f"--master={sitl.pymavlink_url}", f"--state-basedir={state}",
                "--aircraft=sitl"], cwd=tmp_path)
    try:
        mp.expect(r"Detected vehicle 1:1", 60)       # the vehicle's (signed) heartbeats are readable
        pos = mp.send(f"signing setup {phrase}")
        mp.expect(r"Sent secret_key", 20, pos)
        for _ in range(20):                          # MAVProxy's first (unsigned) parameter requests were dropped
            pos = mp.send("param fetch MIS_TAKEOFF_ALT")
            try:
                mp.expect(r"MIS_TAKEOFF_ALT = 2\.5", 3, pos)
                break
            except AssertionError:
                continue
        else:
            raise AssertionError("no parameter after signing setup:\n" + mp.text[-2000:])
        pos = mp.send("arm throttle")
        mp.expect(r"COMPONENT_ARM_DISARM: ACCEPTED", 20, pos)
        pos = mp.send("disarm")
        mp.expect(r"COMPONENT_ARM_DISARM: ACCEPTED", 20, pos)
    finally:
        mp.close()
    sitl.stop()
    stats = sitl.stats
    assert stats["signing_good"] > 0 and stats["signing_rejected"] > 0  # before 'signing setup': rejected
