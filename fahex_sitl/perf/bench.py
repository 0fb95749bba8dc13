"""Benchmarks behind ``fahex-sitl bench``: figures printed, never asserted on wall-clock time in tests.

Every figure is the median of several runs (:data:`RUNS`, at least 5) and comes with the smallest and largest run
beside it, as ``NAME`` (median), ``NAME_min`` and ``NAME_max``: on a machine shared with other jobs one run may
be twice as slow as the next, and the spread says how far to trust the median.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

__all__ = ["RUNS", "spread", "bench_rk4", "bench_closed_loop", "closed_loop_rtf", "benchmark_steps", "run_benchmarks"]

RUNS = 5


def spread(name: str, values) -> dict:
    """``{name: median, name_min: min, name_max: max}`` of the runs ``values``."""
    v = [float(x) for x in values]
    return {name: statistics.median(v), f"{name}_min": min(v), f"{name}_max": max(v)}


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def bench_rk4(payload: bool = False, steps: int = 200_000, runs: int = RUNS) -> dict:
    """Microseconds per RK4 step of the vehicle with its six motors (rotor-speed input), compiled loop and per call
    from Python; ``runs`` runs each."""
    from ..model import layout as L
    from ..model.dynamics import new_workspace, rk4_step, rk4_steps
    from ..model.params import hover_state, pack_params
    from ..model.vehicle import default_vehicle

    v = default_vehicle()
    p = pack_params(v, payload=payload, ground=False)
    y = hover_state(v)
    u = y[L.ROTOR].copy() * 1.01
    d = np.zeros(L.N_DIST)
    work, diag = new_workspace()
    rk4_steps(0.0, y, u, d, p, 0, 1e-3, 10, work, diag)  # compile / load cache
    loop = [_timed(lambda: rk4_steps(0.0, y, u, d, p, 0, 1e-3, steps, work, diag)) / steps * 1e6
            for _ in range(runs)]
    n_calls = steps // 10

    def calls():
        for _ in range(n_calls):
            rk4_step(0.0, y, u, d, p, 0, 1e-3, work, diag)

    call = [_timed(calls) / n_calls * 1e6 for _ in range(runs)]
    return {**spread("rk4_us_per_step", loop), **spread("rk4_us_per_python_call", call)}


def bench_design(runs: int = 3) -> dict:
    """Wall-clock seconds of ``fahex-sitl design`` (four loops: full-order references, structured syntheses,
    analysis, artifacts) and of ``fahex-sitl analyze`` (μ margins, worst case, draws, flights), each run alone in a
    fresh process: median, min and max of ``runs`` runs."""
    import subprocess
    import sys
    import tempfile

    out = {}
    for key, args in (("design", ["design", "--json", "--no-plots", "--output"]),
                      ("analyze", ["analyze", "--json", "--no-plots"])):
        times = []
        for _ in range(runs):
            with tempfile.TemporaryDirectory() as tmp:
                cmd = [sys.executable, "-m", "fahex_sitl.cli", *args] + ([tmp] if key == "design" else [])
                t0 = time.perf_counter()
                r = subprocess.run(cmd, capture_output=True, text=True)
                times.append(time.perf_counter() - t0)
                if r.returncode != 0:
                    raise RuntimeError(f"fahex-sitl {key} failed: {r.stderr.strip().splitlines()[-1:]}")
        out.update(spread(f"{key}_seconds", times))
        out[f"{key}_runs"] = runs
    return out


def closed_loop_rtf(seconds: float = 120.0, payload: bool = False) -> float:
    """Real-time factor of one closed-loop run (1 kHz physics, 500 Hz cascade + allocation), shipped controllers,
    hovering with a small disturbance (and the winched cable payload with ``payload``)."""
    from ..model.params import WinchProfile, hover_state
    from ..model.vehicle import default_vehicle
    from ..sim.closed_loop import ClosedLoop
    from ..sim.layout import DIST_FORCE

    v = default_vehicle()
    loop = ClosedLoop(v, state=hover_state(v, (0.0, 0.0, -5.0)), payload=payload,
                      winch=WinchProfile(0.1, 3.0, 1.0, seconds / 2))
    loop.add_disturbance(1.0, 3.0, DIST_FORCE, 1, 0.5)
    loop.arm()
    loop.advance(0.1)  # compile / load cache
    return seconds / _timed(lambda: loop.advance(seconds))


def bench_closed_loop(seconds: float = 120.0, runs: int = RUNS) -> dict:
    """``rtf`` and ``rtf_payload``: :func:`closed_loop_rtf` without and with the payload, ``runs`` runs each."""
    out = {}
    for label, payload in (("rtf", False), ("rtf_payload", True)):
        out.update(spread(label, [closed_loop_rtf(seconds, payload) for _ in range(runs)]))
    return out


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
        from .bench_sitl import sitl_benchmark_steps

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
