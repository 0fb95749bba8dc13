"""Old path of :mod:`fahex_sitl.perf.bench` (kept while the other parts of the restructure move to it)."""

from .perf.bench import (  # noqa: F401
    RUNS, bench_closed_loop, bench_design, bench_rk4, closed_loop_rtf, run_benchmarks, spread,
)
