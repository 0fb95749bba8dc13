"""Shared helpers of the SITL tests: spawn ``fahex-sitl run`` as a subprocess, build the protocol stack in-process,
and small raw-pymavlink client steps. Every wait is on a condition with a generous deadline, never a bare sleep.
"""

from __future__ import annotations

import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402


ROOT = Path(__file__).resolve().parent.parent
MISSIONS = ROOT / "missions"
mavlink = mavutil.mavlink
if getattr(mavlink, "WIRE_PROTOCOL_VERSION", "1.0") != "2.0":  # pymavlink imported earlier without MAVLINK20
    from pymavlink.dialects.v20 import ardupilotmega as mavlink  # type: ignore[no-redef]


def test_controllers(vehicle):
    """The shipped controllers."""
    from fahex_sitl.control.artifact import load_cascade

    return load_cascade(vehicle_hash=vehicle.hash(), dt=0.002)


test_controllers.__test__ = False  # not a test


def warm_numba_cache() -> None:
    """Compile (or load) the closed loop in this process, so the daemons spawned next start in well under a second
    instead of compiling for ~15 s each."""
    from fahex_sitl.model.rotation import quat_to_euler
    from fahex_sitl.model.vehicle import default_vehicle
    from fahex_sitl.sitl.engine import ClosedLoop

    v = default_vehicle()
    loop = ClosedLoop(v, test_controllers(v))
    loop.arm(True)
    loop.advance_ticks(2)
    quat_to_euler(1.0, 0.0, 0.0, 0.0)


def free_udp_port() -> int:
    """A UDP port nobody is bound to right now on 127.0.0.1."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def udp_port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("0.0.0.0", port))
        except OSError:
            return False
        return True


def free_instance(lo: int = 20, hi: int = 200) -> int:
    """An ``--instance`` whose PX4 ports (18570+N, 14580+N, 14540+N, 14550) are free. Each pytest-xdist worker
    searches its own range, so two workers never pick the same instance before either SITL has bound it."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
    k = int(worker[2:]) if worker[2:].isdigit() else 0
    lo = lo + 20 * k
    for n in range(lo, hi):
        if all(udp_port_free(p) for p in (18570 + n, 14580 + n, 14540 + n)):
            return n
    raise RuntimeError("no free instance ports")


def sitl_command() -> list[str]:
    """How to start ``fahex-sitl``: the console script beside this interpreter, else ``python -m``."""
    script = Path(sys.executable).parent / "fahex-sitl"
    if script.exists():
        return [str(script)]
    found = shutil.which("fahex-sitl")
    if found and Path(found).resolve().parent == Path(sys.executable).resolve().parent:
        return [found]
    return [sys.executable, "-m", "fahex_sitl.cli"]


class Sitl:
    """``fahex-sitl run ARGS`` as a subprocess (context manager): waits for "ready", stops with SIGTERM.

    Attributes
    ----------
    stats : the ``--stats-json`` summary after exit (dict), if the run wrote one.
    """

    def __init__(self, *args: str, tmp: Path, speedup: float = 10.0, ready_timeout: float = 120.0):
        self.tmp = Path(tmp)
        self.stats_path = self.tmp / "sitl_stats.json"
        self.stderr_path = self.tmp / "sitl_stderr.txt"
        self.args = [*sitl_command(), "run", "--speedup", str(speedup),
                     "--stats-json", str(self.stats_path), *args]
        self.ready_timeout = ready_timeout
        self.proc: subprocess.Popen | None = None
        self.stats: dict | None = None
        self._err = b""
        self._ready = threading.Event()

    def __enter__(self) -> "Sitl":
        self.proc = subprocess.Popen(self.args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, cwd=ROOT)
        threading.Thread(target=self._read_stderr, daemon=True).start()
        if not self._ready.wait(self.ready_timeout):
            self.__exit__(None, None, None)
            raise RuntimeError(f"SITL not ready in {self.ready_timeout} s:\n{self.stderr}")
        if self.proc.poll() is not None:
            raise RuntimeError(f"SITL exited with {self.proc.returncode}:\n{self.stderr}")
        return self

    def _read_stderr(self) -> None:
        assert self.proc is not None and self.proc.stderr is not None
        for line in iter(self.proc.stderr.readline, b""):
            self._err += line
            if b"fahex-sitl: ready" in line:
                self._ready.set()
        self._ready.set()

    @property
    def stderr(self) -> str:
        return self._err.decode(errors="replace")

    def stop(self, timeout: float = 20.0) -> int:
        """SIGTERM and wait; returns the exit status (kills if it does not stop)."""
        p = self.proc
        if p is None:
            return 0
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
            try:
                p.wait(timeout)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)
        if self.stats_path.exists():
            import json

            self.stats = json.loads(self.stats_path.read_text())
        return p.returncode

    def __exit__(self, *exc) -> None:
        self.stop()


# ---- raw pymavlink client steps ----------------------------------------------------------------------------------
def connect(url: str, sysid: int = 245, compid: int = 190):
    return mavutil.mavlink_connection(url, source_system=sysid, source_component=compid)


def wait_heartbeat(conn, timeout: float = 60.0, sysid: int | None = None):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        if hb is not None and hb.type != mavlink.MAV_TYPE_GCS and (sysid is None or hb.get_srcSystem() == sysid):
            conn.target_system, conn.target_component = hb.get_srcSystem(), hb.get_srcComponent()
            return hb
    raise TimeoutError("no vehicle heartbeat")


def wait_msg(conn, types, cond=lambda m: True, timeout: float = 30.0, keepalive: bool = False):
    """The first message of ``types`` satisfying ``cond`` (TimeoutError otherwise)."""
    deadline = time.monotonic() + timeout
    last_hb = 0.0
    while time.monotonic() < deadline:
        if keepalive and time.monotonic() - last_hb > 1.0:
            conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            last_hb = time.monotonic()
        m = conn.recv_match(type=types, blocking=True, timeout=0.2)
        if m is not None and m.get_srcSystem() == conn.target_system and cond(m):
            return m
    raise TimeoutError(f"no {types} within {timeout} s")


def drain(conn) -> int:
    """Read and drop everything already received (a client that stopped reading has a full socket buffer, and
    the kernel then drops what arrives next)."""
    n = 0
    while conn.recv_match(blocking=False) is not None:
        n += 1
    return n


def command(conn, cmd: int, *params: float, timeout: float = 5.0) -> int:
    """COMMAND_LONG (retried) → MAV_RESULT."""
    p = [float(x) for x in params] + [0.0] * (7 - len(params))
    for attempt in range(3):
        conn.mav.command_long_send(conn.target_system, conn.target_component, cmd, attempt, *p)
        try:
            ack = wait_msg(conn, "COMMAND_ACK", lambda m: m.command == cmd, timeout=timeout / 3)
            return ack.result
        except TimeoutError:
            continue
    raise TimeoutError(f"no COMMAND_ACK for {cmd}")


def read_all_params(conn, timeout: float = 30.0) -> dict[str, float]:
    conn.mav.param_request_list_send(conn.target_system, conn.target_component)
    got: dict[int, tuple[str, float]] = {}
    count = None
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and (count is None or len(got) < count):
        m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
        if m is None:
            if count is not None:
                for i in [i for i in range(count) if i not in got][:10]:
                    conn.mav.param_request_read_send(conn.target_system, conn.target_component, b"", i)
            continue
        count = m.param_count
        got[m.param_index] = (m.param_id, m.param_value)
    assert count is not None and len(got) == count, f"params {len(got)}/{count}"
    return {n: v for n, v in got.values()}


def upload_mission(conn, mission, timeout: float = 20.0) -> int:
    """Upload with MISSION_ITEM_INT; returns the final MISSION_ACK type."""
    n = len(mission)
    drain(conn)
    conn.mav.mission_count_send(conn.target_system, conn.target_component, n, 0)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = conn.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], blocking=True,
                            timeout=0.5)
        if m is None or m.get_srcSystem() != conn.target_system or m.target_system != conn.mav.srcSystem:
            continue
        if m.get_type() == "MISSION_ACK":
            return m.type
        conn.mav.send(mission[m.seq].to_mission_item_int(conn.target_system, conn.target_component))
    raise TimeoutError("upload did not finish")


def download_mission(conn, timeout: float = 20.0):
    """Download the flight plan (MISSION_REQUEST_LIST / _INT); returns a Mission."""
    from fahex_sitl.mission.items import Mission, MissionItem

    drain(conn)
    conn.mav.mission_request_list_send(conn.target_system, conn.target_component, 0)
    cnt = wait_msg(conn, "MISSION_COUNT", lambda m: m.target_system == conn.mav.srcSystem, timeout=timeout)
    items = []
    for seq in range(cnt.count):
        for _ in range(5):
            conn.mav.mission_request_int_send(conn.target_system, conn.target_component, seq, 0)
            try:
                it = wait_msg(conn, "MISSION_ITEM_INT", lambda m: m.seq == seq, timeout=2.0)
                break
            except TimeoutError:
                continue
        else:
            raise TimeoutError(f"item {seq} not downloaded")
        items.append(MissionItem.from_mission_item_int(it).replace(current=0))
    conn.mav.mission_ack_send(conn.target_system, conn.target_component, 0, 0)
    return Mission(tuple(items))


def near(a: float, b: float, tol: float) -> bool:
    return math.isfinite(a) and abs(a - b) <= tol
