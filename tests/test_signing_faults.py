"""MAVLink 2 signing, the two faults of docs/mavlink.md "Signing": the transmit timestamp follows the clock (a GCS
holding the key still reads the vehicle after an hour of uptime), and a packet that fails verification changes
nothing (a forged packet with a real GCS's ids and a future timestamp does not lock that GCS out)."""

from __future__ import annotations

import hashlib
import time

import pytest
from pymavlink import mavutil

from fahex_sitl.mavlink.signing import SignatureVerifier, signing_timestamp
from fahex_sitl.sitl.process.links import LinkConfig, UdpLink
from sitl_helpers import Sitl, connect, free_udp_port, mavlink, wait_heartbeat, warm_numba_cache

KEY = hashlib.sha256(b"fahex signing faults").digest()
WRONG = hashlib.sha256(b"not the key").digest()
HOUR = 3600.0


class FakeClock:
    """Unix seconds that a test moves by hand."""

    def __init__(self, t: float):
        self.t = t

    def __call__(self) -> float:
        return self.t


def _forged(srcsys: int, srccomp: int, link_id: int, ahead_s: float):
    """A COMMAND_LONG signed with the wrong key, carrying a GCS's ids and a timestamp ``ahead_s`` in the future."""
    mav = mavlink.MAVLink(None, srcSystem=srcsys, srcComponent=srccomp)
    mav.signing.secret_key = WRONG
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = signing_timestamp(time.time() + ahead_s)
    msg = mav.command_long_encode(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                  0, 0, 0, 0, 0, 0)
    return bytes(msg.pack(mav))


def test_vehicle_packets_verify_at_a_gcs_after_an_hour_of_uptime(monkeypatch):
    """The clock of the whole process (vehicle link and GCS) is faked: the vehicle's link starts signing an hour
    ago; a GCS given the key now (pymavlink ``setup_signing``: its timestamp is its clock) must accept its packets.
    With a timestamp read once and then advanced per packet they are an hour old: a new stream more than a minute
    behind, rejected."""
    real = time.time
    offset = [-HOUR]
    monkeypatch.setattr(time, "time", lambda: real() + offset[0])
    gcs_port = free_udp_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=245, source_component=190)
    link = UdpLink(0, LinkConfig("gcs", ("127.0.0.1", 0), ("127.0.0.1", gcs_port)), sysid=1)
    try:
        link.set_signing(KEY)
        hb = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_HEXAROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 3, 3)
        for _ in range(50):                                   # the first hour: a few packets
            link.send(link.pack(hb), link.targets(0.0))
        time.sleep(0.1)
        while gcs.recv_match(blocking=False) is not None:     # what came in the first hour, before the key
            pass
        offset[0] = 0.0                                       # an hour of uptime later
        gcs.setup_signing(KEY, sign_outgoing=True)            # its timestamp: the clock now
        got = []
        for _ in range(10):
            link.send(link.pack(hb), link.targets(HOUR))
            m = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            if m is not None:
                got.append(m)
        assert len(got) == 10 and all(m.get_signed() for m in got)
        assert gcs.mav.signing.goodsig_count >= 10 and gcs.mav.signing.badsig_count == 0
        # within 10 ms (1000 units of 10 us) of the clock: it follows it
        assert abs(link.tx.signing.timestamp - signing_timestamp(real())) < 1000
    finally:
        link.close()
        gcs.close()


def test_a_forged_packet_changes_no_link_state():
    """A wrong-key packet with a known stream's ids and a future timestamp, from a new address: every stream's
    replay floor, the local timestamp, the counters of good packets and the peers stay as they were."""
    link = UdpLink(0, LinkConfig("listen", ("127.0.0.1", 0), None), sysid=1)
    good = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
    good.signing.secret_key, good.signing.sign_outgoing, good.signing.link_id = KEY, True, 1
    good.signing.timestamp = signing_timestamp()
    sender = UdpLink(1, LinkConfig("attacker", ("127.0.0.1", 0), link.local), sysid=245)
    try:
        link.set_signing(KEY)
        ping = good.command_long_encode(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)
        assert [m.get_type() for m in link.parse(bytes(ping.pack(good)))] == ["COMMAND_LONG"]
        sg, counts = link.signing, link.rx.signing          # the vehicle's state; the link's counters
        before = (dict(sg.stream_timestamps), sg.timestamp, counts.goodsig_count, dict(link.peers))
        assert sg.stream_timestamps                          # the good packet's stream is known
        sender.send(_forged(245, 190, 1, HOUR), [link.local])
        time.sleep(0.05)
        for addr, data in link.receive(1.0):
            assert [m.get_type() for m in link.parse(data)] == ["BAD_DATA"]
        assert (dict(sg.stream_timestamps), sg.timestamp, counts.goodsig_count, dict(link.peers)) == before
        assert counts.badsig_count == 1
        # the real GCS's next packet is still fresh
        again = good.command_long_encode(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)
        assert [m.get_type() for m in link.parse(bytes(again.pack(good)))] == ["COMMAND_LONG"]
    finally:
        link.close()
        sender.close()


def test_verifier_rejects_replays_and_stale_new_streams():
    clock = FakeClock(time.time())
    sg = mavlink.MAVLink(None).signing
    sg.secret_key = KEY
    verify = SignatureVerifier(sg, clock)
    tx = mavlink.MAVLink(None, srcSystem=7, srcComponent=8)
    tx.signing.secret_key, tx.signing.sign_outgoing = KEY, True
    tx.signing.timestamp = signing_timestamp(clock.t - 120.0)           # two minutes old: a stale new stream
    old = bytearray(tx.heartbeat_encode(6, 8, 0, 0, 0).pack(tx))
    assert not verify(old, 7, 8) and sg.stream_timestamps == {}
    tx.signing.timestamp = signing_timestamp(clock.t - 30.0)            # 30 s behind: within the minute
    fresh = bytearray(tx.heartbeat_encode(6, 8, 0, 0, 0).pack(tx))
    assert verify(fresh, 7, 8) and not verify(fresh, 7, 8)              # the second time: a replay


@pytest.mark.slow
def test_forged_future_packet_does_not_lock_out_the_signed_gcs(tmp_path):
    """End to end: a signed pymavlink GCS; a forged packet carrying its link id, sysid and compid with a timestamp
    one hour ahead; afterwards every one of 5 correctly signed commands is answered (before: 0 of 5)."""
    warm_numba_cache()
    port = free_udp_port()
    with Sitl("--no-gcs", "--no-api", "--listen", f"127.0.0.1:{port}", "--signing-key", KEY.hex(), tmp=tmp_path):
        gcs = connect(f"udpout:127.0.0.1:{port}")
        gcs.setup_signing(KEY, sign_outgoing=True, link_id=1)
        wait_heartbeat(gcs, timeout=30)
        gcs.write(_forged(245, 190, 1, HOUR))
        time.sleep(0.3)
        answered = 0
        wanted = (mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, mavlink.MAVLINK_MSG_ID_HOME_POSITION,
                  mavlink.MAVLINK_MSG_ID_SYS_STATUS, mavlink.MAVLINK_MSG_ID_BATTERY_STATUS,
                  mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE)
        for mid in wanted:
            gcs.mav.command_long_send(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, mid, 0, 0, 0, 0, 0, 0)
            deadline = time.monotonic() + 2.0
            while time.monotonic() < deadline:
                m = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.2)
                if m is not None and m.command == mavlink.MAV_CMD_REQUEST_MESSAGE and m.target_system == 245:
                    answered += 1
                    break
        assert answered == 5
