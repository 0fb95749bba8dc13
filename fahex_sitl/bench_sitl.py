"""SITL figures for ``fahex-sitl bench`` (issue 5): each starts ``fahex-sitl run`` as a subprocess and measures it
from a client over loopback UDP, as a ground station would see it.

- :func:`bench_mission_upload`: seconds to upload a 200-item mission (MISSION_COUNT → MISSION_ACK) with pymavlink.
- :func:`bench_command_latency`: COMMAND_LONG → COMMAND_ACK round trips (median and 95th percentile, ms).
- :func:`bench_telemetry_rates`: achieved / requested rate of streams set with SET_MESSAGE_INTERVAL, at a speed-up.
- :func:`bench_real_time_factor`: simulated / wall seconds when run as fast as possible while flying a mission with
  the default telemetry streaming.

:func:`run_sitl_benchmarks` returns all of them as one flat ``{name: float}`` mapping. Figures are printed, never
asserted on in tests (wall-clock results depend on the machine).
"""

from __future__ import annotations

import json
import math
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

__all__ = ["bench_mission_upload", "bench_command_latency", "bench_telemetry_rates", "bench_real_time_factor",
           "run_sitl_benchmarks"]



def _mav():
    from pymavlink.dialects.v20 import common

    return common


class _Client:
    """A minimal GCS on a UDP socket talking to a ``--listen`` SITL (sysid 245, compid 190)."""

    def __init__(self, port: int):
        m = _mav()
        self.m = m
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.addr = ("127.0.0.1", port)
        self.tx = m.MAVLink(None, srcSystem=245, srcComponent=190)
        self.rx = m.MAVLink(None)
        self.rx.robust_parsing = True
        self.target = 1

    def send(self, msg) -> None:
        buf = msg.pack(self.tx)
        self.tx.seq = (self.tx.seq + 1) % 256
        self.sock.sendto(buf, self.addr)

    def recv(self, timeout: float = 0.2) -> list:
        self.sock.settimeout(timeout)
        try:
            data, _ = self.sock.recvfrom(65535)
        except socket.timeout:
            return []
        return [x for x in (self.rx.parse_buffer(data) or []) if not x.get_type().startswith(("BAD", "UNKNOWN"))]

    def wait(self, kind: str, cond=lambda m: True, timeout: float = 10.0):
        deadline = time.perf_counter() + timeout
        while time.perf_counter() < deadline:
            for x in self.recv(0.05):
                if x.get_type() == kind and cond(x):
                    return x
        raise TimeoutError(f"no {kind}")

    def hello(self, timeout: float = 60.0):
        """Heartbeat until the vehicle answers (server mode learns us from it)."""
        deadline = time.perf_counter() + timeout
        while time.perf_counter() < deadline:
            self.send(self.m.MAVLink_heartbeat_message(self.m.MAV_TYPE_GCS, self.m.MAV_AUTOPILOT_INVALID, 0, 0, 0,
                                                       3))
            try:
                hb = self.wait("HEARTBEAT", lambda x: x.type != self.m.MAV_TYPE_GCS, timeout=0.5)
                self.target = hb.get_srcSystem()
                return hb
            except TimeoutError:
                continue
        raise TimeoutError("SITL did not answer")

    def close(self) -> None:
        self.sock.close()


class _Daemon:
    """``fahex-sitl run --listen PORT …`` as a subprocess (context manager)."""

    def __init__(self, *args: str, speedup: float = 1.0):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            self.port = s.getsockname()[1]
        self.tmp = tempfile.TemporaryDirectory(prefix="fahex_bench_")
        self.stats_path = Path(self.tmp.name) / "stats.json"
        cmd = [sys.executable, "-m", "fahex_sitl.cli", "run", "--no-gcs", "--no-api", "--quiet",
               "--listen", f"127.0.0.1:{self.port}", "--speedup", str(speedup), "--stats-json", str(self.stats_path)]
        self.cmd = cmd + list(args)
        self.stats: dict = {}

    def __enter__(self) -> "_Daemon":
        env = dict(os.environ, MAVLINK20="1")
        self.proc = subprocess.Popen(self.cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
        return self

    def __exit__(self, *exc) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
        try:
            _, err = self.proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            _, err = self.proc.communicate()
        if self.stats_path.exists():
            self.stats = json.loads(self.stats_path.read_text())
        elif exc[0] is not None or self.proc.returncode:
            sys.stderr.write(err.decode(errors="replace"))
        self.tmp.cleanup()


def _items(n: int) -> list:
    """``n`` valid waypoints on a small grid around PX4's default home (QGC-style relative altitudes)."""
    from .mission.items import Mission, MissionItem

    m = _mav()
    out = [MissionItem(0, m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, m.MAV_CMD_NAV_TAKEOFF, 0, 1, 0, 0, 0, math.nan,
                       473977420, 85455940, 10.0)]
    for i in range(1, n):
        out.append(MissionItem(0, m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, m.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 2.0, 0,
                               math.nan, 473977420 + 900 * (i % 10), 85455940 + 1300 * (i // 10 % 10), 10.0))
    return list(Mission.from_items(out))


def _upload(c: _Client, items: list, timeout: float = 30.0) -> float:
    """Upload; returns seconds from MISSION_COUNT to MISSION_ACK(ACCEPTED)."""
    m = c.m
    t0 = time.perf_counter()
    c.send(m.MAVLink_mission_count_message(c.target, 1, len(items), 0))
    deadline = t0 + timeout
    while time.perf_counter() < deadline:
        for x in c.recv(0.5):
            kind = x.get_type()
            if kind == "MISSION_REQUEST_INT" and x.target_system == 245:
                c.send(items[x.seq].to_mission_item_int(c.target, 1))
            elif kind == "MISSION_ACK" and x.target_system == 245:
                if x.type != m.MAV_MISSION_ACCEPTED:
                    raise RuntimeError(f"upload refused: {x.type}")
                return time.perf_counter() - t0
    raise TimeoutError("upload did not finish")


def bench_mission_upload(n_items: int = 200, repeats: int = 3) -> dict:
    """Seconds to upload ``n_items`` with pymavlink over loopback (median of ``repeats``; target < 2 s)."""
    items = _items(n_items)
    times = []
    with _Daemon(speedup=1.0) as d:
        c = _Client(d.port)
        try:
            c.hello()
            for _ in range(repeats):
                times.append(_upload(c, items))
        finally:
            c.close()
    return {"sitl_upload_200_items_s": statistics.median(times), "sitl_upload_200_items_best_s": min(times)}


def bench_command_latency(n: int = 300) -> dict:
    """COMMAND_LONG → COMMAND_ACK round trip over loopback (ms; target median < 5 ms)."""
    lat = []
    with _Daemon(speedup=1.0) as d:
        c = _Client(d.port)
        try:
            m = c.m
            c.hello()
            for i in range(n):
                t0 = time.perf_counter()
                c.send(m.MAVLink_command_long_message(c.target, 1, m.MAV_CMD_DO_CHANGE_SPEED, 0, 1, -1, -1, 0, 0,
                                                      0, 0))
                c.wait("COMMAND_ACK", lambda x: x.command == m.MAV_CMD_DO_CHANGE_SPEED, timeout=2.0)
                lat.append((time.perf_counter() - t0) * 1e3)
        finally:
            c.close()
    lat.sort()
    return {"sitl_command_ack_median_ms": statistics.median(lat),
            "sitl_command_ack_p95_ms": lat[int(0.95 * (len(lat) - 1))]}


#: Streams the rate benchmark asks for (message, Hz).
RATE_REQUESTS = (("ATTITUDE", 50.0), ("LOCAL_POSITION_NED", 30.0), ("GLOBAL_POSITION_INT", 10.0),
                 ("SYS_STATUS", 2.0), ("HEARTBEAT", 1.0))


def bench_telemetry_rates(speedup: float, window_s: float = 10.0) -> dict:
    """Achieved / requested rate of each stream of :data:`RATE_REQUESTS` over ``window_s`` wall seconds, with the
    physics at ``speedup`` (target: within 5 %). The rate is (n − 1) / (last − first arrival)."""
    out = {}
    tag = f"{speedup:g}x"
    with _Daemon(speedup=speedup) as d:
        c = _Client(d.port)
        try:
            m = c.m
            c.hello()
            for name, hz in RATE_REQUESTS:
                mid = getattr(m, f"MAVLINK_MSG_ID_{name}")
                c.send(m.MAVLink_command_long_message(c.target, 1, m.MAV_CMD_SET_MESSAGE_INTERVAL, 0, mid,
                                                      1e6 / hz, 0, 0, 0, 0, 0))
                c.wait("COMMAND_ACK", lambda x, mid=mid: x.command == m.MAV_CMD_SET_MESSAGE_INTERVAL, timeout=5.0)
            # fly (hover) so that the physics and the logic work while we count
            c.send(m.MAVLink_command_long_message(c.target, 1, m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, math.nan,
                                                  math.nan, math.nan, math.nan))
            c.send(m.MAVLink_command_long_message(c.target, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0,
                                                  0, 0))
            # wait for "takeoff complete" (armed, Hold), so no mode-change heartbeat falls in the window
            c.wait("HEARTBEAT", lambda x: x.get_srcSystem() == c.target and x.custom_mode == 0x03040000
                   and x.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED, timeout=60.0)
            arrivals: dict[str, list[float]] = {name: [] for name, _ in RATE_REQUESTS}
            end = time.perf_counter() + window_s
            last_hb = 0.0
            while time.perf_counter() < end:
                now = time.perf_counter()
                if now - last_hb > 1.0:
                    c.send(m.MAVLink_heartbeat_message(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
                    last_hb = now
                for x in c.recv(0.05):
                    t = time.perf_counter()
                    lst = arrivals.get(x.get_type())
                    if lst is not None and x.get_srcSystem() == c.target:
                        lst.append(t)
        finally:
            c.close()
    worst = 0.0
    for name, hz in RATE_REQUESTS:
        ts = arrivals[name]
        achieved = (len(ts) - 1) / (ts[-1] - ts[0]) if len(ts) > 2 else 0.0
        ratio = achieved / hz
        out[f"sitl_rate_{name.lower()}_{tag}"] = ratio
        worst = max(worst, abs(ratio - 1.0))
    out[f"sitl_rate_worst_error_{tag}"] = worst
    return out


def bench_real_time_factor(duration_s: float = 10.0) -> dict:
    """Simulated / wall seconds as fast as possible, flying a looping mission with the default telemetry on a link
    that a client reads (target ≥ 150)."""
    from .mission.files import write_wpl
    from .mission.items import Mission

    m = _mav()
    items = _items(12)
    loop = items + [items[0].replace(command=m.MAV_CMD_DO_JUMP, frame=m.MAV_FRAME_MISSION, param1=1.0,
                                     param2=-1.0, param4=0.0, x=0, y=0, z=0.0)]
    with tempfile.TemporaryDirectory(prefix="fahex_bench_") as tmp:
        path = Path(tmp) / "loop.waypoints"
        write_wpl(Mission.from_items(loop), path)
        with _Daemon("--mission", str(path), "--duration", str(duration_s), speedup=0.0) as d:
            c = _Client(d.port)
            try:
                c.hello()
                c.send(m.MAVLink_command_long_message(c.target, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0,
                                                      0, 0, 0))
                c.send(m.MAVLink_command_long_message(c.target, 1, m.MAV_CMD_MISSION_START, 0, 0, 0, 0, 0, 0, 0,
                                                      0))
                n = 0
                last_hb = 0.0
                while d.proc.poll() is None:
                    now = time.perf_counter()
                    if now - last_hb > 1.0:
                        c.send(m.MAVLink_heartbeat_message(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
                        last_hb = now
                    n += len(c.recv(0.05))
            finally:
                c.close()
    st = d.stats
    return {"sitl_real_time_factor_afap": float(st.get("real_time_factor", math.nan)),
            "sitl_afap_sim_s": float(st.get("sim_time_s", math.nan)),
            "sitl_afap_msgs_per_wall_s": n / duration_s}


def run_sitl_benchmarks(quick: bool = False) -> dict:
    """Every SITL figure as one flat mapping (``quick``: shorter windows, fewer repetitions)."""
    out: dict = {}
    out.update(bench_mission_upload(200, repeats=1 if quick else 3))
    out.update(bench_command_latency(100 if quick else 300))
    window = 5.0 if quick else 10.0
    out.update(bench_telemetry_rates(1.0, window))
    out.update(bench_telemetry_rates(10.0, window))
    out.update(bench_real_time_factor(5.0 if quick else 10.0))
    return out


if __name__ == "__main__":
    for k, v in run_sitl_benchmarks(quick="--quick" in sys.argv).items():
        print(f"{k:36s} {v:10.3f}")
