"""Vehicle configuration: Table 1 of the paper, the rotor geometry of docs/vehicle.md §2, motors, limits and payload.

The default vehicle ships as ``fahex_sitl/data/vehicles/default.yaml``. :func:`load_vehicle` reads a YAML file into a
frozen :class:`VehicleConfig`, checking every key; :meth:`VehicleConfig.hash` is the fingerprint that controller
artifacts carry so the runtime can refuse controllers designed for another vehicle.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config import ConfigError, from_mapping, load_yaml, spec, to_mapping
from .geometry import effectiveness_matrix

__all__ = [
    "RotorConfig", "GeometryConfig", "AeroConfig", "PayloadConfig", "SensorConfig", "LimitsConfig",
    "VehicleConfig", "load_vehicle", "default_vehicle", "DEFAULT_VEHICLE_PATH",
]


@dataclass(frozen=True)
class RotorConfig:
    """Six identical rotors with first-order motors (speed state), thrust ``k_t ω²`` and drag torque ``k_q ω²``."""

    k_t: float = spec(3.4e-5, unit="N s^2", min=0.0, min_exclusive=True, doc="thrust coefficient (Table 1)")
    k_q: float = spec(3.4e-6, unit="N m s^2", min=0.0, doc="drag-torque coefficient (Table 1)")
    omega_min: float = spec(0.0, unit="rad/s", min=0.0, doc="lowest rotor speed")
    omega_max: float = spec(600.0, unit="rad/s", min=0.0, min_exclusive=True, doc="highest rotor speed (Table 1)")
    time_constant: tuple[float, ...] = spec(
        (0.02,) * 6, unit="s", min=0.0, min_exclusive=True, max=1.0, length=6,
        doc="first-order motor time constant, one per rotor (a scalar is broadcast)")

    def validate(self) -> None:
        if self.omega_max <= self.omega_min:
            raise ValueError(f"omega_max: must exceed omega_min ({self.omega_min}), got {self.omega_max}")


@dataclass(frozen=True)
class GeometryConfig:
    """Arm layout and rotor cant (docs/vehicle.md §2): arm i at azimuth ``offset + (i-1)·60°``, canted ``s_i β``."""

    arm_length: float = spec(0.15, unit="m", min=0.0, min_exclusive=True, max=10.0, doc="l of Table 1")
    tilt_deg: float = spec(20.0, unit="deg", min=0.0, max=89.0, doc="cant β of each rotor about its own arm")
    azimuth_offset_deg: float = spec(0.0, unit="deg", min=-180.0, max=180.0, doc="azimuth of arm 1 from +x_B")
    tilt_signs: tuple[int, ...] = spec((1, -1, 1, -1, 1, -1), length=6, choices=(-1, 1), doc="s_i")
    spin: tuple[int, ...] = spec((1, -1, 1, -1, 1, -1), length=6, choices=(-1, 1),
                                 doc="c_i, +1 counter-clockwise seen from above")


@dataclass(frozen=True)
class AeroConfig:
    """Translational air drag on the airframe, relative to the wind: ``F = -(c1 + c2 |v_rel|) v_rel``."""

    drag_linear: float = spec(0.0, unit="N s/m", min=0.0, doc="linear drag coefficient c1")
    drag_quadratic: float = spec(0.02, unit="N s^2/m^2", min=0.0, doc="quadratic drag coefficient c2")


@dataclass(frozen=True)
class PayloadConfig:
    """Cable-suspended point mass on a massless taut cable at the centre of gravity (docs/vehicle.md §3)."""

    mass: float = spec(0.05, unit="kg", min=0.0, min_exclusive=True, doc="m_c (Sect. 5.1)")
    length_min: float = spec(0.1, unit="m", min=0.0, min_exclusive=True, doc="shortest cable")
    length_max: float = spec(3.0, unit="m", min=0.0, min_exclusive=True, doc="longest cable")

    def validate(self) -> None:
        if self.length_max < self.length_min:
            raise ValueError(f"length_max: must be >= length_min ({self.length_min}), got {self.length_max}")


@dataclass(frozen=True)
class SensorConfig:
    """White measurement noise (one standard deviation) of the state estimate fed to the controllers."""

    pos_noise: float = spec(0.0, unit="m", min=0.0)
    vel_noise: float = spec(0.0, unit="m/s", min=0.0)
    att_noise: float = spec(0.0, unit="rad", min=0.0)
    rate_noise: float = spec(0.0, unit="rad/s", min=0.0)


@dataclass(frozen=True)
class LimitsConfig:
    """Operating limits used by the guidance and the mission layer."""

    max_tilt_deg: float = spec(30.0, unit="deg", min=0.0, min_exclusive=True, max=80.0)
    max_speed_h: float = spec(5.0, unit="m/s", min=0.0, min_exclusive=True)
    max_speed_up: float = spec(2.0, unit="m/s", min=0.0, min_exclusive=True)
    max_speed_down: float = spec(1.0, unit="m/s", min=0.0, min_exclusive=True)


@dataclass(frozen=True)
class VehicleConfig:
    """A fully actuated hexacopter. Defaults are Table 1 of the paper and docs/vehicle.md §2."""

    name: str = spec("fahex-default")
    mass: float = spec(0.6656, unit="kg", min=0.0, min_exclusive=True, doc="m (Table 1)")
    gravity: float = spec(9.81, unit="m/s^2", min=0.0, min_exclusive=True, doc="g (Table 1)")
    inertia: tuple[float, ...] = spec((0.0411, 0.0478, 0.0599), unit="kg m^2", min=0.0, min_exclusive=True,
                                      length=3, doc="diag(I_xx, I_yy, I_zz) (Table 1)")
    rotors: RotorConfig = dataclasses.field(default_factory=RotorConfig)
    geometry: GeometryConfig = dataclasses.field(default_factory=GeometryConfig)
    aero: AeroConfig = dataclasses.field(default_factory=AeroConfig)
    payload: PayloadConfig = dataclasses.field(default_factory=PayloadConfig)
    sensors: SensorConfig = dataclasses.field(default_factory=SensorConfig)
    limits: LimitsConfig = dataclasses.field(default_factory=LimitsConfig)

    def validate(self) -> None:
        ixx, iyy, izz = self.inertia
        # Principal moments of a rigid body obey the triangle inequality.
        if ixx + iyy < izz or iyy + izz < ixx or izz + ixx < iyy:
            raise ValueError(f"inertia: principal moments {self.inertia} violate the triangle inequality")
        m = effectiveness_matrix(self)
        cond = np.linalg.cond(m)
        if not np.isfinite(cond) or cond > 1e6:
            raise ValueError(
                f"geometry: effectiveness matrix is singular (cond = {cond:.3g}) for tilt_deg="
                f"{self.geometry.tilt_deg}, tilt_signs={list(self.geometry.tilt_signs)}, spin={list(self.geometry.spin)}")

    # ---- derived quantities -------------------------------------------------------------------------------------
    @property
    def inertia_matrix(self) -> np.ndarray:
        """``I_B`` (3×3, kg m²)."""
        return np.diag(self.inertia)

    @property
    def f_min(self) -> float:
        """Smallest rotor thrust (N)."""
        return self.rotors.k_t * self.rotors.omega_min ** 2

    @property
    def f_max(self) -> float:
        """Largest rotor thrust (N)."""
        return self.rotors.k_t * self.rotors.omega_max ** 2

    @property
    def weight(self) -> float:
        """``m g`` (N)."""
        return self.mass * self.gravity

    def replace(self, **changes) -> "VehicleConfig":
        """A copy with top-level fields replaced (nested configs may be passed as dataclasses)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """Plain mapping, as it would be written in YAML."""
        return to_mapping(self)

    def hash(self) -> str:
        """SHA-256 (hex, first 16 chars) of the physical parameters, independent of key order and of ``name``."""
        d = self.to_dict()
        d.pop("name", None)
        d.pop("sensors", None)  # noise levels do not change a controller design
        d.pop("limits", None)
        blob = json.dumps(d, sort_keys=True, separators=(",", ":"), default=float)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]


DEFAULT_VEHICLE_PATH = Path(__file__).resolve().parent.parent / "data" / "vehicles" / "default.yaml"


def load_vehicle(path: str | Path | None = None) -> VehicleConfig:
    """Load a vehicle YAML (default: the shipped one). Raises :class:`~fahex_sitl.config.ConfigError`."""
    return load_yaml(VehicleConfig, DEFAULT_VEHICLE_PATH if path is None else path)


def default_vehicle() -> VehicleConfig:
    """The shipped default vehicle (Table 1, β = 20°)."""
    return load_vehicle(None)


def vehicle_from_dict(data: dict, source: str = "<dict>") -> VehicleConfig:
    """Build a vehicle from a mapping (as in YAML)."""
    return from_mapping(VehicleConfig, data, source)


_ = ConfigError  # re-exported for callers that catch it from here
