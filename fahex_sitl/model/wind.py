"""Wind: a constant mean, discrete (1 − cos) gusts and first-order Gauss–Markov turbulence, in NED.

As ArduPilot SITL's SIM_WIND_SPD / SIM_WIND_DIR (direction the wind blows *from*) / SIM_WIND_TURB. The wind acts on
the vehicle through the airframe drag of ``VehicleConfig.aero``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

__all__ = ["Gust", "WindConfig", "WindModel", "gust_sum", "turbulence_update"]


@dataclass(frozen=True)
class Gust:
    """A (1 − cos) gust: starts at ``t_start`` (s), lasts ``duration`` (s), peak ``amplitude`` NED (m/s)."""

    t_start: float
    duration: float
    amplitude: tuple[float, float, float]


@dataclass(frozen=True)
class WindConfig:
    """Mean wind ``speed`` (m/s) from ``direction_deg`` (0 = from north), turbulence σ (m/s) and correlation time."""

    speed: float = 0.0
    direction_deg: float = 0.0
    vertical: float = 0.0
    turbulence: float = 0.0
    turbulence_time: float = 2.0
    gusts: tuple[Gust, ...] = field(default_factory=tuple)

    def mean_ned(self) -> np.ndarray:
        """Mean wind velocity, NED (m/s): blowing *from* ``direction_deg``."""
        a = math.radians(self.direction_deg)
        return np.array([-self.speed * math.cos(a), -self.speed * math.sin(a), self.vertical])


@njit(cache=True)
def gust_sum(t: float, gusts: np.ndarray, out: np.ndarray) -> None:
    """Sum of (1 − cos) gusts at time ``t``; ``gusts`` is (k, 5): t_start, duration, ax, ay, az."""
    out[0] = out[1] = out[2] = 0.0
    for k in range(gusts.shape[0]):
        s = (t - gusts[k, 0]) / gusts[k, 1]
        if 0.0 <= s <= 1.0:
            w = 0.5 * (1.0 - math.cos(2.0 * math.pi * s))
            out[0] += w * gusts[k, 2]
            out[1] += w * gusts[k, 3]
            out[2] += w * gusts[k, 4]


@njit(cache=True)
def turbulence_update(state: np.ndarray, sigma: float, tc: float, dt: float, noise: np.ndarray) -> None:
    """Exact discretisation of ``ẋ = −x/tc + σ√(2/tc) ξ`` (stationary standard deviation σ)."""
    a = math.exp(-dt / tc)
    b = sigma * math.sqrt(1.0 - a * a)
    for i in range(3):
        state[i] = a * state[i] + b * noise[i]


class WindModel:
    """Wind velocity over time, reproducible from a seeded generator."""

    def __init__(self, config: WindConfig, rng: np.random.Generator):
        self.config = config
        self.rng = rng
        self.mean = config.mean_ned()
        self.gusts = np.array([[g.t_start, g.duration, *g.amplitude] for g in config.gusts]).reshape(-1, 5)
        self.turb = np.zeros(3)
        self._g = np.zeros(3)
        self.t = 0.0

    def reset(self) -> None:
        self.turb[:] = 0.0
        self.t = 0.0

    def step(self, t: float) -> np.ndarray:
        """Wind (NED, m/s) at time ``t``, advancing the turbulence from the last call."""
        c = self.config
        if c.turbulence > 0.0 and t > self.t:
            turbulence_update(self.turb, c.turbulence, c.turbulence_time, t - self.t, self.rng.standard_normal(3))
        self.t = t
        gust_sum(t, self.gusts, self._g)
        return self.mean + self.turb + self._g
