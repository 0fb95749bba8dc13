"""``fahex-sitl run``: the SITL daemon — the only module that owns sockets.

One process = one vehicle: the closed loop (physics 1 kHz, cascade 500 Hz), the :class:`~.vehicle_logic.Autopilot`
and the :class:`~.mavlink_vehicle.MavlinkVehicle` protocol state machine, served on UDP links.

Links (PX4 SITL conventions, ``px4-rc.mavlink``; instance N shifts the local ports and the API remote by N and uses
sysid N + 1)
    - **GCS link**: local port 18570+N, sends to 127.0.0.1:14550 for every N, as PX4 (QGroundControl, MAVProxy,
      pymavlink ``udpin``).
    - **API link**: local port 14580+N, sends to 127.0.0.1:14540+N (MAVSDK, MAVROS).
    - ``--listen [HOST:]PORT``: server mode: bind PORT and answer whoever talks (clients use ``udpout:``/``udpout://``).
    - ``--out HOST:PORT``: an extra link from an ephemeral local port to HOST:PORT.
    Every link sends to its fixed remote (if any) and to the peers heard on it (the last 8, each kept for 120 s of
    silence), from one socket, so replies come from the port clients learnt. Each link has its own telemetry
    schedule and parameter stream.
The loop
    Handle what arrived on the sockets, advance the closed loop by one compiled call of up to 4–40 ms of simulated
    time when the :class:`~.clock.Pacer` says it is due (``--speedup N``: N × wall clock, ArduPilot's sleep-debt
    pacing; ``--speedup 0``: as fast as possible), run the autopilot's Python logic at :data:`AUTOPILOT_HZ` of
    simulated time (and at least every 20 ms of wall time), run the protocol timers and encode the telemetry that
    is due, then sleep in ``select`` until the next chunk or telemetry message is due or a datagram arrives. While
    the loop has no time to sleep (as fast as possible, or behind), the sockets are checked with one ``select``
    every 0.5 ms of wall time and the protocol timers run every 1 ms, rather than at every call. All MAVLink timing
    is on the wall clock (:class:`~.clock.BootClock`); physics rates never change.
Robustness
    A datagram is parsed on its own (MAVLink over UDP carries whole frames: a partial frame at its end is dropped
    rather than allowed to swallow the next datagram); bad CRCs, garbage and unknown message ids are counted and
    dropped; an exception while handling one message is printed and counted, never fatal.
Logs
    ``--tlog PATH``: every packet sent and received, MAVProxy's format (8-byte big-endian µs Unix time, then the raw
    packet), flushed after every loop iteration so that a killed process leaves a readable file (pymavlink
    ``mavutil.mavlink_connection(PATH)``, ``mavlogdump.py``). One record per packet per direction, as MAVProxy
    writes it: the same message sent on several links at once (a broadcast, or the same telemetry due on each link)
    is recorded once, as packed for the first of them.
    ``--tlog-per-link``: one file per link instead (``PATH`` with the link's name before the suffix,
    ``sitl.gcs.tlog``), each with everything that link sent and received.
    ``--log-dir DIR`` (default ``log``, as PX4 SITL's ``rootfs/log``): a PX4 ULog flight log per arm → disarm
    (:mod:`fahex_sitl.logging.flight_log`), listed and downloaded with LOG_REQUEST_LIST / LOG_REQUEST_DATA and
    served over MAVFTP (:mod:`.file_services`; ``SDLOG_MODE`` -1 turns the logs off).
Console
    Every broadcast STATUSTEXT (arming, modes, takeoff, landing, failsafes, failures, refusals) and every
    MISSION_ITEM_REACHED is printed on stderr with the simulated time, as PX4's console does; ``--quiet`` silences
    these lines with the start-up and summary ones. On a cold numba cache, "compiling the flight code, once: ~N s".
Stopping
    SIGINT/SIGTERM, ``--duration S`` (wall seconds) or ``--sim-duration S`` (simulated seconds) end the loop
    cleanly: logs closed, a summary line on stderr (``--stats-json PATH`` writes it as JSON). A numerically
    diverged simulation ends the run too (reason "diverged", exit status 1).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import select
import signal
import socket
import struct
import sys
import time
import traceback
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..config import ConfigError
from ..control.layout import O_REF_POS
from .addresses import parse_hostport
from .clock import BootClock, Pacer, chunk_ticks
from .geo import DEFAULT_HOME, GeoPoint, LocalFrame, parse_home

# numpy is light; pymavlink, numba and the engine are imported when a daemon is built, so that registering the
# ``run`` sub-command costs the other commands nothing.

__all__ = ["LinkConfig", "DaemonConfig", "UdpLink", "TlogWriter", "SitlDaemon", "add_run_parser", "cmd_run",
           "parse_hostport", "GCS_LOCAL_BASE", "GCS_REMOTE", "API_LOCAL_BASE", "API_REMOTE_BASE"]

GCS_LOCAL_BASE, GCS_REMOTE = 18570, 14550
API_LOCAL_BASE, API_REMOTE_BASE = 14580, 14540
MAX_PEERS = 8
PEER_TIMEOUT_S = 120.0
_MAX_SLEEP_S = 0.02
#: Simulated-time rate of the autopilot's Python logic (modes, mission, failsafes, land detector, battery). PX4 runs
#: its navigator (missions, RTL, geofence) at 20 Hz; the setpoint shaping (speed and acceleration limits) that PX4's
#: flight tasks do at 50 Hz runs here inside the compiled cascade at the control rate (500 Hz), so this rate only
#: decides how soon a waypoint is seen reached or a failsafe acts (within 40 ms of simulated time).
AUTOPILOT_HZ = 25.0
_AP_WALL_S = 0.02       # ... and at least this often on the wall clock (speed-ups below 1)
_POLL_S = 0.0005        # wall seconds between two socket polls while the loop runs without sleeping
_TIMERS_S = 0.001       # wall seconds between two runs of the protocol timers when nothing else is due
_RERUN_PERIOD_S = 0.04  # wall seconds between live rerun frames (25 Hz)
_SEVERITY = {0: "EMERG", 1: "ALERT", 2: "CRIT", 3: "ERROR", 4: "WARN", 5: "NOTICE", 6: "INFO", 7: "DEBUG"}


def _compile_outlook(measured_s: float | None = None) -> tuple[bool, float]:
    """(the numba cache of these sources is still empty, seconds the compile took last time on this machine, else
    40); with ``measured_s``, remember it for next time."""
    import os

    if not os.environ.get("NUMBA_CACHE_DIR"):      # numba's default cache (fahex_sitl always sets one): unknown
        return False, measured_s or 40.0
    cache = Path(os.environ["NUMBA_CACHE_DIR"])
    note = cache.parent / "last_compile_seconds"
    if measured_s is not None:
        try:
            note.parent.mkdir(parents=True, exist_ok=True)
            note.write_text(f"{measured_s:.1f}\n")
        except OSError:
            pass
        return False, measured_s
    cold = not (cache.is_dir() and next(cache.rglob("*.nbi"), None) is not None)
    try:
        estimate = float(note.read_text())
    except (OSError, ValueError):
        estimate = 40.0
    return cold, estimate


def _packet_key(buf: bytes) -> bytes:
    """A packet without its sequence number, checksum and signature: equal for one message packed on two links."""
    if buf[0] == 0xFD:                  # MAVLink 2: magic len incompat compat SEQ sys comp msgid[3] payload
        return bytes(buf[:4]) + bytes(buf[5:10 + buf[1]])
    return bytes(buf[:2]) + bytes(buf[3:6 + buf[1]])     # MAVLink 1: magic len SEQ sys comp msgid payload


@dataclass(frozen=True)
class LinkConfig:
    """A UDP link: local address to bind, and the fixed remote it sends to (None: only peers that talk)."""

    name: str
    bind: tuple[str, int]
    remote: tuple[str, int] | None = None


@dataclass(frozen=True)
class DaemonConfig:
    """Everything ``fahex-sitl run`` needs (built by :func:`config_from_args`)."""

    links: tuple[LinkConfig, ...]
    instance: int = 0
    speedup: float = 1.0
    home: GeoPoint = DEFAULT_HOME
    vehicle: Path | None = None
    controllers: Path | None = None
    mission: Path | None = None
    tlog: Path | None = None
    tlog_per_link: bool = False
    duration_s: float | None = None
    sim_duration_s: float | None = None
    params: tuple[tuple[str, float], ...] = ()
    seed: int = 0
    stats_json: Path | None = None
    quiet: bool = False
    rerun: str | None = None
    signing: bytes | None = None
    payload: bool = False
    log_dir: Path = Path("log")

    @property
    def sysid(self) -> int:
        return self.instance + 1


class TlogWriter:
    """MAVProxy ``.tlog``: for every packet, 8-byte big-endian µs Unix timestamp then the raw bytes."""

    def __init__(self, path: Path, unix_usec):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "wb")
        self._unix_usec = unix_usec
        self.packets = 0

    def write(self, buf: bytes) -> None:
        self._f.write(struct.pack(">Q", self._unix_usec()) + bytes(buf))
        self.packets += 1

    def flush(self) -> None:
        self._f.flush()

    def close(self) -> None:
        if not self._f.closed:
            self._f.flush()
            self._f.close()


def signing_timestamp() -> int:
    """MAVLink signing time now: 10 µs units since 2015-01-01 00:00 UTC (:mod:`fahex_sitl.mavlink.signing`)."""
    from ..mavlink.signing import signing_timestamp as at

    return at()


def signing_key(text: str) -> bytes:
    """A 32-byte key from 64 hex digits, or SHA-256 of a passphrase (as MAVProxy's ``signing setup``)."""
    t = text.strip()
    if len(t) == 64:
        try:
            return bytes.fromhex(t)
        except ValueError:
            pass
    return hashlib.sha256(t.encode()).digest()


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
                 avoid_ports: frozenset[int] = frozenset()):
        self.index = index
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
        packets with increasing timestamps (pymavlink's checks: a new stream at most one minute old)."""
        from ..mavlink.signing import SignatureVerifier, signing_timestamp as at

        ts = at(self.unix_time()) if timestamp is None else int(timestamp)
        self.tx.signing.secret_key = key
        self.tx.signing.sign_outgoing = True
        self.tx.signing.link_id = self.index & 0xFF
        self.tx.signing.timestamp = max(ts, self.tx.signing.timestamp)
        self.rx.signing.secret_key = key
        self.rx.signing.timestamp = max(ts, self.rx.signing.timestamp)
        self.rx.signing.allow_unsigned_callback = lambda _mav, _msgid: False
        self.rx.check_signature = SignatureVerifier(self.rx.signing, self.unix_time)   # signature before state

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
            if self.rx.signing.secret_key is None:    # signed link: only once a packet passed (note_peer)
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
        """MAVLink messages in one datagram (bad data and unknown ids are returned as such, to be counted)."""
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
        return msgs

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
            from ..mavlink.signing import stamp_outgoing

            tx.signing.timestamp = max(tx.signing.timestamp, self.rx.signing.timestamp)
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


@dataclass
class RunSummary:
    """How a run ended and what it did."""

    reason: str
    sim_time_s: float
    wall_time_s: float
    counters: dict = field(default_factory=dict)

    @property
    def rtf(self) -> float:
        return self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else math.inf

    def to_dict(self) -> dict:
        return {"reason": self.reason, "sim_time_s": self.sim_time_s, "wall_time_s": self.wall_time_s,
                "real_time_factor": self.rtf, **self.counters}


class SitlDaemon:
    """The vehicle process: build with a :class:`DaemonConfig`, then :meth:`run` until stopped."""

    def __init__(self, cfg: DaemonConfig, clock: BootClock | None = None):
        cold, estimate = _compile_outlook()     # before the imports: some kernels compile when imported
        self._created = time.perf_counter()
        self._startup_s = math.nan   # construction to "ready" (wall s), set by run()
        import numpy as np

        from ..control.artifact import load_cascade
        from ..mission.files import MissionFileError, load_mission
        from ..model.params import initial_state
        from ..model.vehicle import load_vehicle
        from .engine import ClosedLoop, EngineOptions
        from .mavlink_vehicle import MavlinkVehicle
        from .params import build_param_store
        from ..progress import phase
        from .vehicle_logic import Autopilot

        self.cfg = cfg
        self.clock = clock or BootClock()
        self.log = (lambda *a: None) if cfg.quiet else (lambda *a: print("fahex-sitl:", *a, file=sys.stderr,
                                                                          flush=True))
        vehicle = load_vehicle(cfg.vehicle)
        lim = vehicle.limits
        opts = EngineOptions(max_tilt_deg=lim.max_tilt_deg, max_speed_h=lim.max_speed_h,
                             max_speed_up=lim.max_speed_up, max_speed_down=lim.max_speed_down)
        dt = 1.0 / opts.control_hz
        source = "shipped" if cfg.controllers is None else "directory"
        controllers = load_cascade(cfg.controllers, vehicle_hash=vehicle.hash(), dt=dt)
        self.controller_source = source
        state = initial_state(euler=(0.0, 0.0, math.radians(cfg.home.yaw_deg)))
        self.params = build_param_store(vehicle, sysid=cfg.sysid, speedup=cfg.speedup, control_hz=opts.control_hz,
                                        physics_hz=opts.physics_hz, controller_source=source,
                                        max_accel=opts.max_accel, max_tilt_deg=opts.max_tilt_deg,
                                        max_yaw_rate_deg=opts.max_yaw_rate_deg, flat_limit=opts.flat_limit)
        for name, value in cfg.params:
            if name not in self.params:
                raise ConfigError("--param", name, "unknown parameter")
            res = self.params.set(name, value)
            if not res.ok:
                raise ConfigError("--param", name, res.reason)
        plan = None                     # every mistake in the input is found before the (long) first compile
        if cfg.mission is not None:
            try:
                plan = load_mission(cfg.mission)
            except MissionFileError as err:     # its message already names the file (and the line)
                raise ConfigError(err.source, err.where, err.detail) from None
            except OSError as err:
                raise ConfigError(str(cfg.mission), "", f"cannot read the mission ({err.strerror or err})") from None
        destinations = frozenset(lc.remote[1] for lc in cfg.links if lc.remote is not None)
        self.links = [UdpLink(i, lc, cfg.sysid, avoid_ports=destinations) for i, lc in enumerate(cfg.links)]
        # compile (or load from the cache) the closed loop before announcing "ready": one tick of a throwaway copy
        if cold:
            self.log(f"compiling the flight code, once: ~{estimate:.0f} s (numba; later starts load it from the cache)")
        t0 = time.perf_counter()
        with phase("compiling the flight code", estimate, enabled=cold and not cfg.quiet):
            ClosedLoop(vehicle, controllers, opts, np.random.default_rng(0), state=state).advance_ticks(1)
        if cold:
            _compile_outlook(time.perf_counter() - t0)
            self.log(f"compiled in {time.perf_counter() - t0:.0f} s")
        self.loop = ClosedLoop(vehicle, controllers, opts, np.random.default_rng(cfg.seed), state=state,
                               payload=cfg.payload)
        self.frame = LocalFrame(GeoPoint(cfg.home.lat_deg, cfg.home.lon_deg, cfg.home.alt_m))
        self.autopilot = Autopilot(self.loop, self.params, self.frame)
        if cfg.signing is not None:
            for ln in self.links:
                ln.set_signing(cfg.signing)
        winch = None
        if cfg.payload:                 # the Sect. 5.1 payload and its winch (compid 169)
            from .winch import Winch

            winch = Winch(self.loop, self.clock)
        self.mav = MavlinkVehicle(self.autopilot, self.params, self.clock, sysid=cfg.sysid,
                                  n_links=len(self.links), winch=winch)
        self.mav.on_dropped = self._console   # events during an injected MAVLink signal loss still reach the console
        self.flight_log, self.mav.file_services = _file_services(self, cfg)
        if plan is not None:
            ok, reason = self.mav.preload(plan)
            if not ok:
                raise ConfigError(str(cfg.mission), "", reason)
        self.pacer = Pacer(float(self.params["SIM_SPEEDUP"]))
        self.chunk = chunk_ticks(self.pacer.speedup, self.loop.dt)
        self.tlog: TlogWriter | None = None                         # one file: each packet once per direction
        self.link_tlogs: list[TlogWriter] | None = None             # --tlog-per-link: one file per link
        if cfg.tlog is not None and cfg.tlog_per_link:
            path = Path(cfg.tlog)
            self.link_tlogs = [TlogWriter(path.with_name(f"{path.stem}.{ln.cfg.name}{path.suffix or '.tlog'}"),
                                          self.clock.unix_usec) for ln in self.links]
        elif cfg.tlog is not None:
            self.tlog = TlogWriter(cfg.tlog, self.clock.unix_usec)
        self.tlogs = ([self.tlog] if self.tlog is not None else []) + (self.link_tlogs or [])
        self.counters: Counter = Counter()
        self._stop: str | None = None
        self._errors_shown = 0

    # ------------------------------------------------------------------------------------------------------------------
    def request_stop(self, reason: str) -> None:
        """Ask the loop to end after the current iteration (signal-safe)."""
        if self._stop is None:
            self._stop = reason

    def _console(self, outs: list) -> None:
        """Flight events on stderr, as PX4's console shows them, with the simulated time: every broadcast STATUSTEXT
        (arming, modes, takeoff, landing, failsafes, failures, refusals), every MISSION_ITEM_REACHED, and the lift-off
        (the landed state turning to TAKEOFF)."""
        if self.cfg.quiet:
            return
        for link_index, msg in outs:
            kind = msg.get_type()
            if link_index is not None or kind not in ("STATUSTEXT", "MISSION_ITEM_REACHED", "EXTENDED_SYS_STATE"):
                continue
            if kind == "EXTENDED_SYS_STATE":    # broadcast only when the landed state changes
                if msg.landed_state != 3:       # MAV_LANDED_STATE_TAKEOFF (landing has its own STATUSTEXT)
                    continue
                level, text = "INFO", "Takeoff detected"
            elif kind == "STATUSTEXT":
                text = msg.text.decode("ascii", "replace") if isinstance(msg.text, bytes) else str(msg.text)
                level = _SEVERITY.get(int(msg.severity), "INFO")
                text = text.rstrip("\0")
            else:
                level, text = "INFO", f"Mission item {msg.seq} reached"
            print(f"fahex-sitl: {level:<5} [{self.loop.t:8.2f} s] {text}", file=sys.stderr, flush=True)

    def _log_line(self, text: str) -> None:
        """A flight-log line on the console (PX4: ``INFO [logger] ...``), with the simulated time."""
        if not self.cfg.quiet:
            print(f"fahex-sitl: INFO  [{self.loop.t:8.2f} s] {text}", file=sys.stderr, flush=True)

    def _dispatch(self, outs: list, now: float) -> None:
        self._console(outs)
        self.flight_log.outputs(outs, self.loop.t)
        logged: dict[bytes, int] = {}   # packets of this batch in the tlog (without seq, checksum) -> their link
        for link_index, msg in outs:
            targets = self.links if link_index is None else (self.links[link_index],)
            for ln in targets:
                tg = ln.targets(now)
                if not tg:
                    continue
                try:
                    buf = ln.pack(msg)
                except Exception as err:  # noqa: BLE001 - a bad field value must not stop the vehicle
                    self.counters["pack_errors"] += 1
                    self._show_error(f"cannot pack {msg.get_type()}: {err}")
                    continue
                ln.send(buf, tg)
                self.counters["tx_msgs"] += 1
                if self.tlog is not None:
                    key = _packet_key(buf)
                    if logged.setdefault(key, ln.index) == ln.index:    # not a copy sent on another link
                        self.tlog.write(buf)
                if self.link_tlogs is not None:
                    self.link_tlogs[ln.index].write(buf)

    def _show_error(self, text: str) -> None:
        if self._errors_shown < 20:
            self._errors_shown += 1
            print(f"fahex-sitl: error: {text}", file=sys.stderr, flush=True)

    @staticmethod
    def _ready(socks: list, timeout: float) -> list:
        """The sockets with datagrams waiting, after at most ``timeout`` seconds (one ``select`` for every link)."""
        try:
            return select.select(socks, [], [], timeout)[0]
        except InterruptedError:
            return []

    def _poll(self, now: float, links: list | None = None) -> None:
        """Receive and handle what is waiting on ``links`` (default: every link)."""
        for ln in self.links if links is None else links:
            for addr, data in ln.receive(now):
                self.counters["rx_datagrams"] += 1
                for msg in ln.parse(data):
                    kind = msg.get_type()
                    if kind == "BAD_DATA":
                        self.counters["rx_bad"] += 1
                        self.mav.counters["rx_bad"] += 1
                        continue
                    ln.note_peer(addr, now)
                    if kind.startswith("UNKNOWN_"):
                        self.counters["rx_unknown"] += 1
                        continue
                    self.counters["rx_msgs"] += 1
                    if self.tlog is not None:
                        self.tlog.write(msg.get_msgbuf())
                    if self.link_tlogs is not None:
                        self.link_tlogs[ln.index].write(msg.get_msgbuf())
                    if kind == "SETUP_SIGNING" and msg.target_system in (self.cfg.sysid, 0):
                        self._setup_signing(msg)
                        continue
                    try:
                        outs = self.mav.handle(msg, now, ln.index)
                    except Exception:  # noqa: BLE001 - never crash on one message; say what happened
                        self.counters["handler_errors"] += 1
                        self._show_error(f"while handling {kind}:\n{traceback.format_exc()}")
                        continue
                    self._dispatch(outs, now)

    def _setup_signing(self, msg: Any) -> None:
        """SETUP_SIGNING: a new key for every link (an all-zero key turns signing off). Once signing is on, only a
        correctly signed SETUP_SIGNING gets here: the parser has already rejected the rest."""
        key = bytes(msg.secret_key)
        if not any(key):
            for ln in self.links:
                ln.tx.signing.secret_key = None
                ln.tx.signing.sign_outgoing = False
                ln.rx.signing.secret_key = None
            self.log("signing off (SETUP_SIGNING with a zero key)")
            return
        for ln in self.links:
            ln.set_signing(key, int(msg.initial_timestamp) or None)
        self.counters["setup_signing"] += 1
        self.log("signing on (SETUP_SIGNING)")

    def describe_links(self) -> str:
        parts = []
        for ln in self.links:
            rem = f" -> {ln.remote[0]}:{ln.remote[1]}" if ln.remote else " (answers whoever talks)"
            parts.append(f"{ln.cfg.name} udp {ln.local[0]}:{ln.local[1]}{rem}")
        return "; ".join(parts)

    def _recorder(self):
        """The live rerun view asked for by ``--rerun`` (None without it)."""
        sink = self.cfg.rerun
        if not sink:
            return None
        from ..logging.rerun_log import LiveRecorder

        if sink == "spawn":
            return LiveRecorder(f"fahex_sitl_{self.cfg.sysid}", spawn=True, vehicle=self.loop.vehicle)
        if sink.startswith("rerun"):
            return LiveRecorder(f"fahex_sitl_{self.cfg.sysid}", connect=sink, vehicle=self.loop.vehicle)
        return LiveRecorder(f"fahex_sitl_{self.cfg.sysid}", save_path=sink, vehicle=self.loop.vehicle)

    def run(self) -> RunSummary:
        """Run until stopped; returns the summary (also printed on stderr)."""
        cfg = self.cfg
        clock = self.clock
        loop, ap, mav = self.loop, self.autopilot, self.mav
        recorder, last_frame = self._recorder(), -math.inf   # before "ready": importing rerun takes seconds
        start_wall = clock.now()
        self._startup_s = time.perf_counter() - self._created
        deadline = start_wall + cfg.duration_s if cfg.duration_s is not None else math.inf
        speed = "as fast as possible" if self.pacer.as_fast_as_possible else f"{self.pacer.speedup:g}x"
        self.log(f"sysid {cfg.sysid}, {speed}, controllers: {self.controller_source}; {self.describe_links()}")
        self.log("ready")
        socks = [ln.sock for ln in self.links]
        by_sock = {ln.sock: ln for ln in self.links}
        ap_period = 1.0 / AUTOPILOT_HZ
        next_ap, last_ap_wall = loop.t, -math.inf   # the autopilot's next update (sim time), its last (wall)
        next_poll = next_mav = -math.inf            # wall times of the next socket poll and protocol-timer run
        ready: list = socks
        tlog_written = 0
        pc = time.perf_counter   # where the wall time goes (summary "time_*_s"; a few clock reads per iteration)
        spent = dict.fromkeys(("physics", "autopilot", "mavlink_in", "mavlink_out", "sleep"), 0.0)
        try:
            while self._stop is None:
                now = clock.now()
                if now >= deadline:
                    self._stop = "duration"
                    break
                if cfg.sim_duration_s is not None and loop.t >= cfg.sim_duration_s - 0.5 * loop.dt:
                    self._stop = "sim_duration"
                    break
                t0 = pc()
                if ready is None and now >= next_poll:
                    ready = self._ready(socks, 0.0)
                if ready is not None:
                    if ready:
                        self._poll(now, [by_sock[s] for s in ready])
                        next_mav = -math.inf   # answers and their consequences go out in this iteration
                    ready, next_poll = None, now + _POLL_S
                    spent["mavlink_in"] += pc() - t0
                sp = float(self.params["SIM_SPEEDUP"])
                if sp != self.pacer.speedup:
                    self.pacer.speedup = sp
                    self.chunk = chunk_ticks(sp, loop.dt)
                    self.log(f"speed-up now {'as fast as possible' if sp <= 0 else f'{sp:g}x'}")
                now = clock.now()
                try:
                    events = []
                    if self.pacer.wait(loop.t, now) <= 0.0:
                        # one compiled call up to the chunk's end or the autopilot's next update, whichever is first
                        n = min(self.chunk, max(1, int(round((next_ap - loop.t) / loop.dt))))
                        t0 = pc()
                        loop.advance_ticks(n)
                        t1 = pc()
                        spent["physics"] += t1 - t0
                        if loop.diverged:
                            self._stop = "diverged"
                        if loop.t >= next_ap - 0.5 * loop.dt or now - last_ap_wall >= _AP_WALL_S:
                            events = ap.update(loop.t, now)
                            self.flight_log.update(loop.t)
                            spent["autopilot"] += pc() - t1
                            next_ap = max(next_ap + ap_period, loop.t + 0.5 * loop.dt)
                            last_ap_wall = now
                            if recorder is not None and now - last_frame >= _RERUN_PERIOD_S:
                                recorder.log_state(loop.t, loop.y, ref_pos=loop.out[O_REF_POS:O_REF_POS + 3])
                                last_frame = now
                    t0 = pc()
                    if events or now >= next_mav:
                        outs = mav.tick(now, events)
                        next_mav = min(now + _TIMERS_S, mav.next_due())
                    else:
                        outs = []
                except Exception:  # noqa: BLE001 - a bug in one update must not take the vehicle down
                    self.counters["loop_errors"] += 1
                    self._show_error(f"in the vehicle loop:\n{traceback.format_exc()}")
                    outs = []
                if outs:
                    self._dispatch(outs, now)
                spent["mavlink_out"] += pc() - t0
                written = sum(tl.packets for tl in self.tlogs)
                if written != tlog_written:  # flush only after new packets (no syscall per loop turn)
                    for tl in self.tlogs:
                        tl.flush()
                    tlog_written = written
                now = clock.now()
                wait = self.pacer.wait(loop.t, now)
                if wait > 0.0:
                    wait = min(wait, mav.next_due() - now, _MAX_SLEEP_S)
                if wait > 0.0:
                    t0 = pc()
                    ready = self._ready(socks, wait)   # sleeps until a datagram arrives or the wait is over
                    spent["sleep"] += pc() - t0
        finally:
            wall = clock.now() - start_wall
            reason = self._stop or "error"
            counters = dict(self.counters)
            for ln in self.links:
                for k, v in ln.counters.items():
                    counters[f"{ln.cfg.name}_{k}"] = counters.get(f"{ln.cfg.name}_{k}", 0) + v
                if ln.rx.signing.secret_key is not None:
                    for k, v in ln.signing_counters().items():
                        counters[k] = counters.get(k, 0) + v
            counters.update({f"mav_{k}": v for k, v in mav.counters.items()})
            counters["pacer_overruns"] = self.pacer.overruns
            counters.update({f"time_{k}_s": v for k, v in spent.items()})
            counters["time_other_s"] = max(0.0, wall - sum(spent.values()))
            counters["startup_s"] = self._startup_s
            counters["flight_log_errors"] = self.flight_log.errors
            summary = RunSummary(reason, float(loop.t), wall, counters)
            self.flight_log.close()
            for tl in self.tlogs:
                tl.close()
            if recorder is not None:
                recorder.close()
            for ln in self.links:
                ln.close()
            self.log(f"stopped ({reason}): {loop.t:.1f} s simulated in {wall:.1f} s "
                     f"(real-time factor {summary.rtf:.1f}), received {counters.get('rx_msgs', 0)} messages "
                     f"({counters.get('rx_bad', 0)} bad, {counters.get('rx_unknown', 0)} unknown), "
                     f"sent {counters.get('tx_msgs', 0)}")
            if cfg.stats_json is not None:
                Path(cfg.stats_json).write_text(json.dumps(summary.to_dict(), indent=1, sort_keys=True))
        return summary


def _file_services(daemon: "SitlDaemon", cfg: DaemonConfig):
    """The flight logger and the file services (logs, MAVFTP) of a daemon."""
    from ..logging.flight_log import FlightLogger
    from ..mission.files import PlannedHome, format_plan
    from .file_services import FileServices, params_file
    from .mavlink_vehicle import FLIGHT_SW_VERSION

    ap, mav = daemon.autopilot, daemon.mav
    logger = FlightLogger(ap, daemon.params, cfg.log_dir, sw_version=FLIGHT_SW_VERSION, sysid=cfg.sysid,
                          announce=getattr(daemon, "_log_line", None))

    def plan() -> bytes:
        h = ap.home
        return format_plan(mav.mission_server.mission, PlannedHome(h.lat_deg, h.lon_deg, h.alt_m)).encode()

    files = {"parameters.params": lambda: params_file(daemon.params, cfg.sysid), "mission.plan": plan}
    return logger, FileServices(cfg.log_dir, cfg.sysid, files=files,
                                active_log=lambda: logger.path if logger.active else None, sync_log=logger.flush)


# ---- command line ------------------------------------------------------------------------------------------------
def _signing_from_args(args) -> bytes | None:
    if args.signing_key is not None and args.signing_key_file is not None:
        raise ConfigError("--signing-key", "", "give --signing-key or --signing-key-file, not both")
    if args.signing_key_file is not None:
        try:
            text = Path(args.signing_key_file).read_text(encoding="utf-8")
        except OSError as exc:
            raise ConfigError(str(args.signing_key_file), "", f"cannot read the signing key ({exc.strerror})") from None
        if not text.strip():
            raise ConfigError(str(args.signing_key_file), "", "the signing key file is empty")
        return signing_key(text)
    if args.signing_key is not None:
        if not args.signing_key.strip():
            raise ConfigError("--signing-key", "", "empty key")
        return signing_key(args.signing_key)
    return None


def add_run_parser(sub) -> argparse.ArgumentParser:
    """Register ``fahex-sitl run`` on an argparse sub-parser collection."""
    p = sub.add_parser("run", help="run the SITL: a MAVLink vehicle on UDP (PX4 hexarotor)",
                       description="Run the simulated vehicle and serve MAVLink on UDP (PX4 ports by default).")
    p.add_argument("--vehicle", type=Path, default=None, help="vehicle YAML (default: the shipped one)")
    p.add_argument("--controllers", type=Path, default=None,
                   help="directory of controller artifacts (default: the shipped fahex_sitl/data/controllers)")
    p.add_argument("--speedup", type=float, default=1.0,
                   help="simulated seconds per wall second (default 1; 0 = as fast as possible)")
    p.add_argument("--instance", type=int, default=0,
                   help="instance N (0..253): sysid N+1, GCS link on local port 18570+N and API link 14580+N -> "
                        "14540+N; the GCS link still sends to 14550 for every N, as PX4 does (default 0)")
    p.add_argument("--home", type=str, default=None, metavar="LAT,LON,ALT[,YAW]",
                   help="start position and heading (default PX4's 47.397742,8.545594,488,0); write "
                        "--home=LAT,... when LAT is negative")
    p.add_argument("--mission", type=Path, default=None, help="preload a mission (QGC WPL 110 or .plan)")
    p.add_argument("--tlog", type=Path, default=None,
                   help="write a MAVProxy-format .tlog: every packet once per direction")
    p.add_argument("--log-dir", type=Path, default=Path("log"), metavar="DIR",
                   help="where the PX4 ULog flight logs go, one per arm -> disarm (default: ./log, as PX4 SITL)")
    p.add_argument("--tlog-per-link", action="store_true",
                   help="with --tlog: one file per link instead (sitl.tlog -> sitl.gcs.tlog, sitl.api.tlog, ...)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S wall-clock seconds")
    p.add_argument("--sim-duration", type=float, default=None, metavar="S",
                   help="stop after S simulated seconds (soak runs)")
    p.add_argument("--listen", action="append", default=[], metavar="[HOST:]PORT",
                   help="server link: bind PORT and answer whoever talks (repeatable)")
    p.add_argument("--out", action="append", default=[], metavar="HOST:PORT",
                   help="extra link sending to HOST:PORT (repeatable)")
    p.add_argument("--no-gcs", action="store_true", help="no GCS link (18570+N -> 14550)")
    p.add_argument("--no-api", action="store_true", help="no API link (14580+N -> 14540+N)")
    p.add_argument("--gcs-remote", type=str, default=None, metavar="HOST:PORT",
                   help="where the GCS link sends (default 127.0.0.1:14550)")
    p.add_argument("--api-remote", type=str, default=None, metavar="HOST:PORT",
                   help="where the API link sends (default 127.0.0.1:14540+N)")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="set a parameter at start-up (repeatable), e.g. RTL_RETURN_ALT=15")
    from ..cli import seed_int

    p.add_argument("--seed", type=seed_int, default=0, help="seed of sensor noise and turbulence (>= 0)")
    p.add_argument("--stats-json", type=Path, default=None, help="write the run summary as JSON at exit")
    p.add_argument("--quiet", action="store_true",
                   help="nothing on stderr but errors: no start-up, flight-event and summary lines")
    p.add_argument("--signing-key", type=str, default=None, metavar="KEY",
                   help="MAVLink 2 signing: 64 hex digits, or a passphrase (key = SHA-256, as MAVProxy's 'signing "
                        "setup'); unsigned, wrongly signed and replayed packets are then rejected and counted")
    p.add_argument("--signing-key-file", type=Path, default=None, metavar="FILE",
                   help="the same, read from a file (keeps the key off the command line)")
    p.add_argument("--payload", action="store_true",
                   help="fly the cable-suspended payload (paper Sect. 5.1) on its winch, MAVLink component 169 "
                        "(MAV_CMD_DO_WINCH, WINCH_STATUS)")
    p.add_argument("--rerun", type=str, default=None, metavar="SINK",
                   help="live rerun view: 'spawn' (start a viewer), a rerun+http:// address, or FILE.rrd")
    p.set_defaults(func=cmd_run)
    return p


def config_from_args(args: argparse.Namespace) -> DaemonConfig:
    """Validate the command line into a :class:`DaemonConfig` (ConfigError with one line on mistakes)."""
    n = int(args.instance)
    if not 0 <= n <= 253:
        raise ConfigError("--instance", "", f"must be 0..253, got {n}")
    if not (math.isfinite(args.speedup) and 0 <= args.speedup <= 1000):
        raise ConfigError("--speedup", "", f"must be 0..1000 (0: as fast as possible), got {args.speedup}")
    try:
        home = parse_home(args.home) if args.home else DEFAULT_HOME
        links = []
        if not args.no_gcs:
            remote = parse_hostport(args.gcs_remote) if args.gcs_remote else ("127.0.0.1", GCS_REMOTE)
            links.append(LinkConfig("gcs", ("0.0.0.0", GCS_LOCAL_BASE + n), remote))
        if not args.no_api:
            remote = parse_hostport(args.api_remote) if args.api_remote else ("127.0.0.1", API_REMOTE_BASE + n)
            links.append(LinkConfig("api", ("0.0.0.0", API_LOCAL_BASE + n), remote))
        for i, spec in enumerate(args.listen):
            links.append(LinkConfig(f"listen{i}", parse_hostport(spec, "0.0.0.0"), None))
        for i, spec in enumerate(args.out):
            links.append(LinkConfig(f"out{i}", ("0.0.0.0", 0), parse_hostport(spec)))
    except ValueError as err:
        raise ConfigError("command line", "", str(err)) from None
    if not links:
        raise ConfigError("command line", "", "no link left (--no-gcs and --no-api without --listen/--out)")
    for lc in links:                     # before the compile, not after it
        if lc.remote is not None:
            try:
                socket.gethostbyname(lc.remote[0])
            except OSError as err:
                raise ConfigError(f"link {lc.name}", "remote", f"cannot resolve host {lc.remote[0]!r}: "
                                                               f"{err.strerror or err}") from None
    params = []
    for spec in args.param:
        name, eq, value = spec.partition("=")
        try:
            if not eq:
                raise ValueError
            params.append((name.strip(), float(value)))
        except ValueError:
            raise ConfigError("--param", spec, "expected NAME=VALUE with a number") from None
    if Path(args.log_dir).exists() and not Path(args.log_dir).is_dir():
        raise ConfigError("--log-dir", str(args.log_dir), "not a directory")
    if args.tlog_per_link and args.tlog is None:
        raise ConfigError("--tlog-per-link", "", "needs --tlog PATH (the per-link files are named after it)")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ConfigError("--duration", "", f"must be > 0 seconds, got {args.duration}")
    if args.sim_duration is not None and not (math.isfinite(args.sim_duration) and args.sim_duration > 0):
        raise ConfigError("--sim-duration", "", f"must be > 0 seconds, got {args.sim_duration}")
    return DaemonConfig(links=tuple(links), instance=n, speedup=float(args.speedup), home=home,
                        vehicle=args.vehicle, controllers=args.controllers,
                        mission=args.mission, tlog=args.tlog, tlog_per_link=bool(args.tlog_per_link),
                        duration_s=args.duration, sim_duration_s=args.sim_duration, params=tuple(params),
                        seed=int(args.seed),
                        stats_json=args.stats_json, quiet=bool(args.quiet), rerun=args.rerun,
                        signing=_signing_from_args(args), payload=bool(getattr(args, "payload", False)),
                        log_dir=Path(args.log_dir))


def cmd_run(args: argparse.Namespace) -> int:
    """``fahex-sitl run``: build the daemon, run it until SIGINT/SIGTERM or ``--duration``."""
    cfg = config_from_args(args)
    daemon = SitlDaemon(cfg)

    def on_signal(signum, _frame):
        daemon.request_stop(signal.Signals(signum).name)

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        summary = daemon.run()
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
    return 1 if summary.reason == "diverged" else 0
