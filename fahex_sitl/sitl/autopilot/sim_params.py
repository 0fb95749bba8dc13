"""The simulated world's parameters: SIM_WIND_* into the wind model, SIM_ENGINE_FAIL / SIM_ENGINE_MUL into the rotor
health (failure injection; the rotor failsafe, :func:`.failsafe.rotor_failure`, decides what the vehicle does)."""

from __future__ import annotations

import numpy as np

from ...model.wind import WindConfig

__all__ = ["sync_world"]


def sync_world(loop, params) -> tuple[int, float] | None:
    """Push the SIM_* parameters into the loop; returns (SIM_ENGINE_FAIL mask, SIM_ENGINE_MUL) when the rotor health
    changed, else None."""
    p = params
    wind = WindConfig(speed=float(p["SIM_WIND_SPD"]), direction_deg=float(p["SIM_WIND_DIR"]),
                      turbulence=float(p["SIM_WIND_TURB"]), turbulence_time=float(p["SIM_WIND_TC"]))
    if wind != loop.wind:
        loop.set_wind(wind)
    mask, mul = int(p["SIM_ENGINE_FAIL"]), float(p["SIM_ENGINE_MUL"])
    health = np.array([mul if mask & (1 << i) else 1.0 for i in range(6)])
    if np.array_equal(health, loop.health):
        return None
    loop.set_rotor_health(health)
    return mask, mul
