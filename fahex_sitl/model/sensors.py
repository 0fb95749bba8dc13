"""Sensor model: the state estimate the controllers see (position, velocity, attitude, body rates) with seeded noise.

The paper assumes all states are measured by a fusion system (Sect. 2.2); we model its output as truth plus white
Gaussian noise of configurable standard deviation. Noise samples come from a ``numpy.random.Generator`` passed in,
drawn in blocks so the compiled path only adds them (reproducible by seed, no global random state).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from . import layout as L
from .layout import N_MEAS
from .rotation import quat_to_euler
from .vehicle import SensorConfig

__all__ = ["N_MEAS", "measure", "sigma_of", "SensorModel"]

_POS, _VEL, _Q, _OMEGA = L.POS.start, L.VEL.start, L.QUAT.start, L.OMEGA.start     # offsets into the state


def sigma_of(config: SensorConfig) -> np.ndarray:
    """The four standard deviations of ``config`` as :func:`measure` takes them, indexed by the noise groups
    ``layout.SG_POS``, ``SG_VEL``, ``SG_ATT``, ``SG_RATE``."""
    sigma = np.zeros(4)
    sigma[L.SG_POS], sigma[L.SG_VEL] = config.pos_noise, config.vel_noise
    sigma[L.SG_ATT], sigma[L.SG_RATE] = config.att_noise, config.rate_noise
    return sigma


@njit(cache=True)
def measure(y: np.ndarray, noise: np.ndarray, sigma: np.ndarray, out: np.ndarray) -> None:
    """Measurement ``out`` (12,) = truth + ``sigma ⊙ noise``.

    Parameters
    ----------
    y : (25,) state
    noise : (12,) standard normal samples
    sigma : (4,) standard deviations of position (m), velocity (m/s), attitude (rad), rates (rad/s)
    out : (12,) [x, y, z, vx, vy, vz, φ, θ, ψ, p, q, r]
    """
    roll, pitch, yaw = quat_to_euler(y[_Q], y[_Q + 1], y[_Q + 2], y[_Q + 3])
    for i in range(3):
        out[L.M_POS + i] = y[_POS + i] + sigma[L.SG_POS] * noise[L.M_POS + i]
        out[L.M_VEL + i] = y[_VEL + i] + sigma[L.SG_VEL] * noise[L.M_VEL + i]
        out[L.M_OMEGA + i] = y[_OMEGA + i] + sigma[L.SG_RATE] * noise[L.M_OMEGA + i]
    out[L.M_EULER] = roll + sigma[L.SG_ATT] * noise[L.M_EULER]
    out[L.M_EULER + 1] = pitch + sigma[L.SG_ATT] * noise[L.M_EULER + 1]
    out[L.M_EULER + 2] = yaw + sigma[L.SG_ATT] * noise[L.M_EULER + 2]


class SensorModel:
    """Noisy measurements from a seeded generator.

    Parameters
    ----------
    config : noise levels
    rng : the generator (its state is the sensor's memory)
    block : how many samples to draw at once
    """

    def __init__(self, config: SensorConfig, rng: np.random.Generator, block: int = 4096):
        self.sigma = sigma_of(config)
        self.rng = rng
        self.block = block
        self._buf = np.zeros((0, N_MEAS))
        self._i = 0
        self.out = np.zeros(N_MEAS)

    def noise_block(self, n: int) -> np.ndarray:
        """``n`` rows of standard normal samples (zeros when all sigmas are zero, drawing nothing)."""
        if not self.sigma.any():
            return np.zeros((n, N_MEAS))
        return self.rng.standard_normal((n, N_MEAS))

    def __call__(self, y: np.ndarray) -> np.ndarray:
        """One measurement of state ``y`` (the returned array is reused)."""
        if self._i >= len(self._buf):
            self._buf = self.noise_block(self.block)
            self._i = 0
        measure(y, self._buf[self._i], self.sigma, self.out)
        self._i += 1
        return self.out
