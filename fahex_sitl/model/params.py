"""Packing a :class:`VehicleConfig` into the flat parameter vector of the compiled model, and initial states."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import layout as L
from .geometry import effectiveness_matrix, hover_thrusts
from .rotation import euler_to_quat
from .vehicle import VehicleConfig

__all__ = ["WinchProfile", "pack_params", "initial_state", "hover_state"]


@dataclass(frozen=True)
class WinchProfile:
    """Cable length over time: ``length_start`` until ``t_start``, a smooth (quintic) pay-out to ``length_end``
    over ``duration`` seconds, then constant. ``duration <= 0`` holds ``length_end`` throughout."""

    length_start: float = 1.0
    length_end: float = 1.0
    t_start: float = 0.0
    duration: float = 0.0


def pack_params(vehicle: VehicleConfig, *, payload: bool = False, winch: WinchProfile | None = None,
                ground: bool = True, ground_z: float = 0.0, rotor_mul: np.ndarray | None = None,
                time_constants: np.ndarray | None = None) -> np.ndarray:
    """Flat parameter vector ``p`` (layout ``P_*`` in :mod:`fahex_sitl.model.layout`).

    Parameters
    ----------
    vehicle : physical parameters
    payload : attach the cable-suspended payload of ``vehicle.payload``
    winch : cable length profile (default: constant ``payload.length_min``)
    ground : enable ground contact at NED ``z = ground_z``
    rotor_mul : (6,) thrust multipliers, 1 healthy / 0 failed (default all 1)
    time_constants : (6,) motor time constants overriding the vehicle's (s)
    """
    p = np.zeros(L.N_PARAM)
    p[L.P_MASS] = vehicle.mass
    p[L.P_G] = vehicle.gravity
    p[L.P_IXX:L.P_IZZ + 1] = vehicle.inertia
    p[L.P_KT] = vehicle.rotors.k_t
    p[L.P_WMIN] = vehicle.rotors.omega_min
    p[L.P_WMAX] = vehicle.rotors.omega_max
    p[L.P_TAU:L.P_TAU + 6] = vehicle.rotors.time_constant if time_constants is None else time_constants
    p[L.P_EFF:L.P_EFF + 36] = effectiveness_matrix(vehicle).ravel()
    p[L.P_DRAG1] = vehicle.aero.drag_linear
    p[L.P_DRAG2] = vehicle.aero.drag_quadratic
    p[L.P_PAY_ON] = 1.0 if payload else 0.0
    p[L.P_PAY_M] = vehicle.payload.mass
    w = winch or WinchProfile(vehicle.payload.length_min, vehicle.payload.length_min, 0.0, 0.0)
    if payload and min(w.length_start, w.length_end) <= 0.0:
        raise ValueError("cable length must be positive")
    p[L.P_L0], p[L.P_L1], p[L.P_LT0], p[L.P_LDUR] = w.length_start, w.length_end, w.t_start, w.duration
    p[L.P_ROTOR_MUL:L.P_ROTOR_MUL + 6] = 1.0 if rotor_mul is None else rotor_mul
    p[L.P_GROUND_ON] = 1.0 if ground else 0.0
    p[L.P_GROUND_Z] = ground_z
    return p


def initial_state(pos_ned=(0.0, 0.0, 0.0), vel_ned=(0.0, 0.0, 0.0), euler=(0.0, 0.0, 0.0),
                  omega_b=(0.0, 0.0, 0.0), rotor_speed=0.0, cable_dir=(0.0, 0.0, 1.0),
                  cable_rate=(0.0, 0.0, 0.0)) -> np.ndarray:
    """A state vector ``y`` (25,) from named parts (SI units, Euler angles in rad)."""
    y = np.zeros(L.N_STATE)
    y[L.POS] = pos_ned
    y[L.VEL] = vel_ned
    y[L.QUAT] = euler_to_quat(*euler)
    y[L.OMEGA] = omega_b
    y[L.ROTOR] = rotor_speed
    c = np.asarray(cable_dir, dtype=float)
    y[L.CABLE_Q] = c / np.linalg.norm(c)
    y[L.CABLE_W] = cable_rate
    return y


def hover_state(vehicle: VehicleConfig, pos_ned=(0.0, 0.0, -10.0), yaw: float = 0.0) -> np.ndarray:
    """Hover equilibrium: level, at rest, rotors at the hover speeds ``√(f_hover / k_t)``."""
    y = initial_state(pos_ned=pos_ned, euler=(0.0, 0.0, yaw))
    y[L.ROTOR] = np.sqrt(np.maximum(hover_thrusts(vehicle), 0.0) / vehicle.rotors.k_t)
    return y
