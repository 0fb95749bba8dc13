"""One vehicle's whole stack, without sockets or pacing: :func:`build_stack`.

The closed loop (:class:`~fahex_sitl.sim.closed_loop.ClosedLoop`, physics 1 kHz and cascade 500 Hz, rates and limits
from the vehicle), the parameter store, the mission store, the :class:`~fahex_sitl.sitl.autopilot.Autopilot`, the
payload's winch, the :class:`~fahex_sitl.sitl.vehicle.mavlink_vehicle.MavlinkVehicle` with its mission server, and
(with a log directory) the PX4 ULog flight logger and the file services (log download, MAVFTP). ``fahex-sitl run`` (:mod:`.daemon`) serves this stack on its
UDP links at the pace of its clock; the in-process tests drive the very same objects on a fake clock.

Every mistake in the input (an unknown or refused ``--param``, a bad mission file) raises
:class:`~fahex_sitl.config.ConfigError` before the flight code is compiled, so that it is reported in a second and not
after the first start's compile.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterable

from ...config import ConfigError
from ..autopilot.geo import DEFAULT_HOME, GeoPoint, LocalFrame
from ..vehicle.clock import BootClock

if TYPE_CHECKING:   # for the annotations only: importing these compiles flight code
    from ...logging.flight_log import FlightLogger
    from ...mavlink.param_server import ParamStore
    from ...model.vehicle import VehicleConfig
    from ...sim.closed_loop import ClosedLoop
    from ...sim.options import EngineOptions
    from ..autopilot import Autopilot
    from ..vehicle.mavlink_vehicle import MavlinkVehicle
    from ..vehicle.winch import Winch

# numpy, numba and the engine are imported inside build_stack: this module is imported when the ``run``
# sub-command is registered, and some kernels compile when their module is imported (see compile_outlook).

__all__ = ["Stack", "build_stack", "compile_outlook"]


def compile_outlook(measured_s: float | None = None) -> tuple[bool, float]:
    """(the numba cache of these sources is still empty, seconds the compile took last time on this machine, else
    40); with ``measured_s``, remember it for next time. Ask before importing the engine: some of its kernels compile
    when their module is imported, and would fill the cache first."""
    if not os.environ.get("NUMBA_CACHE_DIR"):      # numba's default cache (fahex_sitl always sets one): unknown
        return False, measured_s or 40.0
    cache = Path(os.environ["NUMBA_CACHE_DIR"])
    note = cache.parent / "last_compile_seconds"
    if measured_s is not None:
        try:
            note.parent.mkdir(parents=True, exist_ok=True)
            note.write_text(f"{measured_s:.1f}\n")
        except OSError:
            pass
        return False, measured_s
    cold = not (cache.is_dir() and next(cache.rglob("*.nbi"), None) is not None)
    try:
        estimate = float(note.read_text())
    except (OSError, ValueError):
        estimate = 40.0
    return cold, estimate


@dataclass
class Stack:
    """The objects of one simulated vehicle, wired together (see :func:`build_stack`)."""

    vehicle: VehicleConfig
    options: EngineOptions              # rates, and the limits of the vehicle
    controller_source: str              # "shipped" or "directory"
    loop: ClosedLoop
    params: ParamStore
    frame: LocalFrame
    autopilot: Autopilot
    mav: MavlinkVehicle
    clock: BootClock
    winch: Winch | None = None          # with the payload (MAVLink component 169)
    flight_log: FlightLogger | None = None      # with a log directory


def build_stack(*, vehicle=None, controllers: Path | None = None, home: GeoPoint = DEFAULT_HOME, sysid: int = 1,
                speedup: float = 1.0, seed: int = 0, params: Iterable[tuple[str, float]] = (),
                mission: Path | None = None, payload: bool = False, n_links: int = 1,
                clock: BootClock | None = None, log_dir: Path | None = None,
                announce: Callable[[str], None] | None = None, before_compile: Callable[[], None] | None = None,
                warm_up: bool = False, log: Callable[[str], None] | None = None) -> Stack:
    """Build one vehicle: closed loop, parameters, autopilot, winch, MAVLink vehicle (and its mission), flight log.

    Parameters
    ----------
    vehicle : a VehicleConfig, or the path of a vehicle YAML (None: the shipped vehicle).
    controllers : directory of controller artifacts (None: the shipped ones).
    home : start position and heading (the local frame's origin).
    sysid : MAVLink system id.
    speedup : initial ``SIM_SPEEDUP``.
    seed : seed of sensor noise and turbulence.
    params : (name, value) set at start-up, in order (``--param``); ConfigError on an unknown or refused one.
    mission : a mission file (QGC WPL or ``.plan``) preloaded as if uploaded; ConfigError on a bad one.
    payload : fly the cable-suspended payload on its winch (MAVLink component 169).
    n_links : MAVLink links the vehicle keeps per-link state for (telemetry schedules, parameter streams).
    clock : the wall clock of every MAVLink timestamp and protocol timer (default: a new :class:`BootClock`).
    log_dir : where the flight logs go; with it, the flight logger and the file services (LOG_*, MAVFTP) are
        built; without it the vehicle has neither.
    announce : where the flight logger's lines go (the daemon's console).
    before_compile : called once every input has been checked, before the flight code is compiled (the daemon binds
        its sockets there, so that a port in use is reported before the compile too).
    warm_up : compile (or load from the numba cache) the closed loop on a throwaway copy, so that the first tick
        of the real one is not the compile; ``log`` gets the "compiling" lines on a cold cache.
    """
    cold, estimate = compile_outlook() if warm_up else (False, 0.0)   # before the engine is imported
    import numpy as np

    from ...control.artifact import load_cascade
    from ...model.params import initial_state
    from ...mission.store import MissionStore
    from ...model.vehicle import VehicleConfig, load_vehicle
    from ...sim.closed_loop import ClosedLoop
    from ...sim.options import EngineOptions
    from ..autopilot import Autopilot
    from ..vehicle.mavlink_vehicle import MavlinkVehicle

    vehicle = vehicle if isinstance(vehicle, VehicleConfig) else load_vehicle(vehicle)
    lim = vehicle.limits
    opts = EngineOptions(max_tilt_deg=lim.max_tilt_deg, max_speed_h=lim.max_speed_h,
                         max_speed_up=lim.max_speed_up, max_speed_down=lim.max_speed_down)
    source = "shipped" if controllers is None else "directory"
    cascade = load_cascade(controllers, vehicle_hash=vehicle.hash(), dt=1.0 / opts.control_hz)
    state = initial_state(euler=(0.0, 0.0, math.radians(home.yaw_deg)))
    store = _param_store(vehicle, opts, sysid, speedup, source, params)
    plan = None if mission is None else _read_mission(mission)
    if before_compile is not None:
        before_compile()
    if warm_up:
        _warm_up(lambda: ClosedLoop(vehicle, cascade, opts, np.random.default_rng(0), state=state), cold, estimate,
                 log)
    loop = ClosedLoop(vehicle, cascade, opts, np.random.default_rng(seed), state=state, payload=payload)
    frame = LocalFrame(GeoPoint(home.lat_deg, home.lon_deg, home.alt_m))
    autopilot = Autopilot(loop, store, frame, missions=MissionStore())   # the mission server writes the plans in
    clock = clock or BootClock()
    winch = None
    if payload:                 # the Sect. 5.1 payload and its winch (compid 169)
        from ..vehicle.winch import Winch

        winch = Winch(loop, clock)
    mav = MavlinkVehicle(autopilot, store, clock, sysid=sysid, n_links=n_links, winch=winch)
    flight_log = None
    if log_dir is not None:
        flight_log, mav.file_services = file_services(autopilot, store, log_dir, sysid, announce)
    if plan is not None:
        ok, reason = mav.preload(plan)
        if not ok:
            raise ConfigError(str(mission), "", reason)
    return Stack(vehicle, opts, source, loop, store, frame, autopilot, mav, clock, winch, flight_log)


def _param_store(vehicle, opts, sysid: int, speedup: float, source: str, overrides: Iterable[tuple[str, float]]):
    """Every parameter declared (defaults from the vehicle and the engine options), then ``overrides`` set."""
    from ..vehicle.params import build_param_store

    store = build_param_store(vehicle, sysid=sysid, speedup=speedup, control_hz=opts.control_hz,
                              physics_hz=opts.physics_hz, controller_source=source, max_accel=opts.max_accel,
                              max_tilt_deg=opts.max_tilt_deg, max_yaw_rate_deg=opts.max_yaw_rate_deg,
                              flat_limit=opts.flat_limit)
    for name, value in overrides:
        if name not in store:
            raise ConfigError("--param", name, "unknown parameter")
        res = store.set(name, value)
        if not res.ok:
            raise ConfigError("--param", name, res.reason)
    return store


def _read_mission(path: Path):
    """The mission in ``path``; a ConfigError that names the file (and the line) on a mistake."""
    from ...mission.files import MissionFileError, load_mission

    try:
        return load_mission(path)
    except MissionFileError as err:     # its message already names the file (and the line)
        raise ConfigError(err.source, err.where, err.detail) from None
    except OSError as err:
        raise ConfigError(str(path), "", f"cannot read the mission ({err.strerror or err})") from None


def _warm_up(make_loop: Callable[[], Any], cold: bool, estimate: float, log: Callable[[str], None] | None) -> None:
    """One tick of a throwaway closed loop: compiles the flight code on a cold numba cache (and says so in ``log``),
    loads it from the cache otherwise; the time a compile took is remembered for the next estimate."""
    from ...progress import phase

    if cold and log is not None:
        log(f"compiling the flight code, once: ~{estimate:.0f} s (numba; later starts load it from the cache)")
    t0 = time.perf_counter()
    with phase("compiling the flight code", estimate, enabled=cold and log is not None):
        make_loop().advance_ticks(1)
    if cold:
        compile_outlook(time.perf_counter() - t0)
        if log is not None:
            log(f"compiled in {time.perf_counter() - t0:.0f} s")


def file_services(autopilot, params, log_dir: Path, sysid: int, announce: Callable[[str], None] | None = None):
    """(the flight logger, the file services: log download and MAVFTP with the parameter file and the mission)."""
    from ...logging.flight_log import FlightLogger
    from ...mission.files import PlannedHome, format_plan
    from ..vehicle.file_services import FileServices, params_file
    from ..vehicle.producers import FLIGHT_SW_VERSION

    logger = FlightLogger(autopilot, params, log_dir, sw_version=FLIGHT_SW_VERSION, sysid=sysid, announce=announce)

    def plan() -> bytes:
        h = autopilot.home
        return format_plan(autopilot.missions.mission, PlannedHome(h.lat_deg, h.lon_deg, h.alt_m)).encode()

    files = {"parameters.params": lambda: params_file(params, sysid), "mission.plan": plan}
    return logger, FileServices(log_dir, sysid, files=files,
                                active_log=lambda: logger.path if logger.active else None, sync_log=logger.flush)
