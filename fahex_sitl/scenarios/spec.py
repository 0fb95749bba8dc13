"""Scenario files (YAML): what to fly, what to throw at it, and what counts as a pass.

Example (``missions/paper_5_2_waypoints.yaml`` is a full one)::

    name: demo
    duration: 30.0
    seed: 1
    initial: {pos: [0, 0, -5]}
    waypoints:
      - {pos: [5, 0, -5], hold: 2.0}
    disturbances:
      - {kind: force, axis: y, value: 0.5, t_start: 10.0, duration: 2.0}
    pass: {max_pos_error: 0.5}

Units: SI; angles in degrees where the key says ``_deg``; positions NED (z negative is up). ``noise:
{pos, vel, att, rate}`` overrides the vehicle's sensor noise (its ``sensors`` section, a
:class:`~fahex_sitl.model.vehicle.SensorConfig`: one standard deviation each, m, m/s, rad, rad/s).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ..config import spec
from ..model.vehicle import SensorConfig
from ..sim.options import EngineOptions as _E

__all__ = ["Scenario", "load_scenario", "AXES"]

AXES = ("x", "y", "z")


@dataclass(frozen=True)
class Rates:
    physics_hz: float = spec(_E.physics_hz, unit="Hz", min=10.0, max=100000.0)
    control_hz: float = spec(_E.control_hz, unit="Hz", min=10.0, max=100000.0)

    def validate(self) -> None:
        try:
            _E(physics_hz=self.physics_hz, control_hz=self.control_hz).steps_per_tick
        except ValueError:
            raise ValueError(f"control_hz: must divide physics_hz ({self.physics_hz}), got {self.control_hz}") from None


@dataclass(frozen=True)
class CascadeSettings:
    """The closed loop's cascade settings; the defaults are :class:`~fahex_sitl.sim.options.EngineOptions`'."""

    lateral_mode: str = spec(_E.lateral_mode, choices=("force_first", "paper"))
    flat_limit: float = spec(_E.flat_limit, unit="N", min=0.0)
    tilt_time_constant: float = spec(_E.tilt_time_constant, unit="s", min=0.0,
                                     doc="low-pass on the tilt of the force-first split")
    flat_share: float = spec(_E.flat_share, min=0.0, min_exclusive=True, max=1.0,
                             doc="share of flat_limit the force keeps when banking (the rest: transient headroom)")
    max_tilt_deg: float = spec(_E.max_tilt_deg, unit="deg", min=0.0, max=80.0)
    max_speed_h: float = spec(_E.max_speed_h, unit="m/s", min=0.0, min_exclusive=True)
    max_speed_up: float = spec(_E.max_speed_up, unit="m/s", min=0.0, min_exclusive=True)
    max_speed_down: float = spec(_E.max_speed_down, unit="m/s", min=0.0, min_exclusive=True)
    max_accel: float = spec(_E.max_accel, unit="m/s^2", min=0.0, min_exclusive=True)


@dataclass(frozen=True)
class Initial:
    pos: tuple[float, ...] = spec((0.0, 0.0, -5.0), unit="m", length=3)
    yaw_deg: float = spec(0.0, unit="deg", min=-360.0, max=360.0)
    hover: bool = spec(True, doc="start hovering with rotors at hover speed (else at rest, rotors stopped)")


@dataclass(frozen=True)
class Winch:
    length_start: float = spec(0.1, unit="m", min=0.0, min_exclusive=True)
    length_end: float = spec(0.1, unit="m", min=0.0, min_exclusive=True)
    t_start: float = spec(0.0, unit="s", min=0.0)
    duration: float = spec(0.0, unit="s", min=0.0)


@dataclass(frozen=True)
class Payload:
    attached: bool = spec(True)
    winch: Winch = field(default_factory=Winch)
    initial_angle_deg: float = spec(0.0, unit="deg", min=-80.0, max=80.0, doc="about the y axis (swing in x)")


#: The scenario file's short names of the sensor-noise keys (``noise: {pos: 0.02}`` is ``sensors.pos_noise``).
NOISE_KEYS = {"pos": "pos_noise", "vel": "vel_noise", "att": "att_noise", "rate": "rate_noise"}


@dataclass(frozen=True)
class GustSpec:
    t_start: float = spec(unit="s", min=0.0)
    duration: float = spec(unit="s", min=0.0, min_exclusive=True)
    amplitude: tuple[float, ...] = spec(unit="m/s", length=3)


@dataclass(frozen=True)
class WindSpec:
    speed: float = spec(0.0, unit="m/s", min=0.0)
    direction_deg: float = spec(0.0, unit="deg", min=-360.0, max=360.0, doc="the wind blows from")
    turbulence: float = spec(0.0, unit="m/s", min=0.0)
    turbulence_time: float = spec(2.0, unit="s", min=0.0, min_exclusive=True)
    gusts: tuple[GustSpec, ...] = spec(())


@dataclass(frozen=True)
class Setpoint:
    t: float = spec(unit="s", min=0.0)
    pos: tuple[float, ...] = spec(unit="m", length=3)
    yaw_deg: float = spec(0.0, unit="deg", min=-360.0, max=360.0)


@dataclass(frozen=True)
class Waypoint:
    pos: tuple[float, ...] = spec(unit="m", length=3)
    yaw_deg: float = spec(0.0, unit="deg", min=-360.0, max=360.0)
    hold: float = spec(0.0, unit="s", min=0.0)
    acceptance: float = spec(0.3, unit="m", min=0.0, min_exclusive=True)
    speed: float | None = spec(None, unit="m/s", min=0.0, min_exclusive=True)


@dataclass(frozen=True)
class AttitudeSetpoint:
    t: float = spec(unit="s", min=0.0)
    roll_deg: float | None = spec(None, unit="deg", min=-60.0, max=60.0, doc="null gives attitude back to guidance")
    pitch_deg: float = spec(0.0, unit="deg", min=-60.0, max=60.0)


@dataclass(frozen=True)
class Disturbance:
    kind: str = spec(choices=("force", "torque", "payload_kick"))
    t_start: float = spec(unit="s", min=0.0)
    axis: str = spec("x", choices=AXES)
    value: float = spec(0.0, unit="N, N m, or rad/s for a kick")
    duration: float | None = spec(None, unit="s", min=0.0, min_exclusive=True,
                                  doc="a pulse of this length; null: a step that stays")


@dataclass(frozen=True)
class Failure:
    """A failure at time ``t`` (as MAV_CMD_INJECT_FAILURE does it in the SITL): a rotor off or degraded, or a
    measurement group stuck or garbage, or restored with ``mode: ok``."""

    t: float = spec(unit="s", min=0.0)
    unit: str = spec(choices=("motor", "position", "velocity", "attitude", "rates"))
    mode: str = spec("off", choices=("off", "degraded", "ok", "stuck", "garbage"))
    instance: int = spec(1, min=1, max=6, doc="rotor number (motor failures)")


@dataclass(frozen=True)
class PassCriteria:
    end: tuple[str, ...] = spec(("completed",), choices=("completed", "landed", "timeout", "diverged", "crashed"))
    max_pos_error: float | None = spec(None, unit="m", min=0.0)
    rms_pos_error: float | None = spec(None, unit="m", min=0.0)
    max_tilt_deg: float | None = spec(None, unit="deg", min=0.0)
    min_tilt_deg: float | None = spec(None, unit="deg", min=0.0, doc="the vehicle must bank at least this much")
    max_recovery_time: float | None = spec(None, unit="s", min=0.0)
    max_saturated_time: float | None = spec(None, unit="s", min=0.0)


@dataclass(frozen=True)
class Scenario:
    name: str = spec()
    duration: float = spec(unit="s", min=0.0, min_exclusive=True, max=86400.0)
    description: str = spec("")
    seed: int = spec(0, min=0)
    vehicle: str | None = spec(None, doc="vehicle YAML path (relative to the scenario file); null: the shipped one")
    controllers: str | None = spec(None, doc="controller artifact directory; null: the shipped ones")
    rates: Rates = field(default_factory=Rates)
    cascade: CascadeSettings = field(default_factory=CascadeSettings)
    initial: Initial = field(default_factory=Initial)
    payload: Payload | None = spec(None)
    noise: SensorConfig | None = spec(None, doc="overrides the vehicle's sensor noise (keys: module docstring)")
    wind: WindSpec = field(default_factory=WindSpec)
    setpoints: tuple[Setpoint, ...] = spec(())
    waypoints: tuple[Waypoint, ...] = spec(())
    attitude: tuple[AttitudeSetpoint, ...] = spec(())
    disturbances: tuple[Disturbance, ...] = spec(())
    failures: tuple[Failure, ...] = spec(())
    recovery_band: float = spec(0.1, unit="m", min=0.0, min_exclusive=True,
                                doc="a disturbance is recovered from once the error stays within this band")
    metrics_after: float = spec(0.0, unit="s", min=0.0, doc="ignore the first seconds in the error metrics")
    pass_: PassCriteria = field(default_factory=PassCriteria)  # written 'pass' in YAML

    def validate(self) -> None:
        if self.setpoints and self.waypoints:
            raise ValueError("waypoints: give either setpoints or waypoints, not both")
        ts = [s.t for s in self.setpoints]
        if ts != sorted(ts):
            raise ValueError("setpoints: times must be increasing")
        for i, d in enumerate(self.disturbances):
            if d.t_start > self.duration:
                raise ValueError(f"disturbances[{i}].t_start: after the end of the run ({self.duration} s)")
        for i, f in enumerate(self.failures):
            motor = f.unit == "motor"
            if motor != (f.mode in ("off", "degraded")) and f.mode != "ok":
                raise ValueError(f"failures[{i}].mode: '{f.mode}' does not apply to unit '{f.unit}'")


def load_scenario(path: str | Path) -> Scenario:
    """Read a scenario YAML (``pass`` is the key for :class:`PassCriteria`)."""
    from ..config import ConfigError, from_mapping, parse_yaml, read_text

    source = str(path)
    data = parse_yaml(read_text(path), source)
    if not isinstance(data, dict):
        raise ConfigError(source, "", "expected a mapping")
    if "pass_" in data:
        raise ConfigError(source, "pass_", "unknown key (the pass criteria key is 'pass')")
    data = dict(data)
    if "pass" in data:
        data["pass_"] = data.pop("pass")
    if isinstance(data.get("noise"), dict):
        data["noise"] = {NOISE_KEYS.get(k, k) if isinstance(k, str) else k: v for k, v in data["noise"].items()}
    try:
        return from_mapping(Scenario, data, source)
    except ConfigError as exc:
        key = exc.key.replace("pass_", "pass", 1) if exc.key.startswith("pass_") else exc.key
        short = {v: k for k, v in NOISE_KEYS.items()}
        if key.startswith("noise."):
            key = "noise." + short.get(key[6:], key[6:])
        detail = exc.detail
        for long, brief in short.items():       # "known keys here: att_noise, ..." in the file's own words
            detail = detail.replace(long, brief) if key.startswith("noise") else detail
        raise ConfigError(source, key, detail) from None
