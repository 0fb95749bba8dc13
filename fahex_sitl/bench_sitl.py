"""SITL figures for ``fahex-sitl bench``: each starts ``fahex-sitl run`` as a subprocess and
measures it from a client over loopback UDP, as a ground station would see it. Every figure is the median of
:data:`~fahex_sitl.bench.RUNS` runs with ``_min`` and ``_max`` beside it.

- :func:`bench_mission_upload`: seconds to upload a 200-item mission (MISSION_COUNT → MISSION_ACK) with pymavlink.
- :func:`bench_command_latency`: COMMAND_LONG → COMMAND_ACK round trips (median per run, 95th percentile, ms).
- :func:`bench_telemetry_rates`: achieved / requested rate of streams set with SET_MESSAGE_INTERVAL, at a speed-up.
- :func:`bench_real_time_factor`: simulated / wall seconds when run as fast as possible while flying a mission with
  the default telemetry read by a client: in steady state (from "ready" to the end: the daemon's own figure) and
  over the whole run (process start to exit); the SITL overhead (closed-loop real-time factor measured just before,
  over the SITL's); and where the wall time goes, per simulated second (the daemon's ``time_*_s`` figures).
- :func:`bench_vehicles_at_1x`: how many vehicles this machine flies at 1× (``--instance 0..N-1``, default
  telemetry, a client reading each), and the CPU each one takes.

:func:`run_sitl_benchmarks` returns all of them as one flat ``{name: float}`` mapping. Figures are printed, never
asserted on in tests (wall-clock results depend on the machine).
"""

from __future__ import annotations

import json
import math
import os
import select
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from .bench import RUNS, closed_loop_rtf, spread

__all__ = ["bench_mission_upload", "bench_command_latency", "bench_telemetry_rates", "bench_real_time_factor",
           "bench_vehicles_at_1x", "run_sitl_benchmarks"]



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
               "--listen", f"127.0.0.1:{self.port}", "--speedup", str(speedup), "--stats-json", str(self.stats_path),
               "--log-dir", str(Path(self.tmp.name) / "log")]     # the flight logs go with the rest, not to ./log
        self.cmd = cmd + list(args)
        self.stats: dict = {}

    def __enter__(self) -> "_Daemon":
        env = dict(os.environ, MAVLINK20="1")
        self.t_start = time.perf_counter()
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


def bench_mission_upload(n_items: int = 200, runs: int = RUNS) -> dict:
    """Seconds to upload ``n_items`` with pymavlink over loopback, ``runs`` uploads (target < 0.5 s)."""
    items = _items(n_items)
    times = []
    with _Daemon(speedup=1.0) as d:
        c = _Client(d.port)
        try:
            c.hello()
            for _ in range(runs):
                times.append(_upload(c, items))
        finally:
            c.close()
    return spread("sitl_upload_200_items_s", times)


def bench_command_latency(n: int = 300, runs: int = RUNS) -> dict:
    """COMMAND_LONG → COMMAND_ACK round trips over loopback at 1× (ms): the median of each of ``runs`` runs of
    ``n // runs`` commands, and the 95th percentile of all (target: median < 1 ms)."""
    per_run, lat = [], []
    with _Daemon(speedup=1.0) as d:
        c = _Client(d.port)
        try:
            m = c.m
            c.hello()
            for _ in range(runs):
                run = []
                for _ in range(max(1, n // runs)):
                    t0 = time.perf_counter()
                    c.send(m.MAVLink_command_long_message(c.target, 1, m.MAV_CMD_DO_CHANGE_SPEED, 0, 1, -1, -1, 0,
                                                          0, 0, 0))
                    c.wait("COMMAND_ACK", lambda x: x.command == m.MAV_CMD_DO_CHANGE_SPEED, timeout=2.0)
                    run.append((time.perf_counter() - t0) * 1e3)
                per_run.append(statistics.median(run))
                lat += run
        finally:
            c.close()
    lat.sort()
    return {**spread("sitl_command_ack_median_ms", per_run),
            "sitl_command_ack_p95_ms": lat[int(0.95 * (len(lat) - 1))]}


#: Streams the rate benchmark asks for (message, Hz).
RATE_REQUESTS = (("ATTITUDE", 50.0), ("LOCAL_POSITION_NED", 30.0), ("GLOBAL_POSITION_INT", 10.0),
                 ("SYS_STATUS", 2.0), ("HEARTBEAT", 1.0))


def bench_telemetry_rates(speedup: float, window_s: float = 4.0, runs: int = RUNS) -> dict:
    """Achieved / requested rate of each stream of :data:`RATE_REQUESTS` over ``runs`` consecutive windows of
    ``window_s`` wall seconds, with the physics at ``speedup`` (target: within 5 %). The rate is
    (n − 1) / (last − first arrival)."""
    out: dict = {}
    tag = f"{speedup:g}x"
    windows: list[dict[str, list[float]]] = []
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
            # wait for "takeoff complete" (armed, Hold), so no mode-change heartbeat falls in the windows
            c.wait("HEARTBEAT", lambda x: x.get_srcSystem() == c.target and x.custom_mode == 0x03040000
                   and x.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED, timeout=60.0)
            last_hb = 0.0
            for _ in range(runs):
                arrivals: dict[str, list[float]] = {name: [] for name, _ in RATE_REQUESTS}
                end = time.perf_counter() + window_s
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
                windows.append(arrivals)
        finally:
            c.close()
    worst = []
    for arrivals in windows:
        w = 0.0
        for name, hz in RATE_REQUESTS:
            ts = arrivals[name]
            ratio = ((len(ts) - 1) / (ts[-1] - ts[0]) if len(ts) >= 2 else 0.0) / hz
            arrivals[name] = ratio    # type: ignore[assignment]
            w = max(w, abs(ratio - 1.0))
        worst.append(w)
    for name, _ in RATE_REQUESTS:
        out.update(spread(f"sitl_rate_{name.lower()}_{tag}", [a[name] for a in windows]))
    out.update(spread(f"sitl_rate_worst_error_{tag}", worst))
    return out


def _looping_mission(tmp: str) -> Path:
    from .mission.files import write_wpl
    from .mission.items import Mission

    m = _mav()
    items = _items(12)
    loop = items + [items[0].replace(command=m.MAV_CMD_DO_JUMP, frame=m.MAV_FRAME_MISSION, param1=1.0,
                                     param2=-1.0, param4=0.0, x=0, y=0, z=0.0)]
    path = Path(tmp) / "loop.waypoints"
    write_wpl(Mission.from_items(loop), path)
    return path


#: The parts of the daemon's loop, as its summary reports them (``time_<part>_s``).
LOOP_PARTS = ("physics", "autopilot", "mavlink_in", "mavlink_out", "other")


def _afap_run(mission: Path, duration_s: float) -> dict:
    """One as-fast-as-possible run flying ``mission`` for ``duration_s`` wall seconds after "ready", a client
    reading everything; the daemon's summary plus ``whole_wall_s`` (process start to exit) and ``client_msgs``."""
    m = _mav()
    with _Daemon("--mission", str(mission), "--duration", str(duration_s), speedup=0.0) as d:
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
            whole = time.perf_counter() - d.t_start
        finally:
            c.close()
    return {**d.stats, "whole_wall_s": whole, "client_msgs": n}


def bench_real_time_factor(duration_s: float = 10.0, runs: int = RUNS) -> dict:
    """Simulated / wall seconds as fast as possible, flying a looping mission with the default telemetry on a link
    that a client reads (target ≥ 300), ``runs`` runs. Before each run the closed loop alone is timed
    (:func:`~fahex_sitl.bench.closed_loop_rtf`, 20 simulated seconds): ``sitl_overhead`` is its real-time factor over
    the SITL's, so a regression of the SITL shows whatever the machine's speed or load."""
    with tempfile.TemporaryDirectory(prefix="fahex_bench_") as tmp:
        mission = _looping_mission(tmp)
        rows = []
        for _ in range(runs):
            cl = closed_loop_rtf(20.0)
            st = _afap_run(mission, duration_s)
            sim = float(st.get("sim_time_s", math.nan))
            rtf = float(st.get("real_time_factor", math.nan))
            row = {"steady": rtf, "whole": sim / st["whole_wall_s"], "overhead": cl / rtf, "closed_loop": cl,
                   "msgs": st["client_msgs"] / duration_s,
                   "physics_share": float(st.get("time_physics_s", math.nan)) / float(st["wall_time_s"])}
            for part in LOOP_PARTS:
                row[part] = float(st.get(f"time_{part}_s", math.nan)) / sim * 1e3   # ms per simulated second
            rows.append(row)
    out = {**spread("sitl_real_time_factor_afap", [r["steady"] for r in rows]),
           **spread("sitl_real_time_factor_afap_whole", [r["whole"] for r in rows]),
           **spread("sitl_overhead", [r["overhead"] for r in rows]),
           **spread("sitl_overhead_closed_loop_rtf", [r["closed_loop"] for r in rows]),
           **spread("sitl_physics_share", [r["physics_share"] for r in rows]),
           **spread("sitl_afap_msgs_per_wall_s", [r["msgs"] for r in rows])}
    for part in LOOP_PARTS:
        out.update(spread(f"sitl_ms_per_sim_s_{part}", [r[part] for r in rows]))
    return out


def _cpu_s(procs) -> list[float]:
    """CPU seconds (user + system) used so far by each process (NaN once it is gone)."""
    import psutil

    out = []
    for p in procs:
        try:
            t = psutil.Process(p.pid).cpu_times()
            out.append(t.user + t.system)
        except psutil.Error:
            out.append(math.nan)
    return out


def _fly_at_1x(n: int, window_s: float) -> dict:
    """``n`` vehicles (``--instance 0..n-1``) at 1×, started one after the other, each taking off and hovering
    with its default telemetry read by a client; measured over ``window_s`` wall seconds once all fly. A vehicle
    keeps up when its simulated time ran at ≥ 0.99 of the wall clock over its run and its pacer never had to
    forgive a lag (``pacer_overruns``)."""
    import contextlib

    m = _mav()
    with contextlib.ExitStack() as stack:
        daemons, clients = [], []
        for i in range(n):
            d = stack.enter_context(_Daemon("--instance", str(i), speedup=1.0))
            c = _Client(d.port)
            stack.callback(c.close)
            c.hello(timeout=120.0)
            c.send(m.MAVLink_command_long_message(c.target, 1, m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, math.nan,
                                                  math.nan, math.nan, math.nan))
            c.send(m.MAVLink_command_long_message(c.target, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0,
                                                  0, 0))
            daemons.append(d)
            clients.append(c)
        socks = {c.sock: c for c in clients}
        for c in clients:
            c.sock.setblocking(False)
        procs = [d.proc for d in daemons]
        cpu0, t0 = _cpu_s(procs), time.perf_counter()
        received, last_hb = 0, 0.0
        while time.perf_counter() - t0 < window_s:
            now = time.perf_counter()
            if now - last_hb > 1.0:
                for c in clients:
                    c.send(m.MAVLink_heartbeat_message(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
                last_hb = now
            for s in select.select(list(socks), [], [], 0.05)[0]:
                while True:   # read every datagram (counted, not parsed: the client must not be the bottleneck)
                    try:
                        s.recv(65535)
                    except (BlockingIOError, InterruptedError):
                        break
                    received += 1
        cpu1, wall = _cpu_s(procs), time.perf_counter() - t0
    stats = [d.stats for d in daemons]
    kept = all(st.get("real_time_factor", 0.0) >= 0.99 and st.get("pacer_overruns", 1) == 0 for st in stats)
    cpu = [(b - a) / wall for a, b in zip(cpu0, cpu1)]
    return {"kept_up": kept, "cpu_per_vehicle": statistics.median(cpu), "cpu_per_vehicle_min": min(cpu),
            "cpu_per_vehicle_max": max(cpu), "msgs_per_vehicle_s": received / wall / n,
            "worst_rtf": min(st.get("real_time_factor", 0.0) for st in stats)}


def bench_vehicles_at_1x(window_s: float = 5.0, max_n: int = 32) -> dict:
    """The largest number of vehicles flown at 1× together (1, 2, 4, … until one does not keep up, then one step
    between the last two), with the CPU one vehicle takes (fraction of a core; median over the vehicles of the
    largest fleet that kept up, with min and max)."""
    best: dict | None = None
    best_n, n, failed = 0, 1, None
    while n <= max_n:
        r = _fly_at_1x(n, window_s)
        if not r["kept_up"]:
            failed = n
            break
        best, best_n = r, n
        n *= 2
    if failed is not None and best_n and failed - best_n > 1:
        mid = (best_n + failed) // 2
        r = _fly_at_1x(mid, window_s)
        if r["kept_up"]:
            best, best_n = r, mid
    out = {"sitl_vehicles_at_1x": float(best_n)}
    if best is not None:
        out.update({"sitl_cpu_per_vehicle_at_1x": best["cpu_per_vehicle"],
                    "sitl_cpu_per_vehicle_at_1x_min": best["cpu_per_vehicle_min"],
                    "sitl_cpu_per_vehicle_at_1x_max": best["cpu_per_vehicle_max"],
                    "sitl_msgs_per_vehicle_s_at_1x": best["msgs_per_vehicle_s"]})
    return out


def run_sitl_benchmarks(quick: bool = False) -> dict:
    """Every SITL figure as one flat mapping (``quick``: shorter windows, a smaller fleet)."""
    out: dict = {}
    out.update(bench_mission_upload(200))
    out.update(bench_command_latency(100 if quick else 300))
    window = 3.0 if quick else 4.0   # seconds per run: at least 3 heartbeats (1 Hz) in each
    out.update(bench_telemetry_rates(1.0, window))
    out.update(bench_telemetry_rates(10.0, window))
    out.update(bench_real_time_factor(4.0 if quick else 10.0))
    out.update(bench_vehicles_at_1x(3.0 if quick else 5.0, max_n=4 if quick else 32))
    return out


if __name__ == "__main__":
    for k, v in run_sitl_benchmarks(quick="--quick" in sys.argv).items():
        print(f"{k:36s} {v:10.3f}")
