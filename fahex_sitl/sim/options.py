"""The closed loop's settings and the one home of their defaults.

Who owns which default:

- the vehicle's operating limits (tilt, speeds) are :class:`fahex_sitl.model.vehicle.LimitsConfig`'s;
- the cascade's own settings (acceleration and yaw-rate limits, the force-first split) are :class:`EngineOptions`';
- the allocation's weights are :mod:`fahex_sitl.allocation.defaults`'.

The scenario files (:class:`fahex_sitl.scenarios.spec.CascadeSettings`) and the SITL's parameter table
(:func:`fahex_sitl.sitl.vehicle.params.build_param_store`) read them from here. This module loads no compiled code.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..allocation.defaults import DEFAULT_GAMMA, DEFAULT_MAX_ITER, DEFAULT_PRIORITY
from ..model.vehicle import LimitsConfig

__all__ = ["EngineOptions", "VEHICLE_LIMITS"]

#: The default vehicle limits (the homes of ``max_tilt_deg`` and the speed limits).
VEHICLE_LIMITS = LimitsConfig()


@dataclass(frozen=True)
class EngineOptions:
    """Rates and cascade settings of a closed-loop run."""

    physics_hz: float = 1000.0
    control_hz: float = 500.0
    lateral_mode: str = "force_first"     # or "paper"
    flat_limit: float = 1.0               # N, lateral force before banking (hover set is 1.19 N in any direction)
    tilt_time_constant: float = 0.5       # s, low-pass on the tilt that carries the lateral excess
    flat_share: float = 0.7               # share of flat_limit kept by the force when banking
    max_tilt_deg: float = VEHICLE_LIMITS.max_tilt_deg
    max_speed_h: float = VEHICLE_LIMITS.max_speed_h
    max_speed_up: float = VEHICLE_LIMITS.max_speed_up
    max_speed_down: float = VEHICLE_LIMITS.max_speed_down
    max_accel: float = 1.0               # m/s^2: m a stays inside the lateral force, so manoeuvres fly level
    max_yaw_rate_deg: float = 60.0
    priority: tuple[float, ...] = DEFAULT_PRIORITY
    gamma: float = DEFAULT_GAMMA
    max_iter: int = DEFAULT_MAX_ITER

    @property
    def steps_per_tick(self) -> int:
        n = self.physics_hz / self.control_hz
        if abs(n - round(n)) > 1e-9 or round(n) < 1:
            raise ValueError(f"control rate {self.control_hz} Hz must divide the physics rate {self.physics_hz} Hz")
        return int(round(n))
