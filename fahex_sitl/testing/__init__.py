"""Scripted flights in your own tests: start a real ``fahex-sitl run`` process on free UDP ports and talk to it.

With pytest (the plugin is registered by installing the package), ask for the ``fahex_sitl`` fixture: a factory
that starts one vehicle per call and stops every vehicle when the test ends::

    def test_takeoff(fahex_sitl):
        v = fahex_sitl(speedup=10, params={"MIS_TAKEOFF_ALT": 5})
        conn = v.connect()                      # pymavlink connection, vehicle heartbeat already seen
        ...

Outside pytest, the same class is a context manager::

    with fahex_sitl.testing.Sitl(speedup=10) as v:
        conn = mavutil.mavlink_connection(v.pymavlink_url)
        conn.wait_heartbeat()

Each vehicle gets its own links: the SITL sends to ``127.0.0.1:P`` (pymavlink listens there: ``udpin:``) and to
``127.0.0.1:Q`` (MAVSDK: ``udpin://``), P and Q free ports picked at start, so that it never touches PX4's
14550/14540 and any number can fly at once. Readiness is the daemon's "ready" line (after the flight code is
compiled or loaded from numba's cache: the very first start on a machine takes ~15-50 s). On Linux the process is
forked from this process's pre-loaded launcher (:mod:`.launcher`), so that a start costs ~0.1 s of CPU, not ~1.7 s. The daemon's stderr goes to ``log_path``, every packet in both directions to ``tlog_path``, and
``stop()`` (SIGTERM, as Ctrl-C) leaves the run summary in ``stats``.

Importing this module sets ``MAVLINK20=1`` unless set (the SITL speaks MAVLink 2, and pymavlink picks its wire
version from that variable when it is first imported).
"""

from __future__ import annotations

import itertools
import json
import os
import random
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any, Mapping

os.environ.setdefault("MAVLINK20", "1")

from .launcher import LaunchedProcess, fork_enabled, launcher_for  # noqa: E402 - after MAVLINK20

__all__ = ["Sitl", "SitlError", "free_udp_port", "sitl_command"]

READY_LINE = b"fahex-sitl: ready"
_SYSIDS = itertools.count(1)


class SitlError(RuntimeError):
    """The SITL did not start (its stderr is in the message) or could not be stopped."""


def _ephemeral_ports() -> tuple[int, int]:
    """The range the kernel hands out to sockets bound to port 0 (Linux's default where it cannot be read)."""
    try:
        lo, hi = (int(x) for x in Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split())
        return lo, hi
    except (OSError, ValueError):
        return 32768, 60999


_PORT_PICKER = random.Random(f"{os.getpid()}-{time.time_ns()}")
_LOWEST_PICKED_PORT = 20000


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port nobody is bound to right now on ``host``, below the kernel's ephemeral range.

    The port is free when picked but not held: a client binds it later. A port from the ephemeral range could in
    the meantime be handed by the kernel to any socket bound to port 0 (another vehicle's link, a test in another
    worker), so ports are picked at random below that range, where the kernel never hands them out.
    """
    lo, _ = _ephemeral_ports()
    candidates = range(_LOWEST_PICKED_PORT, lo) if lo - _LOWEST_PICKED_PORT >= 1000 else range(0)
    for _ in range(200 if candidates else 0):
        port = _PORT_PICKER.choice(candidates)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind((host, port))
            except OSError:
                continue
            return port
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def sitl_command() -> list[str]:
    """How to start ``fahex-sitl``: the console script beside this interpreter, else ``python -m fahex_sitl.cli``."""
    script = Path(sys.executable).parent / "fahex-sitl"
    if script.exists():
        return [str(script)]
    found = shutil.which("fahex-sitl")
    if found and Path(found).resolve().parent == Path(sys.executable).resolve().parent:
        return [found]
    return [sys.executable, "-m", "fahex_sitl.cli"]


def _home_arg(home: Any) -> str:
    if isinstance(home, str):
        return home
    values = [float(x) for x in home]
    if len(values) not in (3, 4):
        raise ValueError(f"home: expected (lat, lon, alt[, yaw]), got {home!r}")
    return ",".join(f"{x:.9g}" for x in values)


class Sitl:
    """One simulated vehicle: a ``fahex-sitl run`` subprocess on its own free ports.

    Parameters
    ----------
    speedup : simulated seconds per wall second (0: as fast as possible).
    mission : a mission to preload: a file (QGC WPL 110 or ``.plan``) or a :class:`~fahex_sitl.mission.items.Mission`.
    params : parameters set at start-up, ``{"RTL_RETURN_ALT": 15, ...}`` (an unknown name fails the start).
    vehicle : a vehicle YAML (default: the shipped one).
    signing_key : MAVLink 2 signing: 32 bytes, 64 hex digits, or a passphrase (key = SHA-256, as MAVProxy's
        ``signing setup``). ``key`` is then the 32-byte key for your client (``connect()`` sets it up).
    home : start position, ``(lat, lon, alt_amsl[, yaw_deg])`` or ``"lat,lon,alt[,yaw]"``.
    sysid : MAVLink system id (default: 1, 2, 3, ... in the order vehicles are made in this process).
    workdir : where the tlog, the daemon log, the stats and the flight logs go (default: a new temporary directory).
    extra_args : more ``fahex-sitl run`` options, e.g. ``("--seed", "3")``.
    links : ``fahex-sitl run`` link options to use instead of the two ``--out`` links, e.g. ``["--listen", "5760"]``
        or ``[]`` for PX4's default ports; ``pymavlink_url`` and ``mavsdk_url`` (and ``connect()``) are then None.
    ready_timeout : seconds to wait for "ready" (the first start compiles the flight code).
    fork : start the vehicle as a child of this process's pre-loaded launcher (:mod:`.launcher`: ~0.1 s instead of
        ~1.7 s of start-up CPU, the same ``fahex-sitl run``), or as a fresh process (False). Default: on Linux,
        unless ``FAHEX_SITL_FORK=0``.

    Attributes
    ----------
    pymavlink_url, mavsdk_url : connection strings for ``mavutil.mavlink_connection`` and MAVSDK's
        ``add_any_connection`` (each link has one client: both listen on a port the vehicle sends to).
    sysid : the vehicle's MAVLink system id.
    tlog_path, log_path : the ``.tlog`` of every packet in both directions, and the daemon's stderr.
    log_dir : the ``--log-dir`` of the ULog flight logs (``workdir/log``).
    stats : the run summary (dict, as ``--stats-json``) once stopped, else None.
    returncode : the exit status once stopped, else None.
    """

    def __init__(self, speedup: float = 1.0, mission: Any = None, params: Mapping[str, float] | None = None,
                 vehicle: str | os.PathLike | None = None, signing_key: bytes | str | None = None,
                 home: Any = None, *, sysid: int | None = None, workdir: str | os.PathLike | None = None,
                 extra_args: tuple[str, ...] | list[str] = (), links: list[str] | tuple[str, ...] | None = None,
                 ready_timeout: float = 300.0, fork: bool | None = None):
        self.fork = fork_enabled() if fork is None else bool(fork)
        self.sysid = int(sysid) if sysid is not None else (next(_SYSIDS) - 1) % 254 + 1
        if not 1 <= self.sysid <= 254:
            raise ValueError(f"sysid must be 1..254, got {self.sysid}")
        self.speedup = float(speedup)
        self._own_dir = workdir is None
        self.workdir = Path(tempfile.mkdtemp(prefix=f"fahex_sitl_{self.sysid}_") if workdir is None else workdir)
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.tlog_path = self.workdir / f"sitl_{self.sysid}.tlog"
        self.log_path = self.workdir / f"sitl_{self.sysid}.log"
        self.stats_path = self.workdir / f"sitl_{self.sysid}_stats.json"
        self.log_dir = self.workdir / "log"
        self.key: bytes | None = None
        self.ready_timeout = float(ready_timeout)
        self.stats: dict | None = None
        self.returncode: int | None = None
        self.proc: subprocess.Popen | LaunchedProcess | None = None
        self._ready = threading.Event()
        self._saw_ready = False
        self._reader: threading.Thread | None = None
        self._log_lock = threading.Lock()
        self._log = b""

        self.pymavlink_url: str | None = None
        self.mavsdk_url: str | None = None
        if links is None:
            pymavlink_port = free_udp_port()
            mavsdk_port = free_udp_port()
            while mavsdk_port == pymavlink_port:
                mavsdk_port = free_udp_port()
            self.pymavlink_url = f"udpin:127.0.0.1:{pymavlink_port}"
            self.mavsdk_url = f"udpin://127.0.0.1:{mavsdk_port}"
            links = ["--no-gcs", "--no-api", "--out", f"127.0.0.1:{pymavlink_port}", "--out",
                     f"127.0.0.1:{mavsdk_port}"]
        # the caller's options come last, so that they win (argparse keeps the last value of an option)
        args = ["run", "--instance", str(self.sysid - 1), "--speedup", f"{self.speedup:g}",
                "--tlog", str(self.tlog_path), "--stats-json", str(self.stats_path),
                "--log-dir", str(self.log_dir), *map(str, links)]
        if mission is not None:
            args += ["--mission", str(self._mission_file(mission))]
        for name, value in (params or {}).items():
            args += ["--param", f"{name}={float(value):.9g}"]
        if vehicle is not None:
            args += ["--vehicle", str(vehicle)]
        if home is not None:
            args.append(f"--home={_home_arg(home)}")
        if signing_key is not None:
            from ..mavlink.signing import signing_key as derive_key

            if isinstance(signing_key, (bytes, bytearray)):
                if len(signing_key) != 32:
                    raise ValueError(f"signing_key: expected 32 bytes, got {len(signing_key)}")
                self.key = bytes(signing_key)
            else:
                self.key = derive_key(str(signing_key))
            key_file = self.workdir / f"sitl_{self.sysid}.key"
            key_file.write_text(self.key.hex())
            args += ["--signing-key-file", str(key_file)]
        self._cli_args = [*args, *map(str, extra_args)]
        self.args = [*sitl_command(), *self._cli_args]
        for i, a in enumerate(self.args[:-1]):
            if a == "--tlog":
                self.tlog_path = Path(self.args[i + 1])

    def _mission_file(self, mission: Any) -> Path:
        if isinstance(mission, (str, os.PathLike)):
            return Path(mission).resolve()
        from ..mission.files import save_mission

        path = self.workdir / f"sitl_{self.sysid}_mission.waypoints"
        save_mission(mission, path)
        return path

    # ---- life cycle ----------------------------------------------------------------------------------------------
    def start(self) -> "Sitl":
        """Start the process and wait for "ready" (SitlError with the daemon's output if it does not come)."""
        if self.proc is not None:
            return self
        streams = dict(stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        launcher = launcher_for() if self.fork else None
        if launcher is not None:
            self.proc = launcher.popen(["fahex-sitl", *self._cli_args], **streams)
        else:
            self.proc = subprocess.Popen(self.args, **streams)
        self._reader = threading.Thread(target=self._read_stderr, name=f"sitl-{self.sysid}-stderr", daemon=True)
        self._reader.start()
        # "ready" must have been seen: the event is also set when stderr closes (the daemon gave up), and at that
        # moment the process may not have exited yet (poll() None), so its exit status alone is not enough
        if not self._ready.wait(self.ready_timeout) or not self._saw_ready or self.proc.poll() is not None:
            self.stop()
            raise SitlError(f"the SITL (sysid {self.sysid}) did not become ready"
                            f"{'' if self.returncode is None else f', exit status {self.returncode}'}:\n{self.log}")
        return self

    def _read_stderr(self) -> None:
        assert self.proc is not None and self.proc.stderr is not None
        with open(self.log_path, "wb") as f:
            for line in iter(self.proc.stderr.readline, b""):
                f.write(line)
                f.flush()
                with self._log_lock:
                    self._log += line
                if line.startswith(READY_LINE):
                    self._saw_ready = True
                    self._ready.set()
        self._ready.set()

    @property
    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    @property
    def log(self) -> str:
        """The daemon's stderr so far (start-up, flight events, summary)."""
        with self._log_lock:
            return self._log.decode(errors="replace")

    def stop(self, timeout: float = 30.0) -> int:
        """SIGTERM, wait (kill after ``timeout`` s), read the summary into ``stats``; returns the exit status."""
        p = self.proc
        if p is None:
            return 0
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
            try:
                p.wait(timeout)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(10)
        if self._reader is not None:
            self._reader.join(10)
        self.returncode = p.returncode
        if self.stats is None and self.stats_path.exists():
            self.stats = json.loads(self.stats_path.read_text())
        return p.returncode

    def __enter__(self) -> "Sitl":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # ---- a client ------------------------------------------------------------------------------------------------
    def connect(self, timeout: float = 30.0, source_system: int = 255, source_component: int = 190):
        """A pymavlink connection on ``pymavlink_url`` whose target is this vehicle, once its heartbeat is seen
        (signing set up if the vehicle signs)."""
        from pymavlink import mavutil

        if self.pymavlink_url is None:
            raise SitlError("connect(): this vehicle was started with its own links (no pymavlink_url)")
        conn = mavutil.mavlink_connection(self.pymavlink_url, source_system=source_system,
                                          source_component=source_component)
        if self.key is not None:
            from ..mavlink.signing import signing_timestamp

            conn.setup_signing(self.key, sign_outgoing=True, initial_timestamp=signing_timestamp())
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            if hb is not None and hb.get_srcSystem() == self.sysid:
                conn.target_system, conn.target_component = hb.get_srcSystem(), hb.get_srcComponent()
                return conn
            if not self.running:
                break
        conn.close()
        raise SitlError(f"no heartbeat from sysid {self.sysid} on {self.pymavlink_url} within {timeout:g} s"
                        f"{'' if self.running else ' (the SITL has exited)'}:\n{self.log}")

    def __repr__(self) -> str:
        state = "running" if self.running else ("stopped" if self.proc is not None else "not started")
        return f"Sitl(sysid={self.sysid}, {self.pymavlink_url}, {state})"
