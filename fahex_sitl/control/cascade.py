"""The runtime H∞ cascade (paper Fig. 2): guidance → (F_x, F_y, φ_ref, θ_ref), thrust → F_z, roll/pitch and yaw → τ,
then the WLS allocation → rotor speeds. Compiled with numba; one call is one control tick.

What is added to the paper, and why
-----------------------------------
- **Reference generator.** Targets (waypoints, position setpoints) move a reference that respects speed and
  acceleration limits; the loops track the reference, as PX4's position controller tracks its trajectory
  generator. A step of 20 m fed to the H∞ loops would saturate every actuator.
- **Velocity feed-forward.** The rate inputs of the thrust and guidance controllers are ``v − v_ref`` (the
  reference generator's velocity) instead of ``v``: while cruising there is no lag error; for a fixed target it is
  the paper's cascade exactly.
- **Heading frame.** Guidance errors and velocities are rotated by −ψ, so the controller designed at ψ = 0 works
  at any heading (its outputs are body-frame forces and roll/pitch references).
- **Force-first lateral split** (``C_LATERAL = 0``, default). The linear guidance plant (Eq. 14) sees the lateral
  acceleration ``a = F/m + g [−θ, φ]``; the split takes that net demand (from the raw outputs: clipping the four
  outputs one by one would break their balance) and gives it to the lateral force up to ``C_FLAT_LIMIT`` (inside the
  attainable set) — "use mainly lateral forces before starting to bank" (Sect. 1.2), the vehicle level whenever the
  force suffices. Beyond it the vehicle banks for the excess. Three measures keep the banked regime well damped,
  where the guidance's force-channel gain would otherwise reach the slower attitude loop: the tilt is low-passed
  (``C_TILT_TC``), once banked the force keeps only ``C_FLAT_SHARE`` of the limit in steady state (the rest is
  headroom for transients, with hysteresis back to level), and the guidance state is held while the demand cannot be
  met (conditional integration). ``C_LATERAL = 1`` uses the controller's outputs as they are (the paper's literal
  scheme, each output clipped).
- **Independent attitude** (``C_ATT_OVR = 1``): roll and pitch follow the commanded values while the same total
  lateral acceleration is produced by force alone (within ``C_FLAT_LIMIT``) — only a fully actuated vehicle can.
- **Tilt compensation** of the hover thrust: ``F_z = −m g / (cos φ cos θ) + δF_z``.
- **Anti-windup**: controllers run in observer form ``x⁺ = A x + B e + L (u_sat − u)`` with ``u_sat`` the clipped
  output and, for thrust and torques, what the allocation really achieved.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..allocation.wls import SATURATION_TOL, wls_achieved, wls_active_set
from . import layout as CL

__all__ = ["pack_controller", "ss_output", "ss_advance", "reference_update", "cascade_tick", "hover_thrust", "wrap_pi",
           "N_SCRATCH"]

_C_POS, _C_YAW, _C_VEL, _C_MODE_XY, _C_MODE_Z = CL.C_POS, CL.C_YAW, CL.C_VEL, CL.C_MODE_XY, CL.C_MODE_Z
_C_ATT_OVR, _C_ROLL, _C_PITCH = CL.C_ATT_OVR, CL.C_ROLL, CL.C_PITCH
_C_VMAX_H, _C_VMAX_UP, _C_VMAX_DN, _C_AMAX, _C_YAWRATE_MAX = (CL.C_VMAX_H, CL.C_VMAX_UP, CL.C_VMAX_DN, CL.C_AMAX,
                                                              CL.C_YAWRATE_MAX)
_C_ARMED, _C_LATERAL, _C_FLAT_LIMIT, _C_MAX_TILT = CL.C_ARMED, CL.C_LATERAL, CL.C_FLAT_LIMIT, CL.C_MAX_TILT
_C_MODE_YAW, _C_YAWRATE, _C_RESET_REF = CL.C_MODE_YAW, CL.C_YAWRATE, CL.C_RESET_REF
_S_REF_POS, _S_REF_VEL, _S_REF_YAW, _S_X, _MAXO, _S_F = (CL.S_REF_POS, CL.S_REF_VEL, CL.S_REF_YAW, CL.S_X,
                                                        CL.MAX_ORDER, CL.S_F)
_S_TILT, _C_TILT_TC, _C_FLAT_SHARE = CL.S_TILT, CL.C_TILT_TC, CL.C_FLAT_SHARE
_C_DIRECT, _C_FORCE = CL.C_DIRECT, CL.C_FORCE


def pack_controller(A, B, C, D, L, low, high) -> np.ndarray:
    """Flat array ``[n, n_in, n_out, A, B, C, D, L, low, high]`` (row-major) of a discrete controller."""
    A, B, C, D, L = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (A, B, C, D, L))
    n = A.shape[0] if A.size else 0
    nin, nout = D.shape[1], D.shape[0]
    if n > CL.MAX_ORDER:
        raise ValueError(f"controller order {n} exceeds {CL.MAX_ORDER}")
    parts = [np.array([n, nin, nout], dtype=float), A.reshape(-1)[: n * n], B.reshape(-1)[: n * nin],
             C.reshape(-1)[: nout * n], D.reshape(-1), L.reshape(-1)[: n * nout],
             np.asarray(low, dtype=float), np.asarray(high, dtype=float)]
    return np.concatenate(parts)


@njit(cache=True)
def _layout(pk: np.ndarray) -> tuple[int, int, int, int, int, int, int, int]:
    """Sizes and offsets of a packed controller: n, n_in, n_out and where A, B, C, D, L, the limits start."""
    n, ni, no = int(pk[0]), int(pk[1]), int(pk[2])
    ob = 3 + n * n
    oc = ob + n * ni
    od = oc + no * n
    ol = od + no * ni
    return n, ni, no, ob, oc, od, ol, ol + n * no


@njit(cache=True)
def ss_output(pk: np.ndarray, x: np.ndarray, x0: int, e: np.ndarray, u: np.ndarray) -> None:
    """``u = C x + D e`` for the packed controller ``pk`` whose state is ``x[x0:x0+n]``."""
    n, ni, no, _, oc, od, _, _ = _layout(pk)
    for i in range(no):
        s = 0.0
        for j in range(n):
            s += pk[oc + i * n + j] * x[x0 + j]
        for j in range(ni):
            s += pk[od + i * ni + j] * e[j]
        u[i] = s


@njit(cache=True)
def ss_limits(pk: np.ndarray, i: int) -> tuple[float, float]:
    """Output ``i``'s saturation (low, high)."""
    no, olim = int(pk[2]), _layout(pk)[7]
    return pk[olim + i], pk[olim + no + i]


@njit(cache=True)
def ss_advance(pk: np.ndarray, x: np.ndarray, x0: int, e: np.ndarray, u: np.ndarray, u_sat: np.ndarray,
               tmp: np.ndarray) -> None:
    """``x ← A x + B e + L (u_sat − u)`` (observer-form anti-windup)."""
    n, ni, no, ob, _, _, ol, _ = _layout(pk)
    oa = 3
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += pk[oa + i * n + j] * x[x0 + j]
        for j in range(ni):
            s += pk[ob + i * ni + j] * e[j]
        for j in range(no):
            s += pk[ol + i * no + j] * (u_sat[j] - u[j])
        tmp[i] = s
    for i in range(n):
        x[x0 + i] = tmp[i]


@njit(cache=True)
def wrap_pi(a: float) -> float:
    """Angle wrapped to (−π, π]."""
    two_pi = 2.0 * math.pi
    a = (a + math.pi) - two_pi * math.floor((a + math.pi) / two_pi)
    return a - math.pi


@njit(cache=True)
def _approach(ref: float, vel: float, target: float, vmax: float, amax: float, dt: float) -> tuple[float, float]:
    """One axis of the reference: speed-limited, acceleration-limited approach to ``target`` (no overshoot)."""
    d = target - ref
    dist = abs(d)
    v_des = min(vmax, math.sqrt(2.0 * amax * dist), dist / dt)
    v_des = v_des if d >= 0.0 else -v_des
    dv = v_des - vel
    lim = amax * dt
    if dv > lim:
        dv = lim
    elif dv < -lim:
        dv = -lim
    vel += dv
    ref += vel * dt
    return ref, vel


@njit(cache=True)
def reference_update(cmd: np.ndarray, cst: np.ndarray, dt: float) -> None:
    """Advance the reference position/velocity/heading toward the command."""
    amax = cmd[_C_AMAX]
    rx, ry = cst[_S_REF_POS], cst[_S_REF_POS + 1]
    vx, vy = cst[_S_REF_VEL], cst[_S_REF_VEL + 1]
    vmax = cmd[_C_VMAX_H]
    if cmd[_C_MODE_XY] == 0.0:
        # along the straight line to the target (the path is a line, not an L); cross-track speed decays
        dx, dy = cmd[_C_POS] - rx, cmd[_C_POS + 1] - ry
        dist = math.sqrt(dx * dx + dy * dy)
        if dist > 1e-12:
            ux, uy = dx / dist, dy / dist
            s = vx * ux + vy * uy
            s_new, v_new = _approach(0.0, s, dist, vmax, amax, dt)
            cx, cy = vx - s * ux, vy - s * uy
        else:
            ux, uy, s_new, v_new, cx, cy = 0.0, 0.0, 0.0, 0.0, vx, vy
        cn = math.sqrt(cx * cx + cy * cy)
        k = max(0.0, cn - amax * dt) / cn if cn > 0.0 else 0.0
        cx *= k
        cy *= k
        vx, vy = v_new * ux + cx, v_new * uy + cy
        rx += s_new * ux + cx * dt
        ry += s_new * uy + cy * dt
    else:
        for i in range(2):
            tv = cmd[_C_VEL + i]
            vv = vx if i == 0 else vy
            dv = tv - vv
            lim = amax * dt
            dv = min(max(dv, -lim), lim)
            vv += dv
            if i == 0:
                vx = vv
            else:
                vy = vv
        sp = math.sqrt(vx * vx + vy * vy)
        if sp > vmax:
            vx *= vmax / sp
            vy *= vmax / sp
        rx += vx * dt
        ry += vy * dt
    cst[_S_REF_POS], cst[_S_REF_POS + 1] = rx, ry
    cst[_S_REF_VEL], cst[_S_REF_VEL + 1] = vx, vy

    rz, vz = cst[_S_REF_POS + 2], cst[_S_REF_VEL + 2]
    if cmd[_C_MODE_Z] == 0.0:
        vlim = cmd[_C_VMAX_UP] if cmd[_C_POS + 2] < rz else cmd[_C_VMAX_DN]
        rz, vz = _approach(rz, vz, cmd[_C_POS + 2], vlim, amax, dt)
    else:
        tv = min(max(cmd[_C_VEL + 2], -cmd[_C_VMAX_UP]), cmd[_C_VMAX_DN])
        dv = min(max(tv - vz, -amax * dt), amax * dt)
        vz += dv
        rz += vz * dt
    cst[_S_REF_POS + 2], cst[_S_REF_VEL + 2] = rz, vz

    ryaw = cst[_S_REF_YAW]
    rate = cmd[_C_YAWRATE_MAX]
    if cmd[_C_MODE_YAW] == 0.0:
        e = wrap_pi(cmd[_C_YAW] - ryaw)
        step = rate * dt
        e = min(max(e, -step), step)
    else:
        e = min(max(cmd[_C_YAWRATE], -rate), rate) * dt
    cst[_S_REF_YAW] = wrap_pi(ryaw + e)


@njit(cache=True)
def _direct_force(direct: int, meas: np.ndarray, cmd: np.ndarray, cst: np.ndarray, v: np.ndarray) -> None:
    """Direct body force on the axes of ``direct`` (bit 1: x, y; bit 2: z) instead of the position loops' output;
    the reference of those axes follows the measured state, so the loops take over without a jump."""
    if direct & 1:
        v[0], v[1] = cmd[_C_FORCE], cmd[_C_FORCE + 1]
        for i in range(2):
            cst[_S_REF_POS + i] = meas[i]
            cst[_S_REF_VEL + i] = meas[3 + i]
    if direct & 2:
        v[2] = cmd[_C_FORCE + 2]
        cst[_S_REF_POS + 2] = meas[2]
        cst[_S_REF_VEL + 2] = meas[5]

N_SCRATCH = CL.N_SCRATCH   # floats of the cascade's scratch array (its slots: control.layout.X_*)

# The steps of a tick below are inlined into cascade_tick at numba's IR level (inline="always"): as separate compiled
# functions they cost about 10 % more CPU per tick (measured against the single-body tick; numba counts a reference
# for each array argument of a call).


@njit(cache=True, inline="always")
def _reset(meas: np.ndarray, cmd: np.ndarray, cst: np.ndarray) -> None:
    """Snap the reference to the measured state and clear the controller and tilt memory (disarmed, or asked)."""
    for i in range(3):
        cst[_S_REF_POS + i] = meas[i]
        cst[_S_REF_VEL + i] = 0.0
    cst[_S_REF_YAW] = meas[8]
    for i in range(CL.N_LOOPS * _MAXO):
        cst[_S_X + i] = 0.0
    cst[_S_TILT] = 0.0
    cst[_S_TILT + 1] = 0.0
    cmd[_C_RESET_REF] = 0.0


@njit(cache=True, inline="always")
def _disarmed(meas: np.ndarray, f: np.ndarray, wset: np.ndarray, out: np.ndarray) -> None:
    """Motors stopped: zero outputs and warm start; the reported reference is the measured state."""
    for i in range(CL.N_OUT):
        out[i] = 0.0
    for i in range(6):
        f[i] = 0.0
        wset[i] = 0
    out[CL.O_REF_POS], out[CL.O_REF_POS + 1], out[CL.O_REF_POS + 2] = meas[0], meas[1], meas[2]
    out[CL.O_REF_YAW] = meas[8]


@njit(cache=True, inline="always")
def _clip(u: float, lo: float, hi: float) -> float:
    return min(max(u, lo), hi)


@njit(cache=True, inline="always")
def _thrust(thr: np.ndarray, cst: np.ndarray, meas: np.ndarray, e: np.ndarray, u: np.ndarray, lo_t: float,
            hi_t: float) -> float:
    """Thrust loop (Eq. 13): ``[z_ref − z, v_z − v_z,ref] → δF_z`` (clipped to the controller's limits)."""
    x_thr = _S_X + CL.LOOP_THRUST * _MAXO
    e[0] = cst[_S_REF_POS + 2] - meas[2]
    e[1] = meas[5] - cst[_S_REF_VEL + 2]
    ss_output(thr, cst, x_thr, e, u)
    return _clip(u[0], lo_t, hi_t)


@njit(cache=True, inline="always")
def hover_thrust(mass: float, g: float, roll: float, pitch: float) -> float:
    """Tilt-compensated hover thrust ``−m g / (cos φ cos θ)`` (body z, N), compensating at most 60° of tilt."""
    cc = math.cos(roll) * math.cos(pitch)
    cc = max(cc, 0.5)
    return -mass * g / cc


@njit(cache=True, inline="always")
def _guidance(gui: np.ndarray, cst: np.ndarray, meas: np.ndarray, eg: np.ndarray, ug: np.ndarray, ugs: np.ndarray,
              out: np.ndarray) -> None:
    """Guidance loop (Eq. 14) in the heading frame: position and velocity errors rotated by −ψ → raw outputs ``ug``
    (F_x, F_y, φ, θ; logged) and their clipped copies ``ugs``."""
    x_gui = _S_X + CL.LOOP_GUIDANCE * _MAXO
    yaw = meas[8]
    cy, sy = math.cos(yaw), math.sin(yaw)
    ex, ey = cst[_S_REF_POS] - meas[0], cst[_S_REF_POS + 1] - meas[1]
    vx, vy = meas[3] - cst[_S_REF_VEL], meas[4] - cst[_S_REF_VEL + 1]
    eg[0] = cy * ex + sy * ey
    eg[1] = -sy * ex + cy * ey
    eg[2] = cy * vx + sy * vy
    eg[3] = -sy * vx + cy * vy
    ss_output(gui, cst, x_gui, eg, ug)
    for i in range(4):
        lo, hi = ss_limits(gui, i)
        ugs[i] = _clip(ug[i], lo, hi)
        out[CL.O_GUID + i] = ug[i]


@njit(cache=True, inline="always")
def _limit_norm(fx: float, fy: float, limit: float) -> tuple[float, float]:
    """``(f_x, f_y)`` scaled down to the norm ``limit`` if longer."""
    fn = math.sqrt(fx * fx + fy * fy)
    if fn > limit:
        fx *= limit / fn
        fy *= limit / fn
    return fx, fy


@njit(cache=True, inline="always")
def _banking_tilt(cmd: np.ndarray, cst: np.ndarray, ax: float, ay: float, mass: float, g: float,
                  dt: float) -> tuple[float, float]:
    """Force-first split: the (low-passed) roll and pitch that carry what the lateral force cannot.

    Level up to the flat limit; once banked, the force keeps only a share of it in steady state and the rest is
    headroom for transients (hysteresis: the vehicle levels again below that share). The tilt is low-passed: the
    guidance was designed for an instantaneous actuator, and the excess would otherwise reach the (slower) attitude
    loop at the full force gain."""
    flat, tilt_max = cmd[_C_FLAT_LIMIT], cmd[_C_MAX_TILT]
    fx, fy = mass * ax, mass * ay
    fn = math.sqrt(fx * fx + fy * fy)
    banked = abs(cst[_S_TILT]) + abs(cst[_S_TILT + 1]) > 1e-4
    share = flat * cmd[_C_FLAT_SHARE] if banked else flat
    if fn <= share:
        phi_t, theta_t = 0.0, 0.0
    else:
        kx, ky = fx * share / fn, fy * share / fn
        theta_t = _clip(-(ax - kx / mass) / g, -tilt_max, tilt_max)
        phi_t = _clip((ay - ky / mass) / g, -tilt_max, tilt_max)
    tc = cmd[_C_TILT_TC]
    k = dt / (tc + dt) if tc > 0.0 else 1.0
    cst[_S_TILT] += k * (phi_t - cst[_S_TILT])
    cst[_S_TILT + 1] += k * (theta_t - cst[_S_TILT + 1])
    return cst[_S_TILT], cst[_S_TILT + 1]


@njit(cache=True, inline="always")
def _lateral(cmd: np.ndarray, cst: np.ndarray, ug: np.ndarray, ugs: np.ndarray, mass: float, g: float,
             dt: float) -> tuple[float, float, float, float, bool]:
    """The lateral split: ``(F_x, F_y, φ_ref, θ_ref, hold_guidance)``.

    The paper's literal scheme (``C_LATERAL = 1``) uses the clipped outputs as they are. Otherwise the net lateral
    acceleration the linear design asks for (Eq. 14) is taken from the raw outputs (clipping the four one by one
    would break their balance: the design may use F and tilt against each other) and split into a tilt (held, or
    the banking tilt) and the lateral force that makes up the rest within the flat limit."""
    if cmd[_C_ATT_OVR] == 0.0 and cmd[_C_LATERAL] != 0.0:
        return ugs[0], ugs[1], ugs[2], ugs[3], False
    tilt_max = cmd[_C_MAX_TILT]
    ax = ug[0] / mass - g * ug[3]
    ay = ug[1] / mass + g * ug[2]
    if cmd[_C_ATT_OVR] != 0.0:
        phi_c = _clip(cmd[_C_ROLL], -tilt_max, tilt_max)
        theta_c = _clip(cmd[_C_PITCH], -tilt_max, tilt_max)
    else:
        phi_c, theta_c = _banking_tilt(cmd, cst, ax, ay, mass, g, dt)
    fx, fy = _limit_norm(mass * (ax + g * theta_c), mass * (ay - g * phi_c), cmd[_C_FLAT_LIMIT])
    # anti-windup by conditional integration: while the net demand cannot be met (force and tilt both at their
    # limits) the guidance state is held (its slow modes are the integral action)
    dax = ax - (fx / mass - g * theta_c)
    day = ay - (fy / mass + g * phi_c)
    for i in range(4):
        ugs[i] = ug[i]
    return fx, fy, phi_c, theta_c, abs(dax) + abs(day) > 1e-9


@njit(cache=True, inline="always")
def _attitude(rp: np.ndarray, cst: np.ndarray, meas: np.ndarray, phi_c: float, theta_c: float, er: np.ndarray,
              ur: np.ndarray) -> None:
    """Roll/pitch loop (Eq. 15): ``[φ_ref − φ, θ_ref − θ, p, q] → (τ_x, τ_y)`` (raw)."""
    er[0] = phi_c - meas[6]
    er[1] = theta_c - meas[7]
    er[2] = meas[9]
    er[3] = meas[10]
    ss_output(rp, cst, _S_X + CL.LOOP_ROLLPITCH * _MAXO, er, ur)


@njit(cache=True, inline="always")
def _yaw(yw: np.ndarray, cst: np.ndarray, meas: np.ndarray, ey: np.ndarray, uy: np.ndarray) -> None:
    """Yaw loop: ``[wrap(ψ_ref − ψ), r] → τ_z`` (raw)."""
    ey[0] = wrap_pi(cst[_S_REF_YAW] - meas[8])
    ey[1] = meas[11]
    ss_output(yw, cst, _S_X + CL.LOOP_YAW * _MAXO, ey, uy)


@njit(cache=True, inline="always")
def _allocate(M: np.ndarray, lb: np.ndarray, ub: np.ndarray, wv: np.ndarray, wu: np.ndarray, gamma: float,
              kt_eff: np.ndarray, wset: np.ndarray, ws, max_iter: int, v: np.ndarray, f: np.ndarray, ach: np.ndarray,
              out: np.ndarray) -> None:
    """Rotor thrusts for the wrench ``v`` (WLS, warm-started from ``f``, in place), what they achieve, and the
    per-rotor outputs."""
    it, _exact = wls_active_set(M, v, f, lb, ub, wv, wu, gamma, f, wset, ws, max_iter)
    wls_achieved(M, f, ach)
    nsat = 0   # working rotors at a bound; a failed one (lb == ub == 0) has no range to saturate, and is not counted
    for i in range(6):
        if lb[i] < ub[i] and (f[i] <= lb[i] + SATURATION_TOL or f[i] >= ub[i] - SATURATION_TOL):
            nsat += 1
        out[CL.O_F + i] = f[i]
        out[CL.O_OMEGA + i] = math.sqrt(max(f[i], 0.0) / kt_eff[i]) if kt_eff[i] > 0.0 else 0.0
        out[CL.O_WRENCH + i] = v[i]
        out[CL.O_ACHIEVED + i] = ach[i]
    out[CL.O_N_SAT] = nsat
    out[CL.O_ITER] = it


@njit(cache=True, inline="always")
def _advance_states(thr: np.ndarray, gui: np.ndarray, rp: np.ndarray, yw: np.ndarray, cst: np.ndarray, direct: int,
                    hold_guidance: bool, fz_hover: float, ach: np.ndarray, scratch: np.ndarray, lo_t: float,
                    hi_t: float, lo0: float, hi0: float, lo1: float, hi1: float, lo2: float, hi2: float) -> None:
    """Controller state updates, with observer-form anti-windup on what the allocation really achieved (clipped to
    the output limits of each controller: thrust ``lo_t..hi_t``, roll/pitch ``lo0..hi1``, yaw ``lo2..hi2``)."""
    e, u = scratch[CL.X_THR_E:CL.X_THR_E + 4], scratch[CL.X_THR_U:CL.X_THR_U + 4]
    us, tmp = scratch[CL.X_THR_US:CL.X_THR_US + 4], scratch[CL.X_TMP:CL.X_TMP + 12]
    us[0] = _clip(ach[2] - fz_hover, lo_t, hi_t)
    if (direct & 2) == 0:
        ss_advance(thr, cst, _S_X + CL.LOOP_THRUST * _MAXO, e, u, us, tmp)
    if not hold_guidance:
        ss_advance(gui, cst, _S_X + CL.LOOP_GUIDANCE * _MAXO, scratch[CL.X_GUI_E:CL.X_GUI_E + 4],
                   scratch[CL.X_GUI_U:CL.X_GUI_U + 4], scratch[CL.X_GUI_US:CL.X_GUI_US + 4], tmp)
    ur_s = scratch[CL.X_RP_US:CL.X_RP_US + 2]
    ur_s[0] = _clip(ach[3], lo0, hi0)
    ur_s[1] = _clip(ach[4], lo1, hi1)
    ss_advance(rp, cst, _S_X + CL.LOOP_ROLLPITCH * _MAXO, scratch[CL.X_RP_E:CL.X_RP_E + 4],
               scratch[CL.X_RP_U:CL.X_RP_U + 2], ur_s, tmp)
    uy_s = scratch[CL.X_YAW_US:CL.X_YAW_US + 1]
    uy_s[0] = _clip(ach[5], lo2, hi2)
    ss_advance(yw, cst, _S_X + CL.LOOP_YAW * _MAXO, scratch[CL.X_YAW_E:CL.X_YAW_E + 2],
               scratch[CL.X_YAW_U:CL.X_YAW_U + 1], uy_s, tmp)


@njit(cache=True)
def cascade_tick(meas: np.ndarray, cmd: np.ndarray, cst: np.ndarray, dt: float, mass: float, g: float,
                 thr: np.ndarray, gui: np.ndarray, rp: np.ndarray, yw: np.ndarray,
                 M: np.ndarray, lb: np.ndarray, ub: np.ndarray, wv: np.ndarray, wu: np.ndarray, gamma: float,
                 kt_eff: np.ndarray, wset: np.ndarray, ws, max_iter: int, scratch: np.ndarray,
                 out: np.ndarray) -> None:
    """One control tick of the cascade: reference → thrust, guidance and lateral split → roll/pitch, yaw → wrench
    → allocation → controller state updates.

    Parameters
    ----------
    The arguments are the fields of :class:`fahex_sitl.sim.ports.ControlPorts` and
    :class:`~fahex_sitl.sim.ports.AllocationPorts`, one by one: a tuple unpacked on every tick costs a reference
    count per array (a few per cent of the tick's CPU time, measured).

    meas : (12,) measured [pos NED, vel NED, roll, pitch, yaw, p, q, r]
    cmd, cst : command vector and cascade memory (``fahex_sitl.control.layout.C_*``, ``S_*``)
    dt : control period (s); mass, g : vehicle mass (kg) and gravity (m/s²)
    thr, gui, rp, yw : packed discrete controllers (:func:`pack_controller`)
    M, lb, ub, wv, wu, gamma, wset, ws, max_iter : allocation problem (``fahex_sitl.allocation.wls``), with M the
        effectiveness matrix times rotor health
    kt_eff : (6,) thrust coefficient times rotor health (N s²); 0 for a failed rotor
    scratch : (N_SCRATCH,) work array; out : (N_OUT,) per-tick outputs (``fahex_sitl.control.layout.O_*``)
    """
    f = cst[_S_F:_S_F + 6]
    if cmd[_C_ARMED] == 0.0 or cmd[_C_RESET_REF] != 0.0:
        _reset(meas, cmd, cst)
    if cmd[_C_ARMED] == 0.0:
        _disarmed(meas, f, wset, out)
        return
    reference_update(cmd, cst, dt)
    lo_t, hi_t = ss_limits(thr, 0)
    lo0, hi0 = ss_limits(rp, 0)
    lo1, hi1 = ss_limits(rp, 1)
    lo2, hi2 = ss_limits(yw, 0)
    dfz = _thrust(thr, cst, meas, scratch[CL.X_THR_E:CL.X_THR_E + 4], scratch[CL.X_THR_U:CL.X_THR_U + 4], lo_t, hi_t)
    fz_hover = hover_thrust(mass, g, meas[6], meas[7])
    ug, ugs = scratch[CL.X_GUI_U:CL.X_GUI_U + 4], scratch[CL.X_GUI_US:CL.X_GUI_US + 4]
    _guidance(gui, cst, meas, scratch[CL.X_GUI_E:CL.X_GUI_E + 4], ug, ugs, out)
    fx, fy, phi_c, theta_c, hold_guidance = _lateral(cmd, cst, ug, ugs, mass, g, dt)
    out[CL.O_ATT_REF], out[CL.O_ATT_REF + 1] = phi_c, theta_c
    ur, uy = scratch[CL.X_RP_U:CL.X_RP_U + 2], scratch[CL.X_YAW_U:CL.X_YAW_U + 1]
    _attitude(rp, cst, meas, phi_c, theta_c, scratch[CL.X_RP_E:CL.X_RP_E + 4], ur)
    _yaw(yw, cst, meas, scratch[CL.X_YAW_E:CL.X_YAW_E + 2], uy)
    v = scratch[CL.X_WRENCH:CL.X_WRENCH + 6]
    v[0], v[1], v[2] = fx, fy, fz_hover + dfz
    v[3], v[4], v[5] = _clip(ur[0], lo0, hi0), _clip(ur[1], lo1, hi1), _clip(uy[0], lo2, hi2)
    direct = int(cmd[_C_DIRECT])
    if direct != 0:
        _direct_force(direct, meas, cmd, cst, v)
        hold_guidance = hold_guidance or (direct & 1) != 0
    ach = scratch[CL.X_ACH:CL.X_ACH + 6]
    _allocate(M, lb, ub, wv, wu, gamma, kt_eff, wset, ws, max_iter, v, f, ach, out)
    out[CL.O_REF_POS], out[CL.O_REF_POS + 1], out[CL.O_REF_POS + 2] = (cst[_S_REF_POS], cst[_S_REF_POS + 1],
                                                                     cst[_S_REF_POS + 2])
    out[CL.O_REF_YAW] = cst[_S_REF_YAW]
    _advance_states(thr, gui, rp, yw, cst, direct, hold_guidance, fz_hover, ach, scratch, lo_t, hi_t, lo0, hi0, lo1,
                    hi1, lo2, hi2)
