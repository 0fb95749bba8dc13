"""Open-loop validation of the linearised model against the nonlinear one (paper Sect. 4.1, Figs. 5–6).

A constant body wrench is applied from hover to both models: the nonlinear quaternion model (RK4, wrench input) and
the linear model ``δẋ = A δx + B (u − u_e)`` of Eq. (8), integrated exactly (zero-order hold, matrix exponential).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import layout as L
from .dynamics import new_workspace, rk4_step
from .linearize import linearize
from .params import pack_params
from .rotation import quat_to_euler
from .vehicle import VehicleConfig

__all__ = ["PAPER_STEP_WRENCH", "OpenLoopResult", "open_loop_step", "unwrap_like"]

#: Sect. 4.1 step input [F_x, F_y, F_z, τ_φ, τ_θ, τ_ψ] (N, N m): a total body wrench (docs/vehicle.md §2)
PAPER_STEP_WRENCH = np.array([2.0, -2.0, -11.523, 0.01, -0.01, 0.005])


@dataclass(frozen=True)
class OpenLoopResult:
    """Time histories (k×12, paper state order ``[ξ, v, μ, Ω]``) of both models for the same input."""

    t: np.ndarray
    nonlinear: np.ndarray
    linear: np.ndarray
    wrench: np.ndarray

    def deviation(self, t_max: float) -> np.ndarray:
        """Largest |nonlinear − linear| per state over ``t ≤ t_max`` (12,)."""
        k = self.t <= t_max + 1e-12
        return np.max(np.abs(self.nonlinear[k] - self.linear[k]), axis=0)

    def relative_deviation(self, t_max: float) -> np.ndarray:
        """Deviation at ``t ≤ t_max`` relative to the linear response's peak magnitude over the same span (12,)."""
        k = self.t <= t_max + 1e-12
        scale = np.max(np.abs(self.linear[k]), axis=0)
        return self.deviation(t_max) / np.where(scale > 0, scale, np.inf)


def unwrap_like(angle: np.ndarray) -> np.ndarray:
    """Unwrap an angle history (rad) so that it is continuous."""
    return np.unwrap(angle)


def open_loop_step(vehicle: VehicleConfig, wrench: np.ndarray = PAPER_STEP_WRENCH, duration: float = 3.0,
                   dt: float = 1e-3) -> OpenLoopResult:
    """Apply a constant body ``wrench`` from hover for ``duration`` seconds to the nonlinear and linear models."""
    wrench = np.asarray(wrench, dtype=float)
    p = pack_params(vehicle, ground=False)
    n = int(round(duration / dt))
    t = np.arange(n + 1) * dt
    y = np.zeros(L.N_STATE)
    y[L.QUAT] = (1.0, 0.0, 0.0, 0.0)
    y[L.CABLE_Q] = (0.0, 0.0, 1.0)
    work, diag = new_workspace()
    d = np.zeros(L.N_DIST)
    nl = np.zeros((n + 1, 12))
    for k in range(n + 1):
        nl[k, 0:6] = y[0:6]
        nl[k, 6:9] = quat_to_euler(y[6], y[7], y[8], y[9])
        nl[k, 9:12] = y[L.OMEGA]
        if k < n:
            rk4_step(k * dt, y, wrench, d, p, L.MODE_WRENCH, dt, work, diag)
    nl[:, 6:9] = np.unwrap(nl[:, 6:9], axis=0)

    from scipy.linalg import expm  # design-time

    a, b = linearize(vehicle)
    du = wrench - np.array([0.0, 0.0, -vehicle.weight, 0.0, 0.0, 0.0])
    big = np.zeros((18, 18))
    big[:12, :12] = a * dt
    big[:12, 12:] = b * dt
    e = expm(big)
    ad, bd = e[:12, :12], e[:12, 12:]
    lin = np.zeros((n + 1, 12))
    x = np.zeros(12)
    for k in range(n):
        x = ad @ x + bd @ du
        lin[k + 1] = x
    return OpenLoopResult(t, nl, lin, wrench)
