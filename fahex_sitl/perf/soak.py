"""Soak run: hours of simulated flight, missions in a loop, as fast as possible, with the SITL's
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

Command: ``fahex-sitl bench --soak 1 --json`` or ``python -m fahex_sitl.perf.soak --hours 1 --json`` (prints
figures, or one JSON object with ``--json``); the exit status is 1 when the run fails :func:`failures`.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from ..testing.gcs import Gcs
from ..testing.gcs import mavlink as m
from .sitl_process import SitlProcess, looping_mission

__all__ = ["run_soak", "soak_mission", "failures", "passed", "report_failures", "MAX_GROWTH_MB", "main"]

#: Items before the DO_JUMP in :func:`soak_mission` (the MISSION_ITEM_REACHED of the last one counts one loop).
_N_ITEMS = 12
#: Memory growth (MB) after the warm-up that still counts as flat over a soak.
MAX_GROWTH_MB = 10.0


def soak_mission(n_items: int = _N_ITEMS) -> list:
    """Takeoff, ``n_items - 1`` waypoints, then DO_JUMP to item 1 repeated forever (param2 = −1)."""
    return looping_mission(n_items)


def failures(out: dict) -> list[str]:
    """The soak's criterion, what :func:`run_soak` returned fails of it (empty: passed): it flew the whole requested
    time, with no error, and its memory stayed flat (growth after the warm-up under :data:`MAX_GROWTH_MB`)."""
    bad = []
    if out["stop_reason"] != "sim_duration":
        bad.append(f"stopped by {out['stop_reason']!r}, not at the requested simulated time")
    if out["error_total"] != 0:
        bad.append(f"{out['error_total']} errors: {out['errors']}")
    if not out["memory_growth_mb"] < MAX_GROWTH_MB:
        bad.append(f"memory grew {out['memory_growth_mb']:.1f} MB after the warm-up (limit {MAX_GROWTH_MB:g} MB)")
    return bad


def passed(out: dict) -> bool:
    """The soak's verdict: :func:`failures` found nothing."""
    return not failures(out)


def _rss_mb(proc) -> float:
    return proc.memory_info().rss / 2**20


def _slope(xs: list[float], ys: list[float]) -> float:
    n = len(xs)
    if n < 2:
        return math.nan
    mx, my = sum(xs) / n, sum(ys) / n
    sxx = sum((x - mx) ** 2 for x in xs)
    return sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sxx if sxx > 0 else math.nan


@dataclass
class _Seen:
    """What the ground station recorded over a soak (wall times in seconds since the client started)."""

    t0: float
    last_wp: int
    samples: list[tuple[float, float]] = field(default_factory=list)   # (wall s, RSS MB)
    loops_at: list[float] = field(default_factory=list)                # wall s of each completed loop
    sys_times: list[tuple] = field(default_factory=list)  # (local monotonic, time_boot_ms, time_unix_usec, unix)
    warnings: list[str] = field(default_factory=list)
    msgs: int = 0
    heartbeats: int = 0
    modes: set = field(default_factory=set)
    armed_at_end: bool | None = None

    def message(self, x) -> None:
        """Count one message from the vehicle."""
        self.msgs += 1
        kind = x.get_type()
        if kind == "MISSION_ITEM_REACHED" and x.seq == self.last_wp:
            self.loops_at.append(time.monotonic() - self.t0)
        elif kind == "SYSTEM_TIME":
            self.sys_times.append((time.monotonic(), x.time_boot_ms, x.time_unix_usec, time.time()))
        elif kind == "HEARTBEAT":
            self.heartbeats += 1
            self.modes.add(hex(x.custom_mode))
            self.armed_at_end = bool(x.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED)
        elif kind == "STATUSTEXT" and x.severity <= m.MAV_SEVERITY_WARNING:
            self.warnings.append(x.text)


def _start_flight(c: Gcs, items: list) -> float:
    """Upload the looping mission, arm, start it, then go as fast as possible (SIM_SPEEDUP = 0); returns the
    upload's seconds."""
    c.wait_heartbeat()
    t0 = time.perf_counter()
    if c.upload_mission(items, 30.0) != m.MAV_MISSION_ACCEPTED:
        raise RuntimeError("the soak mission was refused")
    upload_s = time.perf_counter() - t0
    c.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    c.command(m.MAV_CMD_MISSION_START, 0, 0)
    c.set_param("SIM_SPEEDUP", 0.0)
    return upload_s


def _watch(d: SitlProcess, c: Gcs, seen: _Seen, sample_s: float, max_wall_s: float | None, verbose: bool) -> None:
    """Read everything until the daemon exits (or ``max_wall_s``: SIGTERM), a 1 Hz heartbeat, RSS samples."""
    import psutil

    ps = psutil.Process(d.proc.pid)
    last_sample = -math.inf
    while d.proc.poll() is None:
        now = time.monotonic()
        if max_wall_s is not None and now - seen.t0 > max_wall_s:
            d.proc.terminate()
            break
        c.keepalive(1.0)
        if now - last_sample >= sample_s:
            try:
                seen.samples.append((now - seen.t0, _rss_mb(ps)))
            except psutil.Error:
                break
            last_sample = now
            if verbose and len(seen.samples) % 20 == 0:
                print(f"soak: {now - seen.t0:6.1f} s wall, {len(seen.loops_at)} loops, RSS "
                      f"{seen.samples[-1][1]:.1f} MB", file=sys.stderr, flush=True)
        for x in c.messages(0.02):
            seen.message(x)


def _memory(seen: _Seen, rtf: float) -> dict:
    """RSS figures; the warm-up ends with the first completed loop (and at least 2 s of wall time)."""
    warm_t = max(2.0, seen.loops_at[0] if seen.loops_at else 0.0)
    after = [s for s in seen.samples if s[0] >= warm_t] or seen.samples
    rss = [s[1] for s in after]
    slope = _slope([s[0] * rtf / 3600.0 for s in after], rss) if after else math.nan  # MB per simulated hour
    return {"rss_first_mb": seen.samples[0][1] if seen.samples else math.nan,
            "rss_after_warmup_mb": rss[0] if rss else math.nan,
            "rss_last_mb": rss[-1] if rss else math.nan,
            "rss_peak_mb": max(s[1] for s in seen.samples) if seen.samples else math.nan,
            "memory_growth_mb": rss[-1] - rss[0] if rss else math.nan,
            "memory_slope_mb_per_sim_hour": slope,
            "rss_samples": len(seen.samples),
            "warmup_wall_s": warm_t}


def _clocks(seen: _Seen) -> dict:
    """Drift of SYSTEM_TIME's ``time_boot_ms`` against this process's monotonic clock, and the worst offset of its
    ``time_unix_usec`` from our clock at receipt (the one-way latency included)."""
    if len(seen.sys_times) >= 2:
        (l0, b0, _, _), (l1, b1, _, _) = seen.sys_times[0], seen.sys_times[-1]
        span = l1 - l0
        boot_drift_ms = ((b1 - b0) / 1e3 - span) * 1e3
        unix_offset_ms = max((u / 1e6 - tt for _, _, u, tt in seen.sys_times), key=abs) * 1e3
    else:
        span = boot_drift_ms = unix_offset_ms = math.nan
    return {"time_boot_ms_drift_ms": boot_drift_ms,
            "time_boot_ms_drift_span_s": span,
            "time_boot_ms_drift_ppm": boot_drift_ms / 1e3 / span * 1e6 if span and span > 0 else math.nan,
            "system_time_unix_offset_ms": unix_offset_ms}


def _figures(sim_s: float, st: dict, seen: _Seen, upload_s: float) -> dict:
    """The soak's figures (the order in which ``fahex-sitl bench --soak`` prints them)."""
    wall = float(st.get("wall_time_s", math.nan))
    sim = float(st.get("sim_time_s", math.nan))
    rtf = sim / wall if wall > 0 else math.nan
    errors = {k: v for k, v in st.items() if k.endswith("errors") or k.endswith("exceptions")}
    return {"requested_sim_s": sim_s, "sim_time_s": sim, "wall_time_s": wall, "real_time_factor": rtf,
            "stop_reason": st.get("reason"), "sim_clock_drift_s": sim - sim_s, **_clocks(seen),
            **_memory(seen, rtf), "mission_loops": len(seen.loops_at), "mission_upload_s": upload_s,
            "msgs_received": seen.msgs, "msgs_per_wall_s": seen.msgs / wall if wall > 0 else math.nan,
            "heartbeats_received": seen.heartbeats, "modes_seen": sorted(seen.modes),
            "armed_at_end": seen.armed_at_end, "warnings": seen.warnings[:20], "errors": errors,
            "error_total": int(sum(errors.values())), "daemon": st}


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
    sim_s = float(sim_hours) * 3600.0
    args = ["--sim-duration", f"{sim_s:.6f}"]
    for k, v in {"SIM_BATT_CAP_AH": 100.0, **(params or {})}.items():
        args += ["--param", f"{k}={v:g}"]
    if tlog is not None:
        args += ["--tlog", str(tlog)]
    # start at 1x so that nothing is simulated before the client is there, then go as fast as possible (SIM_SPEEDUP)
    with SitlProcess(*args, speedup=1.0) as d:
        seen = _Seen(t0=time.monotonic(), last_wp=_N_ITEMS - 1)
        c = d.client()
        try:
            upload_s = _start_flight(c, soak_mission())
            _watch(d, c, seen, sample_s, max_wall_s, verbose)
        finally:
            c.close()
    return _figures(sim_s, d.stats, seen, upload_s)


_SHOWN = ("requested_sim_s", "sim_time_s", "wall_time_s", "real_time_factor", "sim_clock_drift_s",
          "time_boot_ms_drift_ms", "time_boot_ms_drift_ppm", "system_time_unix_offset_ms", "rss_after_warmup_mb",
          "rss_last_mb", "rss_peak_mb", "memory_growth_mb", "memory_slope_mb_per_sim_hour", "mission_loops",
          "msgs_received", "msgs_per_wall_s", "error_total")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m fahex_sitl.perf.soak", description=__doc__.split("\n\n")[0])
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
    return report_failures(out)


def report_failures(out: dict) -> int:
    """Print what the run fails of the criterion on stderr; the exit status (0: passed, 1: failed)."""
    bad = failures(out)
    for line in bad:
        print(f"soak failed: {line}", file=sys.stderr)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
