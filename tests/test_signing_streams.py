"""MAVLink 2 signing across a vehicle's links, over real UDP sockets (docs/mavlink.md, "Signing").

- The replay state is the vehicle's, keyed on the stream (link id, sysid, compid) as the spec says: a signed packet
  accepted on one link is a replay on every other.
- Every frame is verified before anything uses it, message ids pymavlink does not know included: an unsigned,
  wrongly signed or replayed frame of an unknown id does not make its sender a peer (one the vehicle sends
  telemetry to), so a flood of them neither feeds an attacker nor evicts the real ground station.
- SETUP_SIGNING is taken only when signed with the current key, or on a link the operator named trusted
  (``--signing-setup-link``); an unsigned one elsewhere is refused with a STATUSTEXT, and signing stays as it was.
"""

from __future__ import annotations

import hashlib
import socket
import struct

import pytest
from pymavlink.generator.mavcrc import x25crc

from fahex_sitl.mavlink.signing import signing_timestamp
from sitl_helpers import (
    Sitl, connect, drain, free_udp_port, mavlink, wait_heartbeat, wait_msg, warm_numba_cache,
)

pytestmark = pytest.mark.slow

KEY = hashlib.sha256(b"fahex signing streams").digest()
OTHER_KEY = hashlib.sha256(b"somebody else's key").digest()
UNKNOWN_ID = 60001                     # a message id pymavlink's dialect does not have
GCS_LINK_ID = 1
ATTACKERS = 9                          # one more than a link keeps peers (links.MAX_PEERS)


@pytest.fixture(scope="module", autouse=True)
def _warm():
    warm_numba_cache()


def _two_listen_links(*extra: str) -> tuple[list[str], int, int]:
    a, b = free_udp_port(), free_udp_port()
    while b == a:
        b = free_udp_port()
    return ["--no-gcs", "--no-api", "--listen", f"127.0.0.1:{a}", "--listen", f"127.0.0.1:{b}", *extra], a, b


def _gcs(port: int, key: bytes | None = None, sysid: int = 245):
    """A pymavlink ground station on a --listen link (signing with ``key``), known to the vehicle."""
    conn = connect(f"udpout:127.0.0.1:{port}", sysid=sysid)
    if key is not None:
        conn.setup_signing(key, sign_outgoing=True, link_id=GCS_LINK_ID, initial_timestamp=signing_timestamp())
    conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    wait_heartbeat(conn, timeout=30)
    return conn


def _param_round_trip(conn) -> float:
    """MIS_TAKEOFF_ALT read back (the vehicle's answer to this request: it handled everything sent before)."""
    conn.mav.param_request_read_send(1, 1, b"MIS_TAKEOFF_ALT", -1)
    return wait_msg(conn, "PARAM_VALUE", lambda m: m.param_id == "MIS_TAKEOFF_ALT", timeout=10).param_value


def _set_param(conn, value: float) -> bytes:
    """PARAM_SET MIS_TAKEOFF_ALT = value as the signed bytes sent (an attacker on the path captures them)."""
    raw = bytes(conn.mav.param_set_encode(1, 1, b"MIS_TAKEOFF_ALT", value, mavlink.MAV_PARAM_TYPE_REAL32)
                .pack(conn.mav))
    conn.write(raw)
    wait_msg(conn, "PARAM_VALUE", lambda m: m.param_id == "MIS_TAKEOFF_ALT" and m.param_value == value, timeout=10)
    return raw


def _frame(msgid: int, payload: bytes, sysid: int = 245, compid: int = 190, key: bytes | None = None,
           link_id: int = GCS_LINK_ID, timestamp: int | None = None) -> bytes:
    """A MAVLink 2 frame of any message id (its CRC with crc_extra 0: a receiver that does not know the id cannot
    check it), signed with ``key`` if given."""
    hdr = bytes([0xFD, len(payload), 0x01 if key is not None else 0, 0, 0, sysid, compid,
                 msgid & 0xFF, (msgid >> 8) & 0xFF, (msgid >> 16) & 0xFF])
    crc = x25crc(hdr[1:] + payload)
    crc.accumulate(bytes([0]))
    frame = hdr + payload + struct.pack("<H", crc.crc)
    if key is None:
        return frame
    ts = signing_timestamp() if timestamp is None else timestamp
    frame += bytes([link_id]) + struct.pack("<Q", ts)[:6]
    return frame + hashlib.sha256(key + frame).digest()[:6]


def _raw_sockets(n: int) -> list[socket.socket]:
    out = []
    for _ in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
        out.append(s)
    return out


def _received_anything(s: socket.socket) -> bool:
    try:
        s.recvfrom(65535)
        return True
    except BlockingIOError:
        return False


def test_a_signed_packet_replayed_on_another_link_is_a_replay(tmp_path):
    """A PARAM_SET captured on link A and replayed unchanged to link B does not take effect again: the stream
    (link id, sysid, compid) already moved past its timestamp, whichever link the packet arrives on."""
    links, a, b = _two_listen_links("--signing-key", KEY.hex())
    attacker = _raw_sockets(1)[0]
    with Sitl(*links, tmp=tmp_path) as sitl:
        gcs = _gcs(a, KEY)
        captured = _set_param(gcs, 7.0)
        _set_param(gcs, 3.0)
        attacker.sendto(captured, ("127.0.0.1", b))     # the old PARAM_SET 7, on the other link
        attacker.sendto(captured, ("127.0.0.1", a))     # and on its own link
        assert _param_round_trip(gcs) == 3.0
        assert _param_round_trip(gcs) == 3.0           # answered after the replays were handled: they did nothing
        assert not _received_anything(attacker)
        sitl.stop()
    assert sitl.stats["signing_rejected"] >= 2 and sitl.stats.get("handler_errors", 0) == 0
    attacker.close()


def test_unknown_ids_are_verified_before_a_sender_becomes_a_peer(tmp_path):
    """Frames of an unknown message id, unsigned, signed with another key, or a correctly signed one of the ground
    station's replayed from elsewhere, from more senders than a link keeps peers, on both links: no sender gets a
    single datagram back, and the ground station keeps its telemetry."""
    links, a, b = _two_listen_links("--signing-key", KEY.hex())
    attackers = _raw_sockets(ATTACKERS)
    with Sitl(*links, tmp=tmp_path) as sitl:
        gcs = _gcs(a, KEY)
        good = _frame(UNKNOWN_ID, bytes(16), key=KEY, timestamp=gcs.mav.signing.timestamp)   # in its stream
        gcs.mav.signing.timestamp += 1
        gcs.write(good)                                  # a genuine signed frame of an unknown id: accepted
        assert _param_round_trip(gcs) == 2.5
        floods = [_frame(UNKNOWN_ID, bytes(16)),                                    # unsigned (16 bytes of payload)
                  _frame(UNKNOWN_ID, bytes(16), key=OTHER_KEY, sysid=77),           # another key
                  good]                                                             # a replay
        for s in attackers:
            for frame in floods:
                for port in (a, b):
                    s.sendto(frame, ("127.0.0.1", port))
        # a client on link B makes sure the flood has been handled, without the ground station on A talking (which
        # would make it the newest peer again)
        probe = _gcs(b, KEY, sysid=246)
        assert _param_round_trip(probe) == 2.5
        drain(gcs)
        for _ in range(20):                              # the ground station is still a peer: telemetry flows
            wait_msg(gcs, "ATTITUDE", timeout=10)
        assert not any(_received_anything(s) for s in attackers)
        sitl.stop()
    st = sitl.stats
    assert st["signing_rejected"] >= ATTACKERS * len(floods) * 2 and st.get("handler_errors", 0) == 0
    assert st["rx_unknown"] == 1                         # only the genuine one counted as a message
    for s in attackers:
        s.close()


def test_setup_signing_from_an_untrusted_link_is_refused(tmp_path):
    """Without a key, an unsigned SETUP_SIGNING from a stranger on link B is refused with a STATUSTEXT; the ground
    station on link A still talks unsigned (it is not locked out)."""
    links, a, b = _two_listen_links()
    with Sitl(*links, tmp=tmp_path) as sitl:
        gcs = _gcs(a)
        stranger = _gcs(b, sysid=246)
        stranger.mav.setup_signing_send(1, 1, list(OTHER_KEY), signing_timestamp())
        text = wait_msg(gcs, "STATUSTEXT", lambda m: "SETUP_SIGNING" in m.text, timeout=10)
        assert text.text == "SETUP_SIGNING refused: link listen1 not trusted"
        assert text.severity == mavlink.MAV_SEVERITY_WARNING
        assert _param_round_trip(gcs) == 2.5            # unsigned, answered: signing is still off
        hb = wait_heartbeat(gcs, timeout=10)
        assert not hb.get_signed()
        sitl.stop()
    assert sitl.stats["setup_signing_refused"] == 1 and "setup_signing" not in sitl.stats


def test_setup_signing_on_a_trusted_link_and_with_the_current_key(tmp_path):
    """``--signing-setup-link listen0``: an unsigned SETUP_SIGNING there turns signing on; afterwards an unsigned
    one from link B is dropped, and one signed with the current key (on any link) changes the key."""
    links, a, b = _two_listen_links("--signing-setup-link", "listen0")
    with Sitl(*links, tmp=tmp_path) as sitl:
        gcs = _gcs(a)
        stranger = _gcs(b, sysid=246)
        gcs.mav.setup_signing_send(1, 1, list(KEY), signing_timestamp())
        gcs.setup_signing(KEY, sign_outgoing=True, link_id=GCS_LINK_ID, initial_timestamp=signing_timestamp())
        assert wait_heartbeat(gcs, timeout=10).get_signed()   # the client now drops anything unsigned
        assert _param_round_trip(gcs) == 2.5
        stranger.mav.setup_signing_send(1, 1, list(OTHER_KEY), signing_timestamp())   # unsigned: dropped
        stranger.mav.param_request_read_send(1, 1, b"MIS_TAKEOFF_ALT", -1)
        assert _param_round_trip(gcs) == 2.5 and _param_round_trip(gcs) == 2.5     # still the first key
        # the key holder changes the key from the untrusted link: signed with the current key, so it is taken
        rotate = _gcs(b, KEY, sysid=247)
        rotate.mav.setup_signing_send(1, 1, list(OTHER_KEY), signing_timestamp())
        rotate.setup_signing(OTHER_KEY, sign_outgoing=True, link_id=2, initial_timestamp=signing_timestamp())
        assert _param_round_trip(rotate) == 2.5
        sitl.stop()
    assert sitl.stats["setup_signing"] == 2 and sitl.stats.get("setup_signing_refused", 0) == 0
