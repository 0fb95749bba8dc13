"""The drawing of the vehicle shared by the Rerun recordings and the matplotlib preview (numpy only, no viewer).

Frames (docs/vehicle.md §1): the airframe is drawn in the FRD body frame, the world in NED; quaternions are the
project's scalar-first ``[w, x, y, z]`` (body → NED) except where :func:`rerun_quaternion` reorders them for Rerun.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.geometry import rotor_geometry
from ..model.vehicle import VehicleConfig

__all__ = [
    "THRUST_SCALE", "FORCE_SCALE", "WIND_SCALE", "TRAIL_SECONDS", "DEFAULT_RATE_HZ",
    "BodyModel", "body_model", "quat_nb_from_euler", "rerun_quaternion", "rotor_thrust_vectors",
    "default_stride", "sim_time_ns", "trail",
]

#: Length of a rotor thrust arrow per newton of thrust (m/N); hover thrust 1.16 N draws a 0.23 m arrow.
THRUST_SCALE = 0.2
#: Length of the external-force arrow per newton (m/N).
FORCE_SCALE = 0.5
#: Length of the wind arrow per m/s of wind (m per m/s).
WIND_SCALE = 0.2
#: Length of the recent-path trail drawn behind the vehicle (s); at most 100 points per sample.
TRAIL_SECONDS = 2.0
#: Default rate of a recording (Hz); :func:`default_stride` picks the log stride that comes closest.
DEFAULT_RATE_HZ = 50.0


@dataclass(frozen=True)
class BodyModel:
    """What is drawn of the airframe, in the FRD body frame.

    Attributes
    ----------
    rotor_pos_b : (6, 3) rotor hub positions ``p_i`` (m)
    thrust_dir_b : (6, 3) unit thrust directions ``u_i``
    spin : (6,) ``c_i`` (+1 counter-clockwise seen from above)
    arm_strips : (6, 2, 3) one segment per arm, centre → hub (m)
    disc_radius : rotor disc radius (m), 0.4 arm length (discs of neighbouring arms do not overlap)
    disc_quat_xyzw : (6, 4) Rerun quaternions turning a cylinder's +z axis onto ``−u_i`` (scalar last)
    hub_half_size : (3,) half extents of the central box (m)
    """

    rotor_pos_b: np.ndarray
    thrust_dir_b: np.ndarray
    spin: np.ndarray
    arm_strips: np.ndarray
    disc_radius: float
    disc_quat_xyzw: np.ndarray
    hub_half_size: np.ndarray


def _quat_from_z(v: np.ndarray) -> np.ndarray:
    """Scalar-first unit quaternions (n, 4) of the shortest rotations taking ``e_z`` onto the unit vectors ``v``."""
    v = np.asarray(v, dtype=float)
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, v)
    w = 1.0 + v @ z
    q = np.concatenate([w[:, None], axis], axis=1)
    anti = w < 1e-9                      # v = −e_z: any half turn about a horizontal axis
    q[anti] = [0.0, 1.0, 0.0, 0.0]
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def body_model(vehicle: VehicleConfig) -> BodyModel:
    """The airframe drawing of ``vehicle`` (rotor geometry of docs/vehicle.md §2, body frame FRD).

    Parameters
    ----------
    vehicle : vehicle configuration (arm length, cant, spins)

    Returns
    -------
    BodyModel
    """
    rg = rotor_geometry(vehicle)
    pos = np.asarray(rg.position, dtype=float)
    u = np.asarray(rg.direction, dtype=float)
    arms = np.stack([np.zeros_like(pos), pos], axis=1)
    length = float(vehicle.geometry.arm_length)
    return BodyModel(
        rotor_pos_b=pos, thrust_dir_b=u, spin=np.asarray(rg.spin, dtype=float), arm_strips=arms,
        disc_radius=0.4 * length, disc_quat_xyzw=rerun_quaternion(_quat_from_z(-u)),
        hub_half_size=np.array([0.25, 0.25, 0.08]) * length)


def quat_nb_from_euler(euler: np.ndarray) -> np.ndarray:
    """Quaternions ``q_nb = [w, x, y, z]`` (body FRD → NED) of ZYX Euler angles, ``R = Rz(ψ) Ry(θ) Rx(φ)`` (Eq. 1).

    Vectorised twin of :func:`fahex_sitl.model.rotation.euler_to_quat`.

    Parameters
    ----------
    euler : (n, 3) or (3,) roll φ, pitch θ, yaw ψ (rad)

    Returns
    -------
    (n, 4) or (4,) unit quaternions, scalar first
    """
    e = np.asarray(euler, dtype=float)
    h = 0.5 * e
    cr, sr = np.cos(h[..., 0]), np.sin(h[..., 0])
    cp, sp = np.cos(h[..., 1]), np.sin(h[..., 1])
    cy, sy = np.cos(h[..., 2]), np.sin(h[..., 2])
    return np.stack([cr * cp * cy + sr * sp * sy,
                     sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy,
                     cr * cp * sy - sr * sp * cy], axis=-1)


def rerun_quaternion(q_wxyz: np.ndarray) -> np.ndarray:
    """Reorder scalar-first quaternions ``[w, x, y, z]`` (this project) into Rerun's scalar-last ``[x, y, z, w]``.

    Parameters
    ----------
    q_wxyz : (..., 4) quaternions, scalar first

    Returns
    -------
    (..., 4) the same quaternions, scalar last
    """
    q = np.asarray(q_wxyz, dtype=float)
    return np.concatenate([q[..., 1:4], q[..., 0:1]], axis=-1)


def rotor_thrust_vectors(rotor_speed: np.ndarray, k_t: float, thrust_dir_b: np.ndarray,
                         scale: float = THRUST_SCALE) -> np.ndarray:
    """Thrust arrows ``scale · k_t ω_i² u_i`` in the body frame.

    Parameters
    ----------
    rotor_speed : (n, 6) or (6,) rotor speeds ω_i (rad/s)
    k_t : thrust coefficient (N s²)
    thrust_dir_b : (6, 3) unit thrust directions ``u_i`` (FRD)
    scale : arrow length per newton (m/N)

    Returns
    -------
    (n, 6, 3) or (6, 3) arrow vectors (m, body FRD)
    """
    w = np.asarray(rotor_speed, dtype=float)
    return (scale * k_t * w * w)[..., None] * np.asarray(thrust_dir_b, dtype=float)


def default_stride(dt: float, rate_hz: float = DEFAULT_RATE_HZ) -> int:
    """Stride through a log sampled every ``dt`` seconds that gives about ``rate_hz`` (10 for a 500 Hz log)."""
    return max(1, int(round(1.0 / (rate_hz * dt))))


def sim_time_ns(t_s: np.ndarray) -> np.ndarray:
    """Simulated times (s) as ``timedelta64[ns]``, rounded to the nanosecond.

    The engine's clock is a sum of physics steps, so ``t`` is 1.0219999999998 where 1.022 is meant; Rerun would
    truncate that to 1.021999999 s. Rounding keeps the timeline on the control ticks.
    """
    return np.round(np.asarray(t_s, dtype=float) * 1e9).astype(np.int64).astype("timedelta64[ns]")


def trail(points: np.ndarray, n: int, max_points: int = 100) -> np.ndarray:
    """Per row ``i``, a strip through the ``n`` points ending at ``points[i]``, thinned to ``max_points``.

    Returns an (rows, m, 3) array, ``m = min(n, max_points)``; rows near the start repeat ``points[0]`` (a zero-length
    first segment), which keeps the strips one fixed-size array (fast to send) and costs nothing to draw.
    """
    m = max(2, min(int(n), int(max_points)))
    offsets = np.round(np.linspace(-(n - 1), 0, m)).astype(np.int64)
    idx = np.clip(np.arange(points.shape[0])[:, None] + offsets[None, :], 0, None)
    return points[idx]
