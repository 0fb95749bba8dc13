"""The table ``fahex-sitl bench`` prints: each figure with what it measures, its unit and its target.

The figures are those of :func:`fahex_sitl.perf.bench.run_benchmarks` and
:func:`fahex_sitl.perf.campaign.bench_campaign` (``NAME`` the median of the runs, ``NAME_min`` and ``NAME_max``
beside it); ``--json`` prints them as they are, this module only lays them out for a person.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["Figure", "FIGURES", "format_table"]


@dataclass(frozen=True)
class Figure:
    """One printed figure: its key, what it is, its unit, a scale applied for printing, and its target."""

    key: str
    what: str
    unit: str = ""
    scale: float = 1.0
    target: tuple[str, float] | None = None    # (">=" | "<=" | "<", value), in printed units
    digits: int = 3

    def met(self, value: float) -> bool | None:
        if self.target is None or not math.isfinite(value):
            return None
        op, t = self.target
        return {">=": value >= t, "<=": value <= t, "<": value < t}[op]


#: Every figure of ``fahex-sitl bench`` and ``fahex-sitl bench --campaign``, in the order printed.
FIGURES = (
    Figure("rk4_us_per_step", "RK4 step of the vehicle and its six motors, compiled", "µs"),
    Figure("rk4_payload_us_per_step", "the same with the cable payload", "µs"),
    Figure("rk4_us_per_python_call", "one RK4 step called from Python", "µs"),
    Figure("rtf", "closed loop (1 kHz physics, 500 Hz cascade), no MAVLink", "× real time",
           target=(">=", 500), digits=0),
    Figure("rtf_payload", "the same with the cable payload", "× real time", digits=0),
    Figure("sitl_upload_200_items_s", "200-item mission upload over loopback", "s",
           target=("<", 0.5)),
    Figure("sitl_command_ack_median_ms", "COMMAND_ACK latency at 1x, median", "ms", target=("<", 1.0)),
    Figure("sitl_command_ack_p95_ms", "COMMAND_ACK latency at 1x, 95th percentile", "ms"),
    Figure("sitl_rate_worst_error_1x", "telemetry rate error at 1x, worst of 5 streams", "%", scale=100,
           target=("<=", 5.0), digits=2),
    Figure("sitl_rate_worst_error_10x", "telemetry rate error at 10x, worst of 5 streams", "%", scale=100,
           target=("<=", 5.0), digits=2),
    Figure("sitl_real_time_factor_afap", "SITL as fast as possible, steady state (mission, client)", "× real time", target=(">=", 300), digits=0),
    Figure("sitl_real_time_factor_afap_whole", "the same, process start to exit", "× real time",
           digits=0),
    Figure("sitl_overhead", "SITL overhead: closed loop alone / SITL", "",
           digits=2),
    Figure("sitl_ms_per_sim_s_physics", "SITL time per simulated s: compiled closed loop", "ms", digits=2),
    Figure("sitl_ms_per_sim_s_autopilot", "  autopilot logic and flight log", "ms", digits=2),
    Figure("sitl_ms_per_sim_s_mavlink_in", "  socket polling and receiving", "ms", digits=2),
    Figure("sitl_ms_per_sim_s_mavlink_out", "  telemetry encoding and sending, protocol timers", "ms", digits=2),
    Figure("sitl_ms_per_sim_s_other", "  pacer, clocks, bookkeeping, tlog", "ms", digits=2),
    Figure("sitl_vehicles_at_1x", "vehicles flown together at 1x, a client reading each", "",
           digits=0),
    Figure("sitl_cpu_per_vehicle_at_1x", "CPU per vehicle at 1x", "% of a core", scale=100, digits=1),
    Figure("sitl_msgs_per_vehicle_s_at_1x", "messages read from each vehicle at 1x", "per s", digits=0),
    Figure("design_seconds", "fahex-sitl design --no-plots, in a fresh process", "s", digits=1),
    Figure("analyze_seconds", "fahex-sitl analyze --no-plots, in a fresh process", "s", digits=1),
    Figure("campaign_flights_per_s_1", "campaign flights (4 s hover_pulse), pool of 1 worker", "per s",
           digits=1),
    Figure("campaign_flights_per_s_2", "the same, pool of 2 workers", "per s", digits=1),
    Figure("campaign_scaling_efficiency", "scaling 1 -> 2 workers: rate_2 / (2 rate_1)", "", target=(">=", 0.85),
           digits=2),
    Figure("campaign_cpu_ms_per_flight_1", "CPU per flight in the pool, 1 worker", "ms", digits=1),
    Figure("campaign_cpu_ms_per_flight_2", "CPU per flight in the pool, 2 workers", "ms", digits=1),
    Figure("campaign_ms_per_flight_in_process", "one flight, in-process loop", "ms", digits=1),
    Figure("campaign_overhead_ms_per_flight_local_pool", "overhead per flight, pool of 1 (its start included)", "ms", digits=1),
    Figure("campaign_overhead_ms_per_flight_dask", "overhead per flight, Dask, one flight per task",
           "ms", digits=1),
    Figure("campaign_overhead_ms_per_flight_dask_chunked", "overhead per flight, Dask, the engine's chunks", "ms",
           digits=1),
)


def format_table(data: dict) -> str:
    """The figures present in ``data`` as a text table: what, median [min - max] with the unit, the target and
    whether it is met; a line says how many runs each median is of."""
    rows = []
    for f in FIGURES:
        if f.key not in data:
            continue
        v = float(data[f.key]) * f.scale
        lo, hi = (data.get(f"{f.key}{s}") for s in ("_min", "_max"))
        num = f"{v:.{f.digits}f}"
        if lo is not None and hi is not None:
            num += f" [{float(lo) * f.scale:.{f.digits}f} - {float(hi) * f.scale:.{f.digits}f}]"
        target = "" if f.target is None else f"{f.target[0]} {f.target[1]:g}"
        met = {None: "", True: "met", False: "NOT MET"}[f.met(v)]
        rows.append((f.what, f"{num} {f.unit}".rstrip(), target, met))
    if not rows:
        return ""
    w = [max(len(r[i]) for r in rows) for i in range(3)]
    head = ("figure", "median [min - max]", "target", "")
    w = [max(a, len(b)) for a, b in zip(w, head)]
    lines = [f"{head[0]:<{w[0]}}  {head[1]:<{w[1]}}  {head[2]:<{w[2]}}".rstrip(),
             f"{'-' * w[0]}  {'-' * w[1]}  {'-' * w[2]}"]
    lines += [f"{a:<{w[0]}}  {b:<{w[1]}}  {c:<{w[2]}}  {d}".rstrip() for a, b, c, d in rows]
    runs = data.get("runs")
    runs_note = f"each figure the median of {runs} runs" if runs else "each figure the median of the runs"
    if "design_runs" in data:
        runs_note += f" ({data['design_runs']} for design and analyze)"
    lines.append(f"({runs_note}, smallest and largest in brackets; --json for every field)")
    return "\n".join(lines)
