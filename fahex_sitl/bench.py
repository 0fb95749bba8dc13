"""Benchmarks behind ``fahex-sitl bench``: figures printed, never asserted on wall-clock time in tests."""

from __future__ import annotations

import time

import numpy as np

__all__ = ["bench_rk4", "run_benchmarks"]


def _best_of(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def bench_rk4(payload: bool = False, steps: int = 200_000, repeats: int = 5) -> dict:
    """Microseconds per RK4 step of the vehicle with its six motors (rotor-speed input), compiled loop and per call
    from Python. Reports the best of ``repeats`` runs (the least disturbed by the other core's load)."""
    from .model import layout as L
    from .model.dynamics import new_workspace, rk4_step, rk4_steps
    from .model.params import hover_state, pack_params
    from .model.vehicle import default_vehicle

    v = default_vehicle()
    p = pack_params(v, payload=payload, ground=False)
    y = hover_state(v)
    u = y[L.ROTOR].copy() * 1.01
    d = np.zeros(L.N_DIST)
    work, diag = new_workspace()
    rk4_steps(0.0, y, u, d, p, 0, 1e-3, 10, work, diag)  # compile / load cache
    loop = _best_of(lambda: rk4_steps(0.0, y, u, d, p, 0, 1e-3, steps, work, diag), repeats) / steps
    n_calls = steps // 10

    def calls():
        for _ in range(n_calls):
            rk4_step(0.0, y, u, d, p, 0, 1e-3, work, diag)

    call = _best_of(calls, repeats) / n_calls
    return {"rk4_us_per_step": loop * 1e6, "rk4_us_per_python_call": call * 1e6}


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
        out[f"{key}_seconds"] = float(np.median(times))
        out[f"{key}_seconds_min"] = float(np.min(times))
        out[f"{key}_seconds_max"] = float(np.max(times))
        out[f"{key}_runs"] = runs
    return out


def run_benchmarks(quick: bool = False, design: bool = False, sitl: bool = True) -> dict:
    """All benchmark figures as one flat mapping."""
    steps = 20_000 if quick else 200_000
    out = {}
    r = bench_rk4(payload=False, steps=steps)
    out["rk4_us_per_step"] = r["rk4_us_per_step"]
    out["rk4_us_per_python_call"] = r["rk4_us_per_python_call"]
    r = bench_rk4(payload=True, steps=steps)
    out["rk4_payload_us_per_step"] = r["rk4_us_per_step"]
    out.update(bench_closed_loop(seconds=20.0 if quick else 120.0))
    if sitl:
        from .bench_sitl import run_sitl_benchmarks

        out.update(run_sitl_benchmarks(quick=quick))
    if design:
        out.update(bench_design())
    return out


def bench_closed_loop(seconds: float = 120.0) -> dict:
    """Real-time factor of the closed loop (1 kHz physics, 500 Hz cascade + allocation), shipped controllers,
    hovering with small disturbances, without and with the cable payload; best of three runs."""
    from .model.params import WinchProfile, hover_state
    from .model.vehicle import default_vehicle
    from .sitl.engine import DIST_FORCE, ClosedLoop

    v = default_vehicle()
    out = {}
    for label, payload in (("rtf", False), ("rtf_payload", True)):
        best = 0.0
        for _ in range(3):
            loop = ClosedLoop(v, state=hover_state(v, (0.0, 0.0, -5.0)), payload=payload,
                              winch=WinchProfile(0.1, 3.0, 1.0, seconds / 2))
            loop.add_disturbance(1.0, 3.0, DIST_FORCE, 1, 0.5)
            loop.arm()
            loop.advance(0.1)  # compile / load cache
            t0 = time.perf_counter()
            loop.advance(seconds)
            best = max(best, seconds / (time.perf_counter() - t0))
        out[label] = best
    return out
