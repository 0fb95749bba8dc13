"""The in-process benchmarks of ``fahex-sitl bench`` (:mod:`.suite` runs them with the SITL's, :mod:`.bench_sitl`):
figures printed, never asserted on wall-clock time in tests.

Every figure is the median of several runs (:data:`RUNS`, at least 5) and comes with the smallest and largest run
beside it, as ``NAME`` (median), ``NAME_min`` and ``NAME_max``: on a machine shared with other jobs one run may
be twice as slow as the next, and the spread says how far to trust the median.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

__all__ = ["RUNS", "spread", "bench_rk4", "bench_design", "bench_closed_loop", "closed_loop_rtf"]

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
