"""``fahex-sitl bench``: every figure of the benchmarks as one flat mapping (:func:`run_benchmarks`).

The physics and the closed loop in this process (:mod:`.bench`), the SITL daemon from a ground station over loopback
UDP (:mod:`.bench_sitl`) and, on request, the cascade design and analysis in fresh processes.
"""

from __future__ import annotations

from .bench import RUNS, bench_closed_loop, bench_design, bench_rk4

__all__ = ["benchmark_steps", "run_benchmarks"]


def benchmark_steps(quick: bool = False, design: bool = False, sitl: bool = True) -> list[tuple[str, object]]:
    """The benchmarks as ``(label, thunk)`` steps, each thunk returning its part of the figures."""
    steps_rk4 = 20_000 if quick else 200_000

    def rk4_payload():
        r = bench_rk4(payload=True, steps=steps_rk4)
        return {k.replace("rk4_", "rk4_payload_"): v for k, v in r.items() if k.startswith("rk4_us_per_step")}

    out: list[tuple[str, object]] = [
        ("RK4 step", lambda: bench_rk4(payload=False, steps=steps_rk4)),
        ("RK4 step with payload", rk4_payload),
        ("closed loop", lambda: bench_closed_loop(seconds=20.0 if quick else 120.0)),
    ]
    if sitl:
        from .bench_sitl import sitl_benchmark_steps     # imports the ground station only when asked for

        out += sitl_benchmark_steps(quick=quick)
    if design:
        out.append(("design and analyze, each in a fresh process", bench_design))
    return out


def run_benchmarks(quick: bool = False, design: bool = False, sitl: bool = True, bar=None) -> dict:
    """All benchmark figures as one flat mapping; ``bar``: a progress bar (tqdm) advanced once per step, its
    description set to the step running."""
    out: dict = {"runs": RUNS}
    steps = benchmark_steps(quick, design, sitl)
    if bar is not None:
        bar.total = len(steps)
        bar.refresh()
    for label, thunk in steps:
        if bar is not None:
            bar.set_description(f"bench: {label}")
        out.update(thunk())
        if bar is not None:
            bar.update()
    return out
