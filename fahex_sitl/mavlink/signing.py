"""MAVLink 2 message signing, by the MAVLink spec (devguide ``guide/message_signing.md``): the clock of the transmit
timestamp, one vehicle's receive state shared by all its links, a verifier that checks the signature before it
changes any state, and the policy for SETUP_SIGNING.

Transmit
    Before each packet the timestamp is set to ``max(last + 1, now)``, ``now`` in 10 µs units since
    2015-01-01 00:00 UTC (:func:`signing_timestamp`), so it follows the wall clock (a GCS holding the key accepts a
    new stream only if it is at most one minute behind its own clock) and still increases by at least one per packet.
    :func:`stamp_outgoing` does it on a pymavlink ``MAVLink`` object, whose ``sign_packet`` then signs with it and
    adds one.
Receive
    :class:`SignatureVerifier` replaces pymavlink's ``MAVLink.check_signature`` (which records the stream's timestamp
    before it compares the signature, so one forged packet with the ids of a real ground station and a future
    timestamp locked that station out). Here the signature is checked first; only a correctly signed packet is then
    checked for freshness (a known stream ``(link id, sysid, compid)`` must increase its timestamp; a new stream may
    be at most one minute older than the local time, ``max(clock, newest timestamp accepted)``), and only a packet
    that passes both moves that stream's replay floor and the local timestamp. A rejected packet leaves every stream,
    every floor and the local timestamp exactly as they were.
Streams
    The replay state (:class:`SigningState`: the key, each stream's floor, the local timestamp) belongs to the
    vehicle, not to a link: every link of a vehicle verifies against the same one, so a signed packet that was
    accepted on one link is a replay on every other (the spec keys a stream on ``(link id, sysid, compid)``, the
    link id being the sender's, carried in the signature). :func:`verify_frame` checks frames pymavlink returns
    without checking them (message ids it does not know).
SETUP_SIGNING
    :func:`setup_signing_refusal`: a new key (or an all-zero key, signing off) is taken from a SETUP_SIGNING signed
    with the current key, or from any SETUP_SIGNING on a link the operator named trusted; anything else is refused.
"""

from __future__ import annotations

import hashlib
import hmac
import struct
import time
from typing import Callable

__all__ = ["SIGNING_EPOCH_UNIX", "NEW_STREAM_WINDOW", "signing_timestamp", "stamp_outgoing", "SignatureVerifier",
           "SigningState", "verify_frame", "setup_signing_refusal", "signing_key"]

#: 2015-01-01 00:00:00 UTC, the epoch of signing timestamps.
SIGNING_EPOCH_UNIX = 1420070400.0
#: How far (10 µs units: one minute) a new stream's first timestamp may lag the local time.
NEW_STREAM_WINDOW = 6_000_000
_TS = struct.Struct("<IH")      # the 48-bit timestamp: low 32 bits, high 16 bits
_MAGIC_V2, _IFLAG_SIGNED, _SIGNATURE_LEN = 0xFD, 0x01, 13


def signing_key(text: str) -> bytes:
    """A 32-byte key from 64 hex digits, or SHA-256 of a passphrase (as MAVProxy's ``signing setup``)."""
    t = text.strip()
    if len(t) == 64:
        try:
            return bytes.fromhex(t)
        except ValueError:
            pass
    return hashlib.sha256(t.encode()).digest()


def signing_timestamp(unix_s: float | None = None) -> int:
    """Signing time of a Unix time (default now): 10 µs units since 2015-01-01 00:00 UTC."""
    t = time.time() if unix_s is None else float(unix_s)
    return max(0, int((t - SIGNING_EPOCH_UNIX) * 1e5))


def stamp_outgoing(mav, unix_s: float) -> None:
    """Set the transmit timestamp of pymavlink ``MAVLink`` ``mav`` to ``max(last + 1, now)`` before a packet
    (pymavlink's ``sign_packet`` leaves ``last + 1`` in it after each packet)."""
    sg = mav.signing
    sg.timestamp = max(int(sg.timestamp), signing_timestamp(unix_s))


class SigningState:
    """The receive side of one vehicle's signing, shared by all its links (module docstring, "Streams"). The
    attributes are named as pymavlink's ``MAVLinkSigning`` names them, so that :class:`SignatureVerifier` takes
    either.

    Attributes
    ----------
    secret_key : the 32-byte key, or None (signing off).
    stream_timestamps : ``(link id, sysid, compid) → newest timestamp accepted`` (the replay floor of each stream).
    timestamp : the local timestamp: the newest accepted, or set with the key (10 µs units since 2015).
    """

    def __init__(self) -> None:
        self.secret_key: bytes | None = None
        self.stream_timestamps: dict[tuple[int, int, int], int] = {}
        self.timestamp = 0

    @property
    def on(self) -> bool:
        return self.secret_key is not None


class SignatureVerifier:
    """``check_signature(msgbuf, src_system, src_component) -> bool`` for a pymavlink ``MAVLink`` receiver.

    Parameters
    ----------
    signing : the state verified against (key, ``stream_timestamps``, ``timestamp``): a :class:`SigningState`
        shared by the vehicle's links, or a receiver's own ``MAVLinkSigning``.
    unix_time : wall clock in Unix seconds (tests pass a fake).
    """

    def __init__(self, signing, unix_time: Callable[[], float] = time.time):
        self.signing = signing
        self.unix_time = unix_time

    def __call__(self, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        sg = self.signing
        key = sg.secret_key
        if key is None or len(msgbuf) < 13:
            return False
        expected = hashlib.sha256(bytes(key) + bytes(msgbuf[:-6])).digest()[:6]
        if not hmac.compare_digest(expected, bytes(msgbuf[-6:])):
            return False                                   # forged or corrupted: nothing changes
        lo, hi = _TS.unpack(bytes(msgbuf[-12:-6]))
        stamp = lo + (hi << 32)
        stream = (int(msgbuf[-13]), int(src_system), int(src_component))
        floor = sg.stream_timestamps.get(stream)
        if floor is not None:
            if stamp <= floor:
                return False                               # a replay, or an old packet of a known stream
        elif stamp + NEW_STREAM_WINDOW < max(int(sg.timestamp), signing_timestamp(self.unix_time())):
            return False                                   # a new stream more than a minute in the past
        sg.stream_timestamps[stream] = stamp
        sg.timestamp = max(int(sg.timestamp), stamp)
        return True


def verify_frame(frame: bytes, verify: Callable[[bytearray, int, int], bool]) -> bool:
    """Whether a whole MAVLink frame that pymavlink returned unverified (an unknown message id) carries a valid,
    fresh signature: a MAVLink 2 frame with the signed flag whose signature ``verify`` accepts. MAVLink 1 and
    unsigned frames are not."""
    buf = bytearray(frame)
    if len(buf) < 10 + 2 + _SIGNATURE_LEN or buf[0] != _MAGIC_V2 or not buf[2] & _IFLAG_SIGNED:
        return False
    if buf[1] != len(buf) - (10 + 2 + _SIGNATURE_LEN):
        return False
    return bool(verify(buf, int(buf[5]), int(buf[6])))


def setup_signing_refusal(signing_on: bool, trusted_link: bool, link_name: str) -> str | None:
    """Why a SETUP_SIGNING that reached the vehicle is refused, or None to take its key.

    A link's receiver passes only correctly signed packets once signing is on (an unsigned SETUP_SIGNING as well on
    a trusted link), so one that arrives while signing is on is either signed with the current key or from a
    trusted link; while signing is off, only a trusted link may set a key: otherwise the first sender would lock
    every other ground station out.
    """
    if signing_on or trusted_link:
        return None
    return f"SETUP_SIGNING refused: link {link_name} not trusted"
