"""Nonlinear FA-Hex model: rigid body (paper Eqs. 1–5) with quaternion attitude, six first-order motors, rotor
thrust/drag through the effectiveness matrix, air drag and wind, external disturbances, the cable-suspended payload
with a winch (docs/vehicle.md §3) and ground contact; fixed-step RK4.

This module is the one source of the vehicle physics. It is compiled with numba (docs/vehicle.md §6: numpy-array
style on 3-vectors costs 10–100× more), written as plain scalar code so that it reads like the equations. Everything
else — the linearisation, the open-loop comparison, the closed-loop engine and the SITL — calls these functions.

Equations (NED world frame, FRD body frame, ``q`` rotates body to NED)
------------------------------------------------------------------------
- rotors: ``ω̇_i = (clip(ω_cmd,i) − ω_i) / τ_i``; thrust ``f_i = μ_i k_t ω_i²`` (μ_i: health multiplier);
  body wrench ``[F_B; τ_B] = M f`` (``fahex_sitl.model.geometry``: includes ``−c_i k_q ω_i² u_i``).
- translation (Eqs. 3–4): ``ξ̇ = v``, ``v̇ = g e₃ + a + (T/m) q_c`` with the non-gravitational specific force
  ``a = (R F_B + F_ext + F_drag)/m``, ``F_drag = −(c₁ + c₂‖v − w‖)(v − w)`` (w: wind).
- rotation (Eq. 5 with a quaternion instead of Eq. 2): ``q̇ = ½ q ⊗ [0, Ω]``,
  ``Ω̇ = I⁻¹(τ_B + τ_ext − Ω × IΩ)``.
- payload (docs/vehicle.md §3): ``T = m m_c/(m+m_c) (L‖q̇_c‖² − L̈ − q_c·a)``, ``q̇_c = ω_c × q_c``,
  ``ω̇_c = −(1/L) q_c × a − (2L̇/L) ω_c``; ``L(t)`` a quintic blend from L₀ to L₁ (finite, continuous L̈).
- ground: after each step, a vehicle below ``ground_z`` is put back on it with no downward or horizontal speed,
  no body rate and a level attitude (a landing-gear stand-in good enough for take-off and touchdown).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import layout as L

_POS, _VEL, _Q, _W, _ROT, _CQ, _CW = 0, 3, 6, 10, 13, 19, 22
_P_MASS, _P_G, _P_IXX, _P_IYY, _P_IZZ, _P_KT = L.P_MASS, L.P_G, L.P_IXX, L.P_IYY, L.P_IZZ, L.P_KT
_P_WMIN, _P_WMAX, _P_TAU, _P_EFF = L.P_WMIN, L.P_WMAX, L.P_TAU, L.P_EFF
_P_DRAG1, _P_DRAG2, _P_PAY_ON, _P_PAY_M = L.P_DRAG1, L.P_DRAG2, L.P_PAY_ON, L.P_PAY_M
_P_L0, _P_L1, _P_LT0, _P_LDUR, _P_MUL = L.P_L0, L.P_L1, L.P_LT0, L.P_LDUR, L.P_ROTOR_MUL
_P_GROUND_ON, _P_GROUND_Z = L.P_GROUND_ON, L.P_GROUND_Z
_N = L.N_STATE

__all__ = ["winch", "derivatives", "rk4_step", "rk4_steps", "cable_tension", "rotor_wrench", "new_workspace"]


@njit(cache=True)
def winch(t: float, p: np.ndarray) -> tuple[float, float, float]:
    """Cable length ``L``, ``L̇``, ``L̈`` at time ``t`` (quintic blend L₀ → L₁ over ``[t₀, t₀+D]``)."""
    l0, l1, t0, dur = p[_P_L0], p[_P_L1], p[_P_LT0], p[_P_LDUR]
    if dur <= 0.0:
        return l1, 0.0, 0.0
    s = (t - t0) / dur
    if s <= 0.0:
        return l0, 0.0, 0.0
    if s >= 1.0:
        return l1, 0.0, 0.0
    dl = l1 - l0
    s2 = s * s
    s3 = s2 * s
    length = l0 + dl * (10.0 * s3 - 15.0 * s3 * s + 6.0 * s3 * s2)
    rate = dl / dur * (30.0 * s2 - 60.0 * s3 + 30.0 * s2 * s2)
    acc = dl / (dur * dur) * (60.0 * s - 180.0 * s2 + 120.0 * s3)
    return length, rate, acc


@njit(cache=True)
def rotor_wrench(y: np.ndarray, p: np.ndarray) -> tuple[float, float, float, float, float, float]:
    """Body wrench ``M f`` from the rotor speed states (N, N m)."""
    fx = fy = fz = tx = ty = tz = 0.0
    kt = p[_P_KT]
    for i in range(6):
        w = y[_ROT + i]
        f = p[_P_MUL + i] * kt * w * w
        fx += p[_P_EFF + 0 * 6 + i] * f
        fy += p[_P_EFF + 1 * 6 + i] * f
        fz += p[_P_EFF + 2 * 6 + i] * f
        tx += p[_P_EFF + 3 * 6 + i] * f
        ty += p[_P_EFF + 4 * 6 + i] * f
        tz += p[_P_EFF + 5 * 6 + i] * f
    return fx, fy, fz, tx, ty, tz


@njit(cache=True)
def _specific_force(y, fbx, fby, fbz, d, p):
    """Non-gravitational specific force ``a`` (NED, m/s²) from body force, external force and drag."""
    qw, qx, qy, qz = y[_Q], y[_Q + 1], y[_Q + 2], y[_Q + 3]
    # R(q) F_B, with R body -> NED
    r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
    r01 = 2.0 * (qx * qy - qw * qz)
    r02 = 2.0 * (qx * qz + qw * qy)
    r10 = 2.0 * (qx * qy + qw * qz)
    r11 = 1.0 - 2.0 * (qx * qx + qz * qz)
    r12 = 2.0 * (qy * qz - qw * qx)
    r20 = 2.0 * (qx * qz - qw * qy)
    r21 = 2.0 * (qy * qz + qw * qx)
    r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
    fx = r00 * fbx + r01 * fby + r02 * fbz + d[0]
    fy = r10 * fbx + r11 * fby + r12 * fbz + d[1]
    fz = r20 * fbx + r21 * fby + r22 * fbz + d[2]
    c1, c2 = p[_P_DRAG1], p[_P_DRAG2]
    if c1 != 0.0 or c2 != 0.0:
        vx, vy, vz = y[_VEL] - d[6], y[_VEL + 1] - d[7], y[_VEL + 2] - d[8]
        k = c1 + c2 * math.sqrt(vx * vx + vy * vy + vz * vz)
        fx -= k * vx
        fy -= k * vy
        fz -= k * vz
    m = p[_P_MASS]
    return fx / m, fy / m, fz / m


@njit(cache=True)
def _tension(t, y, ax, ay, az, p):
    """Cable tension (N) given the drone's specific force; negative means the cable would go slack."""
    m, mc = p[_P_MASS], p[_P_PAY_M]
    length, _, lacc = winch(t, p)
    cqx, cqy, cqz = y[_CQ], y[_CQ + 1], y[_CQ + 2]
    wx, wy, wz = y[_CW], y[_CW + 1], y[_CW + 2]
    # q_dot = omega_c x q
    qdx = wy * cqz - wz * cqy
    qdy = wz * cqx - wx * cqz
    qdz = wx * cqy - wy * cqx
    qd2 = qdx * qdx + qdy * qdy + qdz * qdz
    return m * mc / (m + mc) * (length * qd2 - lacc - (cqx * ax + cqy * ay + cqz * az))


@njit(cache=True)
def derivatives(t: float, y: np.ndarray, u: np.ndarray, d: np.ndarray, p: np.ndarray, mode: int,
                dy: np.ndarray) -> None:
    """State derivative ``ẏ = f(t, y, u, d; p)``, written into ``dy``.

    Parameters
    ----------
    t : time (s)
    y : (25,) state, layout in :mod:`fahex_sitl.model.layout`
    u : (6,) rotor speed commands (rad/s) if ``mode == MODE_ROTORS``; body wrench [F; τ] (N, N m) if ``MODE_WRENCH``
    d : (9,) external force NED (N), external torque body (N m), wind NED (m/s)
    p : (66,) parameters (``fahex_sitl.model.params.pack_params``)
    mode : 0 rotors, 1 direct wrench
    dy : (25,) output
    """
    if mode == 0:
        fbx, fby, fbz, tbx, tby, tbz = rotor_wrench(y, p)
        wmin, wmax = p[_P_WMIN], p[_P_WMAX]
        for i in range(6):
            c = u[i]
            if c < wmin:
                c = wmin
            elif c > wmax:
                c = wmax
            dy[_ROT + i] = (c - y[_ROT + i]) / p[_P_TAU + i]
    else:
        fbx, fby, fbz, tbx, tby, tbz = u[0], u[1], u[2], u[3], u[4], u[5]
        for i in range(6):
            dy[_ROT + i] = 0.0

    ax, ay, az = _specific_force(y, fbx, fby, fbz, d, p)
    g = p[_P_G]
    dy[_POS] = y[_VEL]
    dy[_POS + 1] = y[_VEL + 1]
    dy[_POS + 2] = y[_VEL + 2]
    if p[_P_PAY_ON] != 0.0:
        tension = _tension(t, y, ax, ay, az, p)
        tm = tension / p[_P_MASS]
        cqx, cqy, cqz = y[_CQ], y[_CQ + 1], y[_CQ + 2]
        dy[_VEL] = ax + tm * cqx
        dy[_VEL + 1] = ay + tm * cqy
        dy[_VEL + 2] = g + az + tm * cqz
        length, lrate, _ = winch(t, p)
        wx, wy, wz = y[_CW], y[_CW + 1], y[_CW + 2]
        dy[_CQ] = wy * cqz - wz * cqy
        dy[_CQ + 1] = wz * cqx - wx * cqz
        dy[_CQ + 2] = wx * cqy - wy * cqx
        # omega_c_dot = -(1/L) q x a - (2 L_dot / L) omega_c
        il = 1.0 / length
        k = 2.0 * lrate * il
        dy[_CW] = -il * (cqy * az - cqz * ay) - k * wx
        dy[_CW + 1] = -il * (cqz * ax - cqx * az) - k * wy
        dy[_CW + 2] = -il * (cqx * ay - cqy * ax) - k * wz
    else:
        dy[_VEL] = ax
        dy[_VEL + 1] = ay
        dy[_VEL + 2] = g + az
        for i in range(6):
            dy[_CQ + i] = 0.0

    qw, qx, qy, qz = y[_Q], y[_Q + 1], y[_Q + 2], y[_Q + 3]
    wp, wq, wr = y[_W], y[_W + 1], y[_W + 2]
    dy[_Q] = -0.5 * (qx * wp + qy * wq + qz * wr)
    dy[_Q + 1] = 0.5 * (qw * wp + qy * wr - qz * wq)
    dy[_Q + 2] = 0.5 * (qw * wq + qz * wp - qx * wr)
    dy[_Q + 3] = 0.5 * (qw * wr + qx * wq - qy * wp)

    ixx, iyy, izz = p[_P_IXX], p[_P_IYY], p[_P_IZZ]
    tx = tbx + d[3] - (wq * izz * wr - wr * iyy * wq)
    ty = tby + d[4] - (wr * ixx * wp - wp * izz * wr)
    tz = tbz + d[5] - (wp * iyy * wq - wq * ixx * wp)
    dy[_W] = tx / ixx
    dy[_W + 1] = ty / iyy
    dy[_W + 2] = tz / izz


@njit(cache=True)
def cable_tension(t: float, y: np.ndarray, u: np.ndarray, d: np.ndarray, p: np.ndarray, mode: int) -> float:
    """Cable tension (N) at state ``y`` (0 when no payload is attached)."""
    if p[_P_PAY_ON] == 0.0:
        return 0.0
    if mode == 0:
        fbx, fby, fbz, _, _, _ = rotor_wrench(y, p)
    else:
        fbx, fby, fbz = u[0], u[1], u[2]
    ax, ay, az = _specific_force(y, fbx, fby, fbz, d, p)
    return _tension(t, y, ax, ay, az, p)


@njit(cache=True)
def _normalise_quat(y: np.ndarray) -> None:
    s = 1.0 / math.sqrt(y[_Q] ** 2 + y[_Q + 1] ** 2 + y[_Q + 2] ** 2 + y[_Q + 3] ** 2)
    for k in range(4):
        y[_Q + k] *= s


@njit(cache=True)
def _normalise_cable(y: np.ndarray) -> None:
    s = 1.0 / math.sqrt(y[_CQ] ** 2 + y[_CQ + 1] ** 2 + y[_CQ + 2] ** 2)
    for k in range(3):
        y[_CQ + k] *= s


@njit(cache=True)
def _ground(y: np.ndarray, p: np.ndarray, diag: np.ndarray) -> None:
    diag[1] = 0.0
    diag[2] = 0.0
    if p[_P_GROUND_ON] == 0.0 or y[_POS + 2] < p[_P_GROUND_Z]:
        return
    # below (or on) the ground: stand on it
    if y[_VEL + 2] > 0.0:
        diag[1] = y[_VEL + 2]
    y[_POS + 2] = p[_P_GROUND_Z]
    if y[_VEL + 2] > 0.0:
        y[_VEL + 2] = 0.0
    y[_VEL] = 0.0
    y[_VEL + 1] = 0.0
    y[_W] = 0.0
    y[_W + 1] = 0.0
    y[_W + 2] = 0.0
    # level attitude, keeping the heading
    qw, qx, qy, qz = y[_Q], y[_Q + 1], y[_Q + 2], y[_Q + 3]
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    y[_Q] = math.cos(0.5 * yaw)
    y[_Q + 1] = 0.0
    y[_Q + 2] = 0.0
    y[_Q + 3] = math.sin(0.5 * yaw)
    diag[2] = 1.0


@njit(cache=True)
def rk4_step(t: float, y: np.ndarray, u: np.ndarray, d: np.ndarray, p: np.ndarray, mode: int, h: float,
             work: np.ndarray, diag: np.ndarray) -> None:
    """Advance ``y`` in place by one classical RK4 step of length ``h`` with ``u`` and ``d`` held.

    ``work`` is a (5, 25) scratch array (:func:`new_workspace`); ``diag`` (3,) receives the cable tension at the
    start of the step, the touchdown speed and the on-ground flag (layout ``DG_*``). Quaternions are renormalised.
    """
    k1, k2, k3, k4, tmp = work[0], work[1], work[2], work[3], work[4]
    diag[0] = cable_tension(t, y, u, d, p, mode)
    derivatives(t, y, u, d, p, mode, k1)
    for i in range(_N):
        tmp[i] = y[i] + 0.5 * h * k1[i]
    derivatives(t + 0.5 * h, tmp, u, d, p, mode, k2)
    for i in range(_N):
        tmp[i] = y[i] + 0.5 * h * k2[i]
    derivatives(t + 0.5 * h, tmp, u, d, p, mode, k3)
    for i in range(_N):
        tmp[i] = y[i] + h * k3[i]
    derivatives(t + h, tmp, u, d, p, mode, k4)
    h6 = h / 6.0
    for i in range(_N):
        y[i] += h6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    _normalise_quat(y)
    if p[_P_PAY_ON] != 0.0:
        _normalise_cable(y)
    _ground(y, p, diag)


@njit(cache=True)
def rk4_steps(t: float, y: np.ndarray, u: np.ndarray, d: np.ndarray, p: np.ndarray, mode: int, h: float,
              n: int, work: np.ndarray, diag: np.ndarray) -> float:
    """``n`` RK4 steps with ``u`` and ``d`` held; returns the final time."""
    for _ in range(n):
        rk4_step(t, y, u, d, p, mode, h, work, diag)
        t += h
    return t


def new_workspace() -> tuple[np.ndarray, np.ndarray]:
    """Scratch arrays for :func:`rk4_step`: ``work`` (5, 25) and ``diag`` (3,)."""
    return np.zeros((5, _N)), np.zeros(L.N_DIAG)
