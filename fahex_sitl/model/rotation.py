"""Attitude conversions (scalar-first quaternions rotating body FRD to NED; ZYX Euler angles as in Eq. 1).

Compiled with numba so that the tick path and Python code share one implementation.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["quat_to_euler", "euler_to_quat", "quat_to_dcm", "euler_rates_matrix", "tilt_angle"]


@njit(cache=True)
def cos_tilt(qw: float, qx: float, qy: float, qz: float) -> float:
    """Cosine of the tilt, the angle between the body z axis and NED down: ``1 − 2 (qx² + qy²)`` (= cos φ cos θ);
    negative when the vehicle is upside down."""
    return 1.0 - 2.0 * (qx * qx + qy * qy)


@njit(cache=True)
def tilt_angle(qw: float, qx: float, qy: float, qz: float) -> float:
    """Tilt (rad): the angle between the body z axis and NED down (:func:`cos_tilt`)."""
    return math.acos(min(1.0, max(-1.0, cos_tilt(qw, qx, qy, qz))))


@njit(cache=True)
def quat_to_euler(qw: float, qx: float, qy: float, qz: float) -> tuple[float, float, float]:
    """ZYX Euler angles (roll φ, pitch θ, yaw ψ), rad, of a unit quaternion."""
    roll = math.atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
    s = 2.0 * (qw * qy - qz * qx)
    if s > 1.0:
        s = 1.0
    elif s < -1.0:
        s = -1.0
    pitch = math.asin(s)
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return roll, pitch, yaw


@njit(cache=True)
def euler_to_quat(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """Unit quaternion ``[w, x, y, z]`` of ZYX Euler angles (rad): ``R = Rz(ψ) Ry(θ) Rx(φ)`` (Eq. 1)."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy)


def quat_to_dcm(q: np.ndarray) -> np.ndarray:
    """Rotation matrix R (3×3) body → NED of ``q = [w, x, y, z]`` (equals Eq. 1 for the same attitude)."""
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def euler_rates_matrix(roll: float, pitch: float) -> np.ndarray:
    """``W(μ)⁻¹`` of Eq. (2): Euler rates = W⁻¹ Ω."""
    sr, cr = math.sin(roll), math.cos(roll)
    tp, cp = math.tan(pitch), math.cos(pitch)
    return np.array([[1.0, sr * tp, cr * tp], [0.0, cr, -sr], [0.0, sr / cp, cr / cp]])
