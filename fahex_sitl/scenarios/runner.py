"""Run a scenario in closed loop with the nonlinear model and report metrics and how the run ended."""

from __future__ import annotations

import enum
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..control.artifact import ControllerArtifact, load_cascade
from ..model import layout as L
from ..model.params import WinchProfile, hover_state, initial_state
from ..model.rotation import cos_tilt
from ..model.vehicle import VehicleConfig, load_vehicle
from ..model.wind import Gust, WindConfig
from ..sim import layout as S
from ..sim.closed_loop import ClosedLoop
from ..sim.layout import DIST_FORCE, DIST_TORQUE
from ..sim.options import EngineOptions
from .spec import AXES, Scenario, load_scenario

__all__ = ["ExitStatus", "ScenarioResult", "Perturbation", "load_models", "build_closed_loop", "run_scenario",
           "run_file"]

CRASH_SPEED = 2.0  # m/s: a touchdown faster than this is a crash
CHUNK = 0.05       # s: how often waypoints are checked


class ExitStatus(str, enum.Enum):
    """Why a run ended."""

    COMPLETED = "completed"   # ran its duration, every waypoint reached
    LANDED = "landed"         # on the ground at the end, gently
    TIMEOUT = "timeout"       # duration over before every waypoint was reached
    DIVERGED = "diverged"     # non-finite or runaway state
    CRASHED = "crashed"       # hit the ground too fast or turned over


@dataclass(frozen=True)
class Perturbation:
    """Differences between the true plant and the nominal one the design assumed (Monte Carlo)."""

    mass_scale: float = 1.0
    inertia_scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    time_constant_scale: tuple[float, ...] = (1.0,) * 6


@dataclass
class ScenarioResult:
    name: str
    status: ExitStatus
    metrics: dict
    passed: bool
    failures: list[str]
    loop: ClosedLoop = field(repr=False)
    wall_seconds: float = 0.0

    def to_dict(self) -> dict:
        return {"name": self.name, "status": self.status.value, "passed": self.passed, "failures": self.failures,
                "metrics": self.metrics, "wall_seconds": self.wall_seconds}


def _resolve(base: Path, p: str | None) -> Path | None:
    if p is None:
        return None
    q = Path(p)
    return q if q.is_absolute() else base / q


def _options(scn: Scenario) -> EngineOptions:
    c = scn.cascade
    return EngineOptions(physics_hz=scn.rates.physics_hz, control_hz=scn.rates.control_hz,
                         lateral_mode=c.lateral_mode, flat_limit=c.flat_limit, max_tilt_deg=c.max_tilt_deg,
                         tilt_time_constant=c.tilt_time_constant, flat_share=c.flat_share,
                         max_speed_h=c.max_speed_h, max_speed_up=c.max_speed_up, max_speed_down=c.max_speed_down,
                         max_accel=c.max_accel)


def load_models(scn: Scenario, base_dir: str | Path = ".", *, vehicle: VehicleConfig | None = None
                ) -> tuple[VehicleConfig, dict[str, ControllerArtifact]]:
    """The scenario's vehicle (with its sensor noise) and its controllers, read once: everything below (the closed
    loop, the cascade, the allocation, the model) receives them."""
    base = Path(base_dir)
    v = vehicle or load_vehicle(_resolve(base, scn.vehicle))
    if scn.noise is not None:
        v = v.replace(sensors=scn.noise)
    ctrl = load_cascade(_resolve(base, scn.controllers), vehicle_hash=v.hash(), dt=1.0 / scn.rates.control_hz)
    return v, ctrl


def build_closed_loop(scn: Scenario, base_dir: str | Path = ".", *, vehicle: VehicleConfig | None = None,
                      perturbation: Perturbation | None = None, log: bool = True,
                      models: tuple[VehicleConfig, dict[str, ControllerArtifact]] | None = None) -> ClosedLoop:
    """A :class:`ClosedLoop` set up as the scenario says (vehicle, controllers, payload, wind, noise, initial state,
    force/torque disturbances). ``models``: what :func:`load_models` returned, to fly several runs of one scenario
    without reading the files again (else they are read here)."""
    v, ctrl = models if models is not None else load_models(scn, base_dir, vehicle=vehicle)
    opts = _options(scn)
    yaw = math.radians(scn.initial.yaw_deg)
    if scn.initial.hover:
        y0 = hover_state(v, scn.initial.pos, yaw)
    else:
        y0 = initial_state(pos_ned=scn.initial.pos, euler=(0.0, 0.0, yaw))
    payload = scn.payload is not None and scn.payload.attached
    winch = None
    if payload:
        w = scn.payload.winch
        winch = WinchProfile(w.length_start, w.length_end, w.t_start, w.duration)
        a = math.radians(scn.payload.initial_angle_deg)
        y0[L.CABLE_Q] = (math.sin(a), 0.0, math.cos(a))
    wd = scn.wind
    wind = WindConfig(wd.speed, wd.direction_deg, 0.0, wd.turbulence, wd.turbulence_time,
                      tuple(Gust(g.t_start, g.duration, tuple(g.amplitude)) for g in wd.gusts))
    pert = perturbation or Perturbation()
    tcs = np.asarray(v.rotors.time_constant) * np.asarray(pert.time_constant_scale)
    capacity = int(scn.duration * opts.control_hz) + 10 if log else 0
    loop = ClosedLoop(v, ctrl, opts, np.random.default_rng(scn.seed), payload=payload, winch=winch, wind=wind,
                      state=y0, log_capacity=capacity, time_constants=tcs, mass_scale=pert.mass_scale,
                      inertia_scale=np.asarray(pert.inertia_scale))
    for d in scn.disturbances:
        if d.kind in ("force", "torque"):
            end = d.t_start + d.duration if d.duration is not None else math.inf
            kind = DIST_FORCE if d.kind == "force" else DIST_TORQUE
            loop.add_disturbance(d.t_start, end, kind, AXES.index(d.axis), d.value)
    loop.goto(scn.initial.pos, yaw)
    return loop


def _kick(loop: ClosedLoop, axis: int, value: float) -> None:
    """Add ``value`` rad/s to the cable's angular velocity about NED ``axis`` (kept perpendicular to the cable)."""
    y = loop.y
    w = y[L.CABLE_W].copy()
    w[axis] += value
    q = y[L.CABLE_Q]
    y[L.CABLE_W] = w - (w @ q) * q


def _fail(loop: ClosedLoop, f) -> None:
    """Apply a scheduled failure (rotor health, or a measurement group of the cascade)."""
    if f.unit == "motor":
        health = loop.health.copy()
        health[f.instance - 1] = {"off": 0.0, "degraded": 0.5, "ok": 1.0}[f.mode]
        loop.set_rotor_health(health)
    else:
        loop.set_sensor_fault(f.unit, f.mode)


def run_scenario(scn: Scenario, base_dir: str | Path = ".", *, vehicle: VehicleConfig | None = None,
                 perturbation: Perturbation | None = None, log: bool = True,
                 models: tuple[VehicleConfig, dict[str, ControllerArtifact]] | None = None) -> ScenarioResult:
    """Fly ``scn`` and evaluate it (``models``: see :func:`build_closed_loop`)."""
    wall0 = time.perf_counter()
    loop = build_closed_loop(scn, base_dir, vehicle=vehicle, perturbation=perturbation, log=log, models=models)
    loop.arm()
    # discrete events: setpoints, attitude commands, payload kicks
    events: list[tuple[float, int, object]] = []
    for s in scn.setpoints:
        events.append((s.t, 0, s))
    for a in scn.attitude:
        events.append((a.t, 1, a))
    for d in scn.disturbances:
        if d.kind == "payload_kick":
            events.append((d.t_start, 2, d))
    for f in scn.failures:
        events.append((f.t, 3, f))
    events.sort(key=lambda e: (e[0], e[1]))
    wp_index, hold_until, reached_at = 0, None, []
    status = None
    if scn.waypoints:
        wp = scn.waypoints[0]
        loop.goto(wp.pos, math.radians(wp.yaw_deg))
        if wp.speed:
            loop.set_speed_limit(wp.speed)
    ei = 0
    while loop.t < scn.duration - 1e-9:
        while ei < len(events) and events[ei][0] <= loop.t + 1e-9:
            _, kind, ev = events[ei]
            if kind == 0:
                loop.goto(ev.pos, math.radians(ev.yaw_deg))
            elif kind == 1:
                loop.attitude(None if ev.roll_deg is None else math.radians(ev.roll_deg), math.radians(ev.pitch_deg))
            elif kind == 3:
                _fail(loop, ev)
            elif loop.p[L.P_PAY_ON]:
                _kick(loop, AXES.index(ev.axis), ev.value)
            ei += 1
        t_next = min(scn.duration, loop.t + CHUNK)
        if ei < len(events):
            t_next = min(t_next, events[ei][0])
        loop.advance(max(t_next - loop.t, loop.dt))
        if loop.diverged:
            status = ExitStatus.DIVERGED
            break
        if loop.stats[S.ST_TOUCHDOWN] > CRASH_SPEED or cos_tilt(*loop.y[6:10]) < 0.0:   # too fast, or upside down
            status = ExitStatus.CRASHED
            break
        if scn.waypoints and wp_index < len(scn.waypoints):
            wp = scn.waypoints[wp_index]
            if hold_until is None and np.linalg.norm(loop.y[L.POS] - np.asarray(wp.pos)) <= wp.acceptance:
                hold_until = loop.t + wp.hold
                reached_at.append(loop.t)
            if hold_until is not None and loop.t >= hold_until - 1e-9:
                wp_index += 1
                hold_until = None
                if wp_index < len(scn.waypoints):
                    nxt = scn.waypoints[wp_index]
                    loop.goto(nxt.pos, math.radians(nxt.yaw_deg))
                    loop.set_speed_limit(nxt.speed or scn.cascade.max_speed_h)
    if status is None:
        if scn.waypoints and wp_index < len(scn.waypoints):
            status = ExitStatus.TIMEOUT
        elif loop.stats[S.ST_ON_GROUND] and loop.y[2] >= loop.p[L.P_GROUND_Z]:
            status = ExitStatus.LANDED
        else:
            status = ExitStatus.COMPLETED
    metrics = _metrics(scn, loop, reached_at)
    failures = _check(scn, status, metrics)
    return ScenarioResult(scn.name, status, metrics, not failures, failures, loop, time.perf_counter() - wall0)


def _metrics(scn: Scenario, loop: ClosedLoop, reached_at: list[float]) -> dict:
    st = loop.stats
    m: dict = {"t_end": loop.t, "max_touchdown_speed": float(st[S.ST_TOUCHDOWN]),
               "saturated_time": float(st[S.ST_SAT_TICKS] * loop.dt), "slack_cable_steps": int(st[S.ST_SLACK_STEPS]),
               "max_tilt_deg": math.degrees(st[S.ST_MAX_TILT]), "waypoints_reached": len(reached_at),
               "waypoint_times": [round(t, 3) for t in reached_at]}
    if loop.log_rows == 0:
        return m
    t = loop.logged("t")[:, 0]
    err = np.linalg.norm(loop.logged("pos") - loop.logged("ref_pos"), axis=1)
    k = t >= scn.metrics_after
    m["rms_pos_error"] = float(np.sqrt(np.mean(err[k] ** 2))) if k.any() else 0.0
    m["max_pos_error"] = float(np.max(err[k])) if k.any() else 0.0
    # recovery after each disturbance: time from its onset until the error stays within the band (until the next
    # disturbance's onset or the end of the run)
    onsets = sorted({d.t_start for d in scn.disturbances})
    rec = []
    for i, t0 in enumerate(onsets):
        t1 = onsets[i + 1] if i + 1 < len(onsets) else t[-1]
        w = (t >= t0) & (t < t1)
        if not w.any():
            continue
        out_of_band = np.where(err[w] > scn.recovery_band)[0]
        if out_of_band.size == 0:
            rec.append({"t": t0, "recovery_time": 0.0, "peak_error": float(err[w].max())})
        elif out_of_band[-1] == w.sum() - 1:
            rec.append({"t": t0, "recovery_time": None, "peak_error": float(err[w].max())})
        else:
            tr = t[w][out_of_band[-1] + 1] - t0
            rec.append({"t": t0, "recovery_time": float(tr), "peak_error": float(err[w].max())})
    m["disturbances"] = rec
    times = [r["recovery_time"] for r in rec]
    m["max_recovery_time"] = None if any(x is None for x in times) else (max(times) if times else 0.0)
    m["recovered_all"] = all(x is not None for x in times)
    return m


def _check(scn: Scenario, status: ExitStatus, m: dict) -> list[str]:
    p = scn.pass_
    f = []
    if status.value not in p.end:
        f.append(f"ended {status.value}, expected {' or '.join(p.end)}")
    for key, metric in (("max_pos_error", "max_pos_error"), ("rms_pos_error", "rms_pos_error"),
                        ("max_tilt_deg", "max_tilt_deg"), ("max_saturated_time", "saturated_time")):
        lim = getattr(p, key)
        if lim is not None and metric in m and m[metric] > lim:
            f.append(f"{metric} = {m[metric]:.4g} > {lim:g}")
    if p.min_tilt_deg is not None and m.get("max_tilt_deg", 0.0) < p.min_tilt_deg:
        f.append(f"max_tilt_deg = {m.get('max_tilt_deg', 0.0):.4g} < {p.min_tilt_deg:g} (expected to bank)")
    if p.max_recovery_time is not None:
        r = m.get("max_recovery_time")
        if r is None:
            f.append("a disturbance was not recovered from before the next one / the end")
        elif r > p.max_recovery_time:
            f.append(f"max_recovery_time = {r:.4g} > {p.max_recovery_time:g}")
    return f


def run_file(path: str | Path, **kwargs) -> ScenarioResult:
    """Load and run a scenario file (paths inside it are relative to the file)."""
    path = Path(path)
    return run_scenario(load_scenario(path), path.parent, **kwargs)
