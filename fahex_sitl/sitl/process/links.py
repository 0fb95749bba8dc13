"""The SITL's UDP links: one non-blocking socket per link, its peers, its MAVLink packers and parser.

A link binds a local address and sends to its fixed remote (if any) and to the peers heard on it (the last
:data:`MAX_PEERS`, each kept for :data:`PEER_TIMEOUT_S` of silence), from one socket, so that replies come from the
port clients learnt (PX4 SITL conventions, docs/mavlink.md). A datagram is parsed on its own: MAVLink over UDP
carries whole frames, so a partial frame at its end is dropped rather than allowed to swallow the next datagram.
With a signing key, everything sent is signed and only correctly signed packets are accepted
(:mod:`fahex_sitl.mavlink.signing`): every frame, message ids pymavlink does not know included, is verified before
anything uses it, against one :class:`~fahex_sitl.mavlink.signing.SigningState` that :func:`open_links` gives to
all the links of a vehicle (a packet accepted on one link is a replay on every other). A link named trusted
(``LinkConfig.trusted``, ``--signing-setup-link``) also lets an unsigned SETUP_SIGNING through, and nothing else.
:func:`ready` waits on every link's socket at once.
"""

from __future__ import annotations

import select
import socket
import time
from collections import Counter
from dataclasses import dataclass
from typing import Any, Iterable

from ...config import ConfigError
from ...mavlink.signing import SigningState

# pymavlink is imported when the first link is opened, so that registering the ``run`` sub-command costs the other
# commands nothing.

__all__ = ["LinkConfig", "UdpLink", "open_links", "ready", "MAX_PEERS", "PEER_TIMEOUT_S"]

MAX_PEERS = 8
PEER_TIMEOUT_S = 120.0
_SETUP_SIGNING_ID = 256          # MAVLINK_MSG_ID_SETUP_SIGNING


@dataclass(frozen=True)
class LinkConfig:
    """A UDP link: local address to bind, the fixed remote it sends to (None: only peers that talk), and whether
    the operator trusts it with SETUP_SIGNING (an unsigned one sets the key there)."""

    name: str
    bind: tuple[str, int]
    remote: tuple[str, int] | None = None
    trusted: bool = False


def _bound_socket(cfg: LinkConfig, avoid_ports: frozenset[int]) -> socket.socket:
    """A non-blocking UDP socket bound to ``cfg.bind``.

    A link that binds port 0 takes whatever port the kernel gives, and that may be a port another link of this
    vehicle sends to: a client (MAVSDK, pymavlink ``udpin:``) that binds it next then fails with "address in use"
    and the vehicle talks to itself. Such a port is given back and another one taken.
    """
    for _ in range(64):
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setblocking(False)
        try:
            sock.bind(cfg.bind)
        except OSError as err:
            sock.close()
            raise ConfigError(f"link {cfg.name}", "bind", f"cannot bind UDP {cfg.bind[0]}:{cfg.bind[1]}: "
                                                          f"{err.strerror or err}") from None
        if cfg.bind[1] != 0 or sock.getsockname()[1] not in avoid_ports:
            return sock
        sock.close()
    raise ConfigError(f"link {cfg.name}", "bind", "no free UDP port that is not one of this vehicle's destinations")


class UdpLink:
    """One UDP socket serving one link: receive from anyone, send to the fixed remote and the recent peers."""

    def __init__(self, index: int, cfg: LinkConfig, sysid: int, compid: int = 1, unix_time=None,
                 avoid_ports: frozenset[int] = frozenset(), signing: SigningState | None = None):
        self.index = index
        self.signing = SigningState() if signing is None else signing   # shared by the vehicle's links
        self.unix_time = unix_time or (lambda: time.time())   # the signing clock (Unix s; read at every packet)
        self.cfg = cfg
        self.sock = _bound_socket(cfg, avoid_ports)
        self.local = self.sock.getsockname()
        self.remote = None
        if cfg.remote is not None:
            try:
                self.remote = (socket.gethostbyname(cfg.remote[0]), cfg.remote[1])
            except OSError as err:
                self.sock.close()
                raise ConfigError(f"link {cfg.name}", "remote", f"cannot resolve host {cfg.remote[0]!r}: "
                                                                f"{err.strerror or err}") from None
        self.peers: dict[tuple[str, int], float] = {}
        from pymavlink.dialects.v20 import common as mavlink

        self._header_len = mavlink.HEADER_LEN_V1 + 2
        self.tx = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self._tx_comp: dict[int, Any] = {}   # packers of our other components (the winch), same signing state
        self.rx = mavlink.MAVLink(None)
        self.rx.robust_parsing = True
        self.counters: Counter = Counter()

    def fileno(self) -> int:
        return self.sock.fileno()

    def set_signing(self, key: bytes, timestamp: int | None = None) -> None:
        """MAVLink 2 signing (devguide message_signing.md): sign everything sent, accept only correctly signed
        packets with increasing timestamps, verified against the shared state (a new stream at most one minute
        old). On a trusted link an unsigned SETUP_SIGNING is let through as well."""
        from ...mavlink.signing import SignatureVerifier, signing_timestamp as at

        ts = at(self.unix_time()) if timestamp is None else int(timestamp)
        sg = self.signing
        sg.secret_key = bytes(key)
        sg.timestamp = max(ts, int(sg.timestamp))
        self.tx.signing.secret_key = sg.secret_key
        self.tx.signing.sign_outgoing = True
        self.tx.signing.link_id = self.index & 0xFF
        self.tx.signing.timestamp = max(ts, self.tx.signing.timestamp)
        self.rx.signing.secret_key = sg.secret_key      # pymavlink checks signatures while a key is set
        trusted = self.cfg.trusted
        setup = _SETUP_SIGNING_ID
        self.rx.signing.allow_unsigned_callback = lambda _mav, msgid: trusted and msgid == setup
        self.rx.check_signature = SignatureVerifier(sg, self.unix_time)   # signature before state

    def clear_signing(self) -> None:
        """Signing off: nothing signed, unsigned packets accepted again."""
        self.signing.secret_key = None
        self.tx.signing.secret_key = None
        self.tx.signing.sign_outgoing = False
        self.rx.signing.secret_key = None

    def signing_counters(self) -> dict:
        sg = self.rx.signing
        return {"signing_good": sg.goodsig_count, "signing_bad": sg.badsig_count,
                "signing_rejected": sg.reject_count}

    def receive(self, now: float, limit: int = 256) -> list[tuple[tuple[str, int], bytes]]:
        """Datagrams waiting on the socket (at most ``limit``); their senders become peers."""
        out = []
        for _ in range(limit):
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:      # ICMP port unreachable from an earlier send: nobody listens there
                self.counters["icmp_refused"] += 1
                continue
            except OSError:
                self.counters["recv_errors"] += 1
                break
            if not self.signing.on:    # signed link: only once a packet passed verification (note_peer)
                self.note_peer(addr, now)
            out.append((addr, data))
        return out

    def note_peer(self, addr: tuple[str, int], now: float) -> None:
        """``addr`` talked to us: it gets what this link sends (the last :data:`MAX_PEERS`)."""
        if addr != self.remote:
            self.peers[addr] = now
            if len(self.peers) > MAX_PEERS:
                del self.peers[min(self.peers, key=self.peers.get)]

    def parse(self, data: bytes) -> list[Any]:
        """MAVLink messages in one datagram (bad data and unknown ids are returned as such, to be counted). With
        signing on, a frame of an unknown id is verified here (pymavlink returns it unchecked): one that fails is
        returned as BAD_DATA and counted as pymavlink counts a bad signature."""
        rx = self.rx
        rx.buf = bytearray()
        rx.buf_index = 0
        rx.expected_length = self._header_len
        rx.have_prefix_error = False
        try:
            msgs = rx.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - a parser exception on hostile bytes must not stop the vehicle
            self.counters["parse_exceptions"] += 1
            msgs = []
        if rx.buf_len() > 0:
            self.counters["truncated"] += 1
        if self.signing.on:
            msgs = [self._verified(m) if m.get_type().startswith("UNKNOWN_") else m for m in msgs]
        return msgs

    def _verified(self, msg: Any) -> Any:
        """An unknown-id frame if its signature verifies, else BAD_DATA (pymavlink's counters moved as for a known
        id)."""
        from pymavlink.dialects.v20 import common as mavlink
        from ...mavlink.signing import verify_frame

        sg = self.rx.signing
        frame = bytes(msg.get_msgbuf())
        if verify_frame(frame, self.rx.check_signature):
            sg.goodsig_count += 1
            return msg
        if len(frame) > 2 and frame[0] == 0xFD and frame[2] & 0x01:
            sg.badsig_count += 1
        sg.reject_count += 1
        return mavlink.MAVLink_bad_data(frame, "Invalid signature")

    def targets(self, now: float) -> list[tuple[str, int]]:
        for addr in [a for a, t in self.peers.items() if now - t > PEER_TIMEOUT_S]:
            del self.peers[addr]
        out = [self.remote] if self.remote is not None else []
        out += [a for a in self.peers if a != self.remote]
        return out

    def pack(self, msg: Any) -> bytes:
        """Pack ``msg`` from our autopilot component, or from the component named by its ``src_component``
        attribute (the winch: its own sequence numbers, the link's signing state)."""
        comp = getattr(msg, "src_component", None)
        tx = self.tx if comp is None else self._component_packer(int(comp))
        if tx.signing.sign_outgoing:        # the timestamp follows the clock (fahex_sitl.mavlink.signing)
            from ...mavlink.signing import stamp_outgoing

            tx.signing.timestamp = max(tx.signing.timestamp, int(self.signing.timestamp))
            stamp_outgoing(tx, self.unix_time())
        buf = msg.pack(tx)
        tx.seq = (tx.seq + 1) % 256
        return bytes(buf)

    def _component_packer(self, compid: int) -> Any:
        tx = self._tx_comp.get(compid)
        if tx is None:
            from pymavlink.dialects.v20 import common as mavlink

            tx = self._tx_comp[compid] = mavlink.MAVLink(None, srcSystem=self.tx.srcSystem, srcComponent=compid)
            tx.signing = self.tx.signing
        return tx

    def send(self, buf: bytes, targets: list[tuple[str, int]]) -> None:
        for addr in targets:
            try:
                self.sock.sendto(buf, addr)
                self.counters["tx"] += 1
            except (BlockingIOError, InterruptedError):
                self.counters["tx_dropped"] += 1
            except OSError:
                self.counters["tx_errors"] += 1

    def close(self) -> None:
        self.sock.close()


def open_links(configs: Iterable[LinkConfig], sysid: int) -> list[UdpLink]:
    """One :class:`UdpLink` per configuration, indexed in order, all sharing one signing state; a port-0 link never
    takes a port that one of the links sends to. If one cannot be opened, those already open are closed and its
    ConfigError raised."""
    configs = tuple(configs)
    destinations = frozenset(lc.remote[1] for lc in configs if lc.remote is not None)
    signing = SigningState()
    links: list[UdpLink] = []
    try:
        for i, lc in enumerate(configs):
            links.append(UdpLink(i, lc, sysid, avoid_ports=destinations, signing=signing))
    except BaseException:
        for ln in links:
            ln.close()
        raise
    return links


def ready(socks: list, timeout: float) -> list:
    """The sockets with datagrams waiting, after at most ``timeout`` seconds (one ``select`` for every link)."""
    try:
        return select.select(socks, [], [], timeout)[0]
    except InterruptedError:
        return []
