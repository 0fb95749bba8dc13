"""SITL figures for ``fahex-sitl bench``: each starts ``fahex-sitl run`` as a subprocess and
measures it from a client over loopback UDP, as a ground station would see it. Every figure is the median of
:data:`~fahex_sitl.perf.bench.RUNS` runs with ``_min`` and ``_max`` beside it.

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

import math
import select
import statistics
import sys
import tempfile
import time
from pathlib import Path

from ..testing.gcs import Gcs
from ..testing.gcs import mavlink as m
from .bench import RUNS, closed_loop_rtf, spread
from .sitl_process import SitlProcess, grid_mission, looping_mission

__all__ = ["bench_mission_upload", "bench_command_latency", "bench_telemetry_rates", "bench_real_time_factor",
           "bench_vehicles_at_1x", "sitl_benchmark_steps", "run_sitl_benchmarks"]


def _timed_upload(c: Gcs, items: list, timeout: float = 30.0) -> float:
    """Upload; returns seconds from MISSION_COUNT to MISSION_ACK(ACCEPTED)."""
    t0 = time.perf_counter()
    result = c.upload_mission(items, timeout)
    if result != m.MAV_MISSION_ACCEPTED:
        raise RuntimeError(f"upload refused: {result}")
    return time.perf_counter() - t0


def _count_for(c: Gcs, seconds: float, arrivals: dict | None = None) -> int:
    """Read every message for ``seconds`` wall seconds, a GCS heartbeat each second; the arrival times of the
    kinds in ``arrivals`` are appended to their lists. Returns how many messages arrived."""
    n = 0
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        c.keepalive(1.0)
        for x in c.messages(0.05):
            n += 1
            if arrivals is not None and (lst := arrivals.get(x.get_type())) is not None:
                lst.append(time.perf_counter())
    return n


def bench_mission_upload(n_items: int = 200, runs: int = RUNS) -> dict:
    """Seconds to upload ``n_items`` with pymavlink over loopback, ``runs`` uploads (target < 0.5 s)."""
    items = grid_mission(n_items)
    with SitlProcess(speedup=1.0) as d:
        c = d.client()
        try:
            c.wait_heartbeat()
            times = [_timed_upload(c, items) for _ in range(runs)]
        finally:
            c.close()
    return spread("sitl_upload_200_items_s", times)


def bench_command_latency(n: int = 300, runs: int = RUNS) -> dict:
    """COMMAND_LONG → COMMAND_ACK round trips over loopback at 1× (ms): the median of each of ``runs`` runs of
    ``n // runs`` commands, and the 95th percentile of all (target: median < 1 ms)."""
    per_run, lat = [], []
    with SitlProcess(speedup=1.0) as d:
        c = d.client()
        try:
            c.wait_heartbeat()
            for _ in range(runs):
                run = []
                for _ in range(max(1, n // runs)):
                    t0 = time.perf_counter()
                    c.command(m.MAV_CMD_DO_CHANGE_SPEED, 1, -1, -1, timeout=2.0, retry_s=2.0)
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
#: PX4's custom_mode of AUTO.LOITER (Hold), where a takeoff ends.
_HOLD = 0x03040000


def _take_off(c: Gcs) -> None:
    """Takeoff (to MIS_TAKEOFF_ALT) and arm; the vehicle climbs, then holds."""
    c.command(m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
    c.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1)


def _rate_windows(speedup: float, window_s: float, runs: int) -> list[dict[str, list[float]]]:
    """Arrival times of the :data:`RATE_REQUESTS` streams in ``runs`` windows, hovering at ``speedup``."""
    windows: list[dict[str, list[float]]] = []
    with SitlProcess(speedup=speedup) as d:
        c = d.client()
        try:
            c.wait_heartbeat()
            for name, hz in RATE_REQUESTS:
                c.set_message_interval(name, hz)
            _take_off(c)     # fly (hover) so that the physics and the logic work while we count
            # wait for "takeoff complete" (armed, Hold), so no mode-change heartbeat falls in the windows
            c.wait("HEARTBEAT", lambda x: x.custom_mode == _HOLD and x.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED,
                   timeout=60.0)
            for _ in range(runs):
                arrivals: dict[str, list[float]] = {name: [] for name, _ in RATE_REQUESTS}
                _count_for(c, window_s, arrivals)
                windows.append(arrivals)
        finally:
            c.close()
    return windows


def bench_telemetry_rates(speedup: float, window_s: float = 4.0, runs: int = RUNS) -> dict:
    """Achieved / requested rate of each stream of :data:`RATE_REQUESTS` over ``runs`` consecutive windows of
    ``window_s`` wall seconds, with the physics at ``speedup`` (target: within 5 %). The rate is
    (n − 1) / (last − first arrival)."""
    tag = f"{speedup:g}x"
    ratios: list[dict[str, float]] = []
    for arrivals in _rate_windows(speedup, window_s, runs):
        ratios.append({name: ((len(ts) - 1) / (ts[-1] - ts[0]) if len(ts) >= 2 else 0.0) / hz
                       for (name, hz), ts in zip(RATE_REQUESTS, arrivals.values())})
    out: dict = {}
    for name, _ in RATE_REQUESTS:
        out.update(spread(f"sitl_rate_{name.lower()}_{tag}", [r[name] for r in ratios]))
    out.update(spread(f"sitl_rate_worst_error_{tag}", [max(abs(v - 1.0) for v in r.values()) for r in ratios]))
    return out


#: The parts of the daemon's loop, as its summary reports them (``time_<part>_s``).
LOOP_PARTS = ("physics", "autopilot", "mavlink_in", "mavlink_out", "other")


def _afap_run(mission: Path, duration_s: float) -> dict:
    """One as-fast-as-possible run flying ``mission`` for ``duration_s`` wall seconds after "ready", a client
    reading everything; the daemon's summary plus ``whole_wall_s`` (process start to exit) and ``client_msgs``."""
    with SitlProcess("--mission", str(mission), "--duration", str(duration_s), speedup=0.0) as d:
        c = d.client()
        try:
            c.wait_heartbeat()
            c.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            c.command(m.MAV_CMD_MISSION_START, 0, 0)
            n = 0
            while d.proc.poll() is None:
                n += _count_for(c, 0.05)
            whole = time.perf_counter() - d.t_start
        finally:
            c.close()
    return {**d.stats, "whole_wall_s": whole, "client_msgs": n}


def _afap_row(mission: Path, duration_s: float) -> dict:
    """One run of :func:`bench_real_time_factor`: the closed loop alone (20 simulated seconds), then the SITL."""
    cl = closed_loop_rtf(20.0)
    st = _afap_run(mission, duration_s)
    sim = float(st.get("sim_time_s", math.nan))
    rtf = float(st.get("real_time_factor", math.nan))
    row = {"steady": rtf, "whole": sim / st["whole_wall_s"], "overhead": cl / rtf, "closed_loop": cl,
           "msgs": st["client_msgs"] / duration_s,
           "physics_share": float(st.get("time_physics_s", math.nan)) / float(st["wall_time_s"])}
    for part in LOOP_PARTS:
        row[part] = float(st.get(f"time_{part}_s", math.nan)) / sim * 1e3   # ms per simulated second
    return row


def bench_real_time_factor(duration_s: float = 10.0, runs: int = RUNS) -> dict:
    """Simulated / wall seconds as fast as possible, flying a looping mission with the default telemetry on a link
    that a client reads (target ≥ 300), ``runs`` runs. Before each run the closed loop alone is timed
    (:func:`~fahex_sitl.perf.bench.closed_loop_rtf`, 20 simulated seconds): ``sitl_overhead`` is its real-time
    factor over the SITL's, so a regression of the SITL shows whatever the machine's speed or load."""
    from ..mission.files import write_wpl
    from ..mission.items import Mission

    with tempfile.TemporaryDirectory(prefix="fahex_bench_") as tmp:
        mission = Path(tmp) / "loop.waypoints"
        write_wpl(Mission.from_items(looping_mission(12)), mission)
        rows = [_afap_row(mission, duration_s) for _ in range(runs)]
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


def _count_datagrams(clients: list[Gcs], window_s: float) -> int:
    """Datagrams received by all ``clients`` over ``window_s`` wall seconds (counted, not parsed: the client must
    not be the bottleneck), each client sending a GCS heartbeat every second."""
    socks = [c.conn.port for c in clients]
    for s in socks:
        s.setblocking(False)
    received, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < window_s:
        for c in clients:
            c.keepalive(1.0)
        for s in select.select(socks, [], [], 0.05)[0]:
            while True:   # read every datagram
                try:
                    s.recv(65535)
                except (BlockingIOError, InterruptedError):
                    break
                received += 1
    return received


def _fly_at_1x(n: int, window_s: float) -> dict:
    """``n`` vehicles (``--instance 0..n-1``) at 1×, started one after the other, each taking off and hovering
    with its default telemetry read by a client; measured over ``window_s`` wall seconds once all fly. A vehicle
    keeps up when its simulated time ran at ≥ 0.99 of the wall clock over its run and its pacer never had to
    forgive a lag (``pacer_overruns``)."""
    import contextlib

    with contextlib.ExitStack() as stack:
        daemons, clients = [], []
        for i in range(n):
            d = stack.enter_context(SitlProcess("--instance", str(i), speedup=1.0))
            c = d.client()
            stack.callback(c.close)
            c.wait_heartbeat(timeout=120.0)
            _take_off(c)
            daemons.append(d)
            clients.append(c)
        procs = [d.proc for d in daemons]
        cpu0, t0 = _cpu_s(procs), time.perf_counter()
        received = _count_datagrams(clients, window_s)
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


def sitl_benchmark_steps(quick: bool = False) -> list[tuple[str, object]]:
    """The SITL benchmarks as ``(label, thunk)`` steps (``quick``: shorter windows, a smaller fleet)."""
    window = 3.0 if quick else 4.0   # seconds per run: at least 3 heartbeats (1 Hz) in each
    return [("200-item mission upload", lambda: bench_mission_upload(200)),
            ("COMMAND_ACK latency", lambda: bench_command_latency(100 if quick else 300)),
            ("telemetry rates at 1x", lambda: bench_telemetry_rates(1.0, window)),
            ("telemetry rates at 10x", lambda: bench_telemetry_rates(10.0, window)),
            ("SITL as fast as possible", lambda: bench_real_time_factor(4.0 if quick else 10.0)),
            ("vehicles at 1x", lambda: bench_vehicles_at_1x(3.0 if quick else 5.0, max_n=4 if quick else 32))]


def run_sitl_benchmarks(quick: bool = False) -> dict:
    """Every SITL figure as one flat mapping (``quick``: shorter windows, a smaller fleet)."""
    out: dict = {}
    for _, thunk in sitl_benchmark_steps(quick):
        out.update(thunk())
    return out


if __name__ == "__main__":
    for k, v in run_sitl_benchmarks(quick="--quick" in sys.argv).items():
        print(f"{k:36s} {v:10.3f}")
