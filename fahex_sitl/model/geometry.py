"""Rotor geometry, the effectiveness matrix M of Eq. (16), and attainable wrench sets (paper Figs. 7–8).

Conventions (docs/vehicle.md §2): body frame FRD; arm i (i = 1..6) at azimuth ``α_i = offset + (i−1)·60°`` in the
body x–y plane; rotor position ``p_i = l [cos α_i, sin α_i, 0]``; each rotor canted about its own arm by ``γ_i = s_i β``,
so its thrust direction is ``u_i = −cos γ_i e_z + sin γ_i t_i`` with ``t_i = [−sin α_i, cos α_i, 0]``. Rotor i
produces the force ``F_i = f_i u_i`` and the torque ``τ_i = p_i × F_i − c_i (k_q/k_t) f_i u_i`` (c_i = +1 spins
counter-clockwise seen from above). Hence the wrench ``w = [F; τ] = M f`` with column i of M equal to
``[u_i; p_i × u_i − c_i (k_q/k_t) u_i]``.

The allocation keeps M apart from the solver (as PX4's ActuatorEffectiveness), so the same matrix serves the
model, the allocation and the attainable-set analysis.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

__all__ = [
    "Airframe", "RotorGeometry", "rotor_geometry", "effectiveness_matrix", "hover_thrusts", "hover_wrench",
    "axis_range", "lateral_force_polygon", "attainable_polytope",
]


class Airframe(Protocol):
    """What the geometry reads of a vehicle: a :class:`~fahex_sitl.model.vehicle.VehicleConfig` (its ``geometry``
    and ``rotors`` sections, its mass in kg and gravity in m/s², its rotor thrust bounds in N). The vehicle's own
    checks use this module, so it names the interface, not the class."""

    @property
    def geometry(self) -> Any: ...

    @property
    def rotors(self) -> Any: ...

    @property
    def mass(self) -> float: ...

    @property
    def gravity(self) -> float: ...

    @property
    def f_min(self) -> float: ...

    @property
    def f_max(self) -> float: ...


@dataclass(frozen=True)
class RotorGeometry:
    """Per-rotor geometry, body frame FRD.

    Attributes
    ----------
    position : (6, 3) rotor positions ``p_i`` (m)
    direction : (6, 3) unit thrust directions ``u_i``
    spin : (6,) ``c_i`` (+1 counter-clockwise seen from above)
    torque_ratio : ``k_q / k_t`` (m)
    """

    position: np.ndarray
    direction: np.ndarray
    spin: np.ndarray
    torque_ratio: float


def rotor_geometry(vehicle: Airframe) -> RotorGeometry:
    """Positions, thrust directions and spins of the six rotors (docs/vehicle.md §2)."""
    g = vehicle.geometry
    i = np.arange(6)
    alpha = np.deg2rad(g.azimuth_offset_deg) + i * np.pi / 3.0
    gamma = np.asarray(g.tilt_signs, dtype=float) * np.deg2rad(g.tilt_deg)
    pos = g.arm_length * np.stack([np.cos(alpha), np.sin(alpha), np.zeros(6)], axis=1)
    tangent = np.stack([-np.sin(alpha), np.cos(alpha), np.zeros(6)], axis=1)
    direction = -np.cos(gamma)[:, None] * np.array([0.0, 0.0, 1.0]) + np.sin(gamma)[:, None] * tangent
    return RotorGeometry(pos, direction, np.asarray(g.spin, dtype=float), vehicle.rotors.k_q / vehicle.rotors.k_t)


def effectiveness_matrix(vehicle: Airframe) -> np.ndarray:
    """M (6×6): body wrench ``[F_x, F_y, F_z, τ_x, τ_y, τ_z]`` (N, N m) per rotor thrust ``f_i`` (N), Eq. (16)."""
    rg = rotor_geometry(vehicle)
    torque = np.cross(rg.position, rg.direction) - (rg.spin * rg.torque_ratio)[:, None] * rg.direction
    return np.vstack([rg.direction.T, torque.T])


def hover_wrench(vehicle: Airframe) -> np.ndarray:
    """Body wrench at hover: ``[0, 0, −m g, 0, 0, 0]`` (FRD: upward force is −z; docs/vehicle.md §1)."""
    return np.array([0.0, 0.0, -vehicle.mass * vehicle.gravity, 0.0, 0.0, 0.0])


def hover_thrusts(vehicle: Airframe) -> np.ndarray:
    """Rotor thrusts (N) that produce the hover wrench exactly, ``M⁻¹ [0, 0, −mg, 0, 0, 0]``."""
    return np.linalg.solve(effectiveness_matrix(vehicle), hover_wrench(vehicle))


def _bounds(vehicle: Airframe) -> tuple[float, float]:
    return vehicle.f_min, vehicle.f_max


def axis_range(vehicle: Airframe, axis: int, base: np.ndarray | None = None) -> tuple[float, float]:
    """Range of wrench component ``axis`` attainable with the other five held at ``base`` (default: hover).

    Because M is invertible, ``f = M⁻¹ (base + t e_axis)`` is affine in t and the rotor bounds give an interval.
    """
    m_inv = np.linalg.inv(effectiveness_matrix(vehicle))
    w0 = hover_wrench(vehicle) if base is None else np.asarray(base, dtype=float).copy()
    w0[axis] = 0.0
    f0 = m_inv @ w0
    d = m_inv[:, axis]
    lo, hi = _bounds(vehicle)
    tmin, tmax = -np.inf, np.inf
    for fi, di in zip(f0, d):
        if abs(di) < 1e-15:
            if not lo - 1e-12 <= fi <= hi + 1e-12:
                return (np.nan, np.nan)
            continue
        a, b = (lo - fi) / di, (hi - fi) / di
        tmin, tmax = max(tmin, min(a, b)), min(tmax, max(a, b))
    return (float(tmin), float(tmax)) if tmin <= tmax else (np.nan, np.nan)


def _halfspaces(vehicle: Airframe, free_axes: tuple[int, ...], base: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inequalities ``A x ≤ b`` on the free wrench axes x, with the other axes held at ``base``."""
    m_inv = np.linalg.inv(effectiveness_matrix(vehicle))
    w0 = np.asarray(base, dtype=float).copy()
    w0[list(free_axes)] = 0.0
    f0 = m_inv @ w0
    d = m_inv[:, list(free_axes)]
    lo, hi = _bounds(vehicle)
    a = np.vstack([d, -d])
    b = np.concatenate([hi - f0, f0 - lo])
    return a, b


def lateral_force_polygon(vehicle: Airframe, base: np.ndarray | None = None) -> np.ndarray:
    """Vertices (k×2, N, counter-clockwise) of the attainable lateral force set (F_x, F_y) at ``base``.

    Default base is hover: ``F_z = −m g`` and zero torque. At β = 20° this is a triangle (docs/vehicle.md §2).
    """
    w0 = hover_wrench(vehicle) if base is None else np.asarray(base, dtype=float)
    a, b = _halfspaces(vehicle, (0, 1), w0)
    return _polygon_from_halfspaces(a, b)


def _polygon_from_halfspaces(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    pts = []
    n = len(b)
    for i in range(n):
        for j in range(i + 1, n):
            mat = a[[i, j]]
            if abs(np.linalg.det(mat)) < 1e-12:
                continue
            x = np.linalg.solve(mat, b[[i, j]])
            if np.all(a @ x <= b + 1e-9):
                pts.append(x)
    if not pts:
        return np.zeros((0, 2))
    pts = np.unique(np.round(np.array(pts), 12), axis=0)
    c = pts.mean(axis=0)
    order = np.argsort(np.arctan2(pts[:, 1] - c[1], pts[:, 0] - c[0]))
    return pts[order]


def attainable_polytope(vehicle: Airframe, kind: str = "moment", base: np.ndarray | None = None) -> np.ndarray:
    """Vertices (k×3) of an attainable set, with the complementary wrench held at ``base``.

    ``kind="force"``: forces ``F`` with zero torque (Fig. 7 of the paper); ``kind="moment"``: torques ``τ`` with the
    hover force (Fig. 8). Computed by intersecting the 12 half-spaces ``f_min ≤ M⁻¹ w ≤ f_max`` (scipy's Qhull).
    """
    from scipy.spatial import HalfspaceIntersection  # design-time only

    if kind == "force":
        axes, w0 = (0, 1, 2), np.zeros(6) if base is None else np.asarray(base, dtype=float)
    elif kind == "moment":
        axes, w0 = (3, 4, 5), hover_wrench(vehicle) if base is None else np.asarray(base, dtype=float)
    else:
        raise ValueError(f"kind must be 'force' or 'moment', got {kind!r}")
    a, b = _halfspaces(vehicle, axes, w0)
    # an interior point: the Chebyshev centre, by a small LP
    from scipy.optimize import linprog

    norms = np.linalg.norm(a, axis=1)
    res = linprog(np.r_[np.zeros(3), -1.0], A_ub=np.c_[a, norms], b_ub=b, bounds=[(None, None)] * 3 + [(0, None)])
    if not res.success or res.x[3] <= 1e-12:
        return np.zeros((0, 3))
    hs = HalfspaceIntersection(np.c_[a, -b], res.x[:3])
    return np.unique(np.round(hs.intersections, 12), axis=0)
