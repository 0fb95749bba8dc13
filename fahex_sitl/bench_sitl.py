"""Old path of :mod:`fahex_sitl.perf.bench_sitl` (kept while the other parts of the restructure move to it)."""

from .perf.bench_sitl import (  # noqa: F401
    LOOP_PARTS, RATE_REQUESTS, bench_command_latency, bench_mission_upload, bench_real_time_factor,
    bench_telemetry_rates, bench_vehicles_at_1x, run_sitl_benchmarks,
)
