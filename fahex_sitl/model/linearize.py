"""Hover trim and linearisation of the nonlinear model (paper Sect. 2.2, Eqs. 6–8 and 13–15).

The paper's state is ``x = [ξ, v, μ, Ω]`` (position NED, velocity NED, ZYX Euler angles, body rates) and its input
``u = [Σ F_Bi, Σ τ_Bi]`` (body wrench). Our integrator carries a quaternion; :func:`euler_state_derivative` maps an
Euler state to our state vector, evaluates the one model (:func:`fahex_sitl.model.dynamics.derivatives`) and
maps the quaternion rate back to Euler rates with the exact chain rule, so the Jacobians are those of the same model
that flies. Design-time code: the runtime never imports this module.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import layout as L
from .dynamics import derivatives
from .geometry import effectiveness_matrix
from .params import pack_params
from .rotation import euler_to_quat
from .vehicle import VehicleConfig

__all__ = ["Trim", "trim_hover", "euler_state_derivative", "linearize", "analytic_hover_model", "STATE_NAMES",
           "INPUT_NAMES"]

STATE_NAMES = ("x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "p", "q", "r")
INPUT_NAMES = ("Fx", "Fy", "Fz", "tau_phi", "tau_theta", "tau_psi")


@dataclass(frozen=True)
class Trim:
    """A hover equilibrium: rotor speeds (rad/s), the body wrench they make, and the largest remaining derivative."""

    rotor_speeds: np.ndarray
    wrench: np.ndarray
    residual: float
    iterations: int


def _quat_rate_to_euler_rate(q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """Exact time derivative of the ZYX Euler angles of ``q`` moving at ``qd`` (chain rule of quat_to_euler)."""
    w, x, y, z = q
    wd, xd, yd, zd = qd
    a, b = 2 * (w * x + y * z), 1 - 2 * (x * x + y * y)
    ad, bd = 2 * (wd * x + w * xd + yd * z + y * zd), -4 * (x * xd + y * yd)
    roll_d = (b * ad - a * bd) / (a * a + b * b)
    s = 2 * (w * y - z * x)
    sd = 2 * (wd * y + w * yd - zd * x - z * xd)
    pitch_d = sd / np.sqrt(1 - s * s)
    a, b = 2 * (w * z + x * y), 1 - 2 * (y * y + z * z)
    ad, bd = 2 * (wd * z + w * zd + xd * y + x * yd), -4 * (y * yd + z * zd)
    yaw_d = (b * ad - a * bd) / (a * a + b * b)
    return np.array([roll_d, pitch_d, yaw_d])


def euler_state_derivative(x: np.ndarray, u: np.ndarray, p: np.ndarray) -> np.ndarray:
    """``ẋ = f(x, u)`` of Eq. (6) in the paper's coordinates, from the quaternion model.

    Parameters
    ----------
    x : (12,) [ξ (m), v (m/s), μ = (φ, θ, ψ) (rad), Ω (rad/s)]
    u : (6,) body wrench [F (N); τ (N m)] (FRD)
    p : parameter vector of :func:`~fahex_sitl.model.params.pack_params` (ground contact off)
    """
    y = np.zeros(L.N_STATE)
    y[L.POS] = x[0:3]
    y[L.VEL] = x[3:6]
    y[L.QUAT] = euler_to_quat(*x[6:9])
    y[L.OMEGA] = x[9:12]
    y[L.CABLE_Q] = (0.0, 0.0, 1.0)
    dy = np.zeros(L.N_STATE)
    derivatives(0.0, y, np.ascontiguousarray(u, dtype=float), np.zeros(L.N_DIST), p, L.MODE_WRENCH, dy)
    out = np.empty(12)
    out[0:3] = dy[L.POS]
    out[3:6] = dy[L.VEL]
    out[6:9] = _quat_rate_to_euler_rate(y[L.QUAT], dy[L.QUAT])
    out[9:12] = dy[L.OMEGA]
    return out


def trim_hover(vehicle: VehicleConfig, tol: float = 1e-13, max_iter: int = 50) -> Trim:
    """Rotor speeds for hover found numerically: Newton's method on ``[v̇, Ω̇](ω) = 0`` of the full rotor model.

    The Jacobian is taken by central differences of the same model; starting from equal rotor speeds
    ``√(m g / (6 k_t))`` it converges in a few iterations (the map is quadratic in ω).
    """
    p = pack_params(vehicle, ground=False)
    y = np.zeros(L.N_STATE)
    y[L.QUAT] = (1.0, 0.0, 0.0, 0.0)
    y[L.CABLE_Q] = (0.0, 0.0, 1.0)
    d = np.zeros(L.N_DIST)
    dy = np.zeros(L.N_STATE)

    def residual(w: np.ndarray) -> np.ndarray:
        y[L.ROTOR] = w
        derivatives(0.0, y, w, d, p, L.MODE_ROTORS, dy)
        return np.r_[dy[L.VEL], dy[L.OMEGA]]

    w = np.full(6, np.sqrt(vehicle.weight / (6 * vehicle.rotors.k_t)))
    r = residual(w)
    it = 0
    while np.max(np.abs(r)) > tol and it < max_iter:
        jac = np.empty((6, 6))
        for j in range(6):
            h = 1e-4 * max(1.0, abs(w[j]))
            e = np.zeros(6)
            e[j] = h
            jac[:, j] = (residual(w + e) - residual(w - e)) / (2 * h)
        w = w - np.linalg.solve(jac, r)
        r = residual(w)
        it += 1
    y[L.ROTOR] = w
    f = vehicle.rotors.k_t * w ** 2
    return Trim(w.copy(), effectiveness_matrix(vehicle) @ f, float(np.max(np.abs(r))), it)


def linearize(vehicle: VehicleConfig, x_e: np.ndarray | None = None, u_e: np.ndarray | None = None,
              step: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Numeric Jacobians ``A = ∂f/∂x``, ``B = ∂f/∂u`` (Eq. 7–8) by central differences of the same model.

    Defaults: hover, ``x_e = 0``, ``u_e = [0, 0, −m g, 0, 0, 0]`` (docs/vehicle.md §1 sign convention).
    """
    p = pack_params(vehicle, ground=False)
    x_e = np.zeros(12) if x_e is None else np.asarray(x_e, dtype=float)
    u_e = np.array([0.0, 0.0, -vehicle.weight, 0.0, 0.0, 0.0]) if u_e is None else np.asarray(u_e, dtype=float)
    a = np.empty((12, 12))
    b = np.empty((12, 6))
    for j in range(12):
        e = np.zeros(12)
        e[j] = step
        a[:, j] = (euler_state_derivative(x_e + e, u_e, p) - euler_state_derivative(x_e - e, u_e, p)) / (2 * step)
    for j in range(6):
        e = np.zeros(6)
        e[j] = step
        b[:, j] = (euler_state_derivative(x_e, u_e + e, p) - euler_state_derivative(x_e, u_e - e, p)) / (2 * step)
    return a, b


def analytic_hover_model(vehicle: VehicleConfig) -> tuple[np.ndarray, np.ndarray]:
    """A, B of the paper's Eqs. (13)–(15) assembled in the 12-state order ``[ξ, v, μ, Ω]``.

    Eq. (13): ż = v_z, v̇_z = F_z/m; Eq. (14): ẋ = v_x, ẏ = v_y, v̇_x = F_x/m − g θ, v̇_y = F_y/m + g φ;
    Eq. (15): μ̇ = Ω, Ω̇ = I⁻¹ τ.
    """
    m, g = vehicle.mass, vehicle.gravity
    a = np.zeros((12, 12))
    b = np.zeros((12, 6))
    a[0:3, 3:6] = np.eye(3)
    a[3, 7] = -g
    a[4, 6] = g
    a[6:9, 9:12] = np.eye(3)
    b[3:6, 0:3] = np.eye(3) / m
    b[9:12, 3:6] = np.diag(1.0 / np.asarray(vehicle.inertia))
    return a, b
