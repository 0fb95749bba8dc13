"""``fahex-sitl bench``: every figure of the benchmarks as one flat mapping (:func:`run_benchmarks`).

The physics and the closed loop in this process (:mod:`.bench`), the SITL daemon from a ground station over loopback
UDP (:mod:`.bench_sitl`) and, on request, the cascade design and analysis in fresh processes.
"""

from __future__ import annotations

from .bench import RUNS, bench_closed_loop, bench_design, bench_rk4

__all__ = ["run_benchmarks"]


def run_benchmarks(quick: bool = False, design: bool = False, sitl: bool = True) -> dict:
    """All benchmark figures as one flat mapping."""
    steps = 20_000 if quick else 200_000
    out: dict = {"runs": RUNS}
    out.update(bench_rk4(payload=False, steps=steps))
    r = bench_rk4(payload=True, steps=steps)
    out.update({k.replace("rk4_", "rk4_payload_"): v for k, v in r.items() if k.startswith("rk4_us_per_step")})
    out.update(bench_closed_loop(seconds=20.0 if quick else 120.0))
    if sitl:
        from .bench_sitl import run_sitl_benchmarks     # imports the ground station only when asked for

        out.update(run_sitl_benchmarks(quick=quick))
    if design:
        out.update(bench_design())
    return out
