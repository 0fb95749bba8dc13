"""Soak run (issue 7 item 7): hours of simulated flight, missions in a loop, as fast as possible, with the SITL's
memory and clocks recorded.

:func:`run_soak` starts ``fahex-sitl run --speedup 1 --sim-duration S`` as a subprocess (the daemon stops itself
when its simulated clock reaches ``S``), uploads a looping mission over MAVLink (takeoff, waypoints, DO_JUMP back to
the first waypoint with an infinite repeat count), arms, starts it, switches to as fast as possible (PARAM_SET
``SIM_SPEEDUP`` = 0) and keeps a 1 Hz GCS heartbeat while reading every message, until the daemon exits. It records

- the resident set size (RSS) of the SITL process every ``sample_s`` wall seconds (psutil); memory growth is the
  last sample minus the first sample taken after warm-up (the end of the first mission loop), plus the peak and a
  least-squares slope in MB per simulated hour;
- wall time, simulated time and the real-time factor (from the daemon's ``--stats-json``);
- clock drift: the daemon's final simulated time minus the requested one, and the drift of ``time_boot_ms`` (from
  SYSTEM_TIME) against this process's monotonic clock over the run, plus the ``time_unix_usec`` offset;
- mission loops completed (MISSION_ITEM_REACHED of the last waypoint), messages received, STATUSTEXT warnings, the
  daemon's counters and every ``*errors`` counter.

Command: ``python -m fahex_sitl.soak --hours 1 --json`` (prints figures, or one JSON object with ``--json``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

__all__ = ["run_soak", "soak_mission", "passed", "MAX_GROWTH_MB", "main"]

#: Last waypoint's sequence number in :func:`soak_mission` (its MISSION_ITEM_REACHED counts one loop).
_N_ITEMS = 12


def soak_mission(n_items: int = _N_ITEMS) -> list:
    """Takeoff, ``n_items - 1`` waypoints, then DO_JUMP to item 1 repeated forever (param2 = −1)."""
    from .bench_sitl import _items, _mav

    m = _mav()
    items = _items(n_items)
    jump = items[0].replace(command=m.MAV_CMD_DO_JUMP, frame=m.MAV_FRAME_MISSION, param1=1.0, param2=-1.0,
                            param4=0.0, x=0, y=0, z=0.0)
    from .mission.items import Mission

    return list(Mission.from_items(items + [jump]))


def _rss_mb(proc) -> float:
    return proc.memory_info().rss / 2**20


def _slope(xs: list[float], ys: list[float]) -> float:
    n = len(xs)
    if n < 2:
        return math.nan
    mx, my = sum(xs) / n, sum(ys) / n
    sxx = sum((x - mx) ** 2 for x in xs)
    return sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sxx if sxx > 0 else math.nan


def run_soak(sim_hours: float = 1.0, sample_s: float = 0.5, params: dict | None = None,
             max_wall_s: float | None = None, tlog: Path | None = None, verbose: bool = False) -> dict:
    """Fly ``sim_hours`` of simulated time as fast as possible with a looping mission; returns the figures.

    Parameters
    ----------
    sim_hours : simulated flight to run (hours).
    sample_s : wall seconds between two RSS samples of the SITL process.
    params : extra ``--param NAME=VALUE`` for the SITL (the default pack is made large enough, 100 Ah, that no
        battery failsafe interrupts an hour of flight).
    max_wall_s : give up (SIGTERM) after this many wall seconds (default: no limit).
    tlog : also write a ``.tlog`` there.
    verbose : print progress on stderr.
    """
    import psutil

    from .bench_sitl import _Client, _Daemon, _upload

    sim_s = float(sim_hours) * 3600.0
    pset = {"SIM_BATT_CAP_AH": 100.0, **(params or {})}
    args = ["--sim-duration", f"{sim_s:.6f}"]
    for k, v in pset.items():
        args += ["--param", f"{k}={v:g}"]
    if tlog is not None:
        args += ["--tlog", str(tlog)]
    items = soak_mission()
    last_wp = _N_ITEMS - 1
    samples: list[tuple[float, float]] = []      # (wall s since start, RSS MB)
    loops_at: list[float] = []                  # wall s of each completed loop
    sys_times: list[tuple] = []  # (local monotonic, time_boot_ms, time_unix_usec, local unix)
    warnings: list[str] = []
    counts = {"msgs": 0, "heartbeats": 0, "modes": set(), "armed_at_end": None}
    # start at 1x so that nothing is simulated before the client is there, then go as fast as possible (SIM_SPEEDUP)
    with _Daemon(*args, speedup=1.0) as d:
        ps = psutil.Process(d.proc.pid)
        t0 = time.monotonic()
        c = _Client(d.port)
        m = c.m
        try:
            c.hello()
            upload_s = _upload(c, items)
            for cmd in (m.MAV_CMD_COMPONENT_ARM_DISARM, m.MAV_CMD_MISSION_START):
                p1 = 1 if cmd == m.MAV_CMD_COMPONENT_ARM_DISARM else 0
                c.send(m.MAVLink_command_long_message(c.target, 1, cmd, 0, p1, 0, 0, 0, 0, 0, 0))
            c.send(m.MAVLink_param_set_message(c.target, 1, b"SIM_SPEEDUP", 0.0, m.MAV_PARAM_TYPE_REAL32))
            c.wait("PARAM_VALUE", lambda x: x.param_id == "SIM_SPEEDUP" and x.param_value == 0.0, timeout=10.0)
            last_hb = last_sample = -math.inf
            while d.proc.poll() is None:
                now = time.monotonic()
                if max_wall_s is not None and now - t0 > max_wall_s:
                    d.proc.terminate()
                    break
                if now - last_hb >= 1.0:
                    c.send(m.MAVLink_heartbeat_message(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
                    last_hb = now
                if now - last_sample >= sample_s:
                    try:
                        samples.append((now - t0, _rss_mb(ps)))
                    except psutil.Error:
                        break
                    last_sample = now
                    if verbose and len(samples) % 20 == 0:
                        print(f"soak: {now - t0:6.1f} s wall, {len(loops_at)} loops, RSS {samples[-1][1]:.1f} MB",
                              file=sys.stderr, flush=True)
                for x in c.recv(0.02):
                    if x.get_srcSystem() != c.target:
                        continue
                    counts["msgs"] += 1
                    kind = x.get_type()
                    if kind == "MISSION_ITEM_REACHED" and x.seq == last_wp:
                        loops_at.append(time.monotonic() - t0)
                    elif kind == "SYSTEM_TIME":
                        sys_times.append((time.monotonic(), x.time_boot_ms, x.time_unix_usec, time.time()))
                    elif kind == "HEARTBEAT":
                        counts["heartbeats"] += 1
                        counts["modes"].add(hex(x.custom_mode))
                        counts["armed_at_end"] = bool(x.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED)
                    elif kind == "STATUSTEXT" and x.severity <= m.MAV_SEVERITY_WARNING:
                        warnings.append(x.text)
        finally:
            c.close()
    st = d.stats
    wall = float(st.get("wall_time_s", math.nan))
    sim = float(st.get("sim_time_s", math.nan))
    # memory: warm-up ends with the first completed loop (and at least 2 s of wall time)
    warm_t = max(2.0, loops_at[0] if loops_at else 0.0)
    after = [s for s in samples if s[0] >= warm_t] or samples
    rss = [s[1] for s in after]
    growth = rss[-1] - rss[0] if rss else math.nan
    rtf = sim / wall if wall > 0 else math.nan
    slope = _slope([s[0] * rtf / 3600.0 for s in after], rss) if after else math.nan  # MB per simulated hour
    # clocks
    if len(sys_times) >= 2:
        (l0, b0, _, _), (l1, b1, _, _) = sys_times[0], sys_times[-1]
        span = l1 - l0
        boot_drift_ms = ((b1 - b0) / 1e3 - span) * 1e3
        # SYSTEM_TIME.time_unix_usec minus our clock at receipt (includes the one-way latency; the worst sample)
        unix_offset_ms = max((u / 1e6 - tt for _, _, u, tt in sys_times), key=abs) * 1e3
    else:
        span = boot_drift_ms = unix_offset_ms = math.nan
    errors = {k: v for k, v in st.items() if k.endswith("errors") or k.endswith("exceptions")}
    return {
        "requested_sim_s": sim_s,
        "sim_time_s": sim,
        "wall_time_s": wall,
        "real_time_factor": rtf,
        "stop_reason": st.get("reason"),
        "sim_clock_drift_s": sim - sim_s,
        "time_boot_ms_drift_ms": boot_drift_ms,
        "time_boot_ms_drift_span_s": span,
        "time_boot_ms_drift_ppm": boot_drift_ms / 1e3 / span * 1e6 if span and span > 0 else math.nan,
        "system_time_unix_offset_ms": unix_offset_ms,
        "rss_first_mb": samples[0][1] if samples else math.nan,
        "rss_after_warmup_mb": rss[0] if rss else math.nan,
        "rss_last_mb": rss[-1] if rss else math.nan,
        "rss_peak_mb": max(s[1] for s in samples) if samples else math.nan,
        "memory_growth_mb": growth,
        "memory_slope_mb_per_sim_hour": slope,
        "rss_samples": len(samples),
        "warmup_wall_s": warm_t,
        "mission_loops": len(loops_at),
        "mission_upload_s": upload_s,
        "msgs_received": counts["msgs"],
        "msgs_per_wall_s": counts["msgs"] / wall if wall > 0 else math.nan,
        "heartbeats_received": counts["heartbeats"],
        "modes_seen": sorted(counts["modes"]),
        "armed_at_end": counts["armed_at_end"],
        "warnings": warnings[:20],
        "errors": errors,
        "error_total": int(sum(errors.values())),
        "daemon": st,
    }


#: Memory growth (MB) after the warm-up that still counts as flat over a soak.
MAX_GROWTH_MB = 10.0


def passed(out: dict) -> bool:
    """The soak's verdict: it flew the whole requested time, with no error, and its memory stayed flat."""
    return out["stop_reason"] == "sim_duration" and out["error_total"] == 0 and out["memory_growth_mb"] < MAX_GROWTH_MB


_SHOWN = ("requested_sim_s", "sim_time_s", "wall_time_s", "real_time_factor", "sim_clock_drift_s",
          "time_boot_ms_drift_ms", "time_boot_ms_drift_ppm", "system_time_unix_offset_ms", "rss_after_warmup_mb",
          "rss_last_mb", "rss_peak_mb", "memory_growth_mb", "memory_slope_mb_per_sim_hour", "mission_loops",
          "msgs_received", "msgs_per_wall_s", "error_total")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m fahex_sitl.soak", description=__doc__.split("\n\n")[0])
    ap.add_argument("--hours", type=float, default=1.0, help="simulated hours to fly (default 1)")
    ap.add_argument("--sample", type=float, default=0.5, help="wall seconds between RSS samples")
    ap.add_argument("--max-wall", type=float, default=None, help="give up after this many wall seconds")
    ap.add_argument("--tlog", type=Path, default=None, help="also write a .tlog")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--verbose", action="store_true", help="progress on stderr")
    a = ap.parse_args(argv)
    os.environ.setdefault("MAVLINK20", "1")
    out = run_soak(a.hours, sample_s=a.sample, max_wall_s=a.max_wall, tlog=a.tlog, verbose=a.verbose)
    if a.json:
        print(json.dumps(out, sort_keys=True, default=str))
    else:
        for k in _SHOWN:
            v = out[k]
            print(f"{k:32s} {v:12.3f}" if isinstance(v, (int, float)) else f"{k:32s} {v}")
        print(f"{'stop_reason':32s} {out['stop_reason']}")
        print(f"{'modes_seen':32s} {' '.join(out['modes_seen'])}")
        if out["warnings"]:
            print(f"{'warnings':32s} {out['warnings']}")
    return 0 if passed(out) else 1


if __name__ == "__main__":
    sys.exit(main())
