"""The compiled tick: wind → sensors (and their faults) → cascade → allocation → motors → RK4 physics, one
loop.

:func:`run_ticks` advances ``n`` control ticks (each ``steps_per_tick`` physics steps) without returning to Python,
so the interpreter costs nothing per tick (docs/vehicle.md §6). It reads as ArduPilot's SIM_Aircraft: disturbances
and wind → forces → dynamics → time. Its ports are the groups of :mod:`fahex_sitl.sim.ports`, passed as plain
tuples, and flat arrays with the layouts of :mod:`fahex_sitl.sim.layout`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..allocation.wls import WlsWorkspace
from ..control import layout as CL
from ..control.cascade import cascade_tick
from ..model import layout as L
from ..model.dynamics import rk4_step
from ..model.rotation import quat_to_euler, tilt_angle
from ..model.sensors import N_MEAS, measure
from ..model.wind import gust_sum, turbulence_update
from . import layout as S

# Offsets of the named layouts, as integers the compiled code folds in (``model.layout``, ``sim.layout.LOG_INDEX``).
_Y_POS, _Y_VEL, _Y_Q, _Y_OMEGA = L.POS.start, L.VEL.start, L.QUAT.start, L.OMEGA.start
_Y_ROTOR, _Y_CABLE_Q = L.ROTOR.start, L.CABLE_Q.start
_D_FORCE, _D_TORQUE, _D_WIND = L.D_FORCE.start, L.D_TORQUE.start, L.D_WIND.start
_LOG = {name: sl.start for name, sl in S.LOG_INDEX.items()}
_R_T, _R_POS, _R_VEL, _R_EULER, _R_OMEGA = _LOG["t"], _LOG["pos"], _LOG["vel"], _LOG["euler"], _LOG["omega_b"]
_R_REF_POS, _R_REF_YAW, _R_ATT_REF = _LOG["ref_pos"], _LOG["ref_yaw"], _LOG["att_ref"]
_R_WRENCH_CMD, _R_WRENCH, _R_ROTOR = _LOG["wrench_cmd"], _LOG["wrench"], _LOG["rotor_speed"]
_R_N_SAT, _R_TENSION = _LOG["n_sat"], _LOG["tension"]
_R_DIST_FORCE, _R_DIST_TORQUE = _LOG["dist_force"], _LOG["dist_torque"]
_R_WIND, _R_CABLE_Q, _R_MEAS, _R_GUID = _LOG["wind"], _LOG["cable_q"], _LOG["meas"], _LOG["guidance_raw"]

__all__ = ["run_ticks", "garbage_value"]

_MIX0, _MIX1, _MIX2 = np.uint64(0x9E3779B97F4A7C15), np.uint64(0xBF58476D1CE4E5B9), np.uint64(0x94D049BB133111EB)
_W_MEAS, _W_HELD, _W_OUT, _W_DIST, _W_GUST, _W_CASCADE = S.W_MEAS, S.W_HELD, S.W_OUT, S.W_DIST, S.W_GUST, S.W_CASCADE


@njit(cache=True)
def _disturbance(t: float, table: np.ndarray, base: np.ndarray, d: np.ndarray) -> None:
    """``d ← base`` plus every disturbance row active at ``t``: (t_start, t_end, kind, axis, value)."""
    for i in range(L.N_DIST):
        d[i] = base[i]
    for k in range(table.shape[0]):
        if table[k, 0] <= t < table[k, 1]:
            off = _D_FORCE if table[k, 2] == S.DIST_FORCE else _D_TORQUE
            d[off + int(table[k, 3])] += table[k, 4]


@njit(cache=True)
def garbage_value(step: int, i: int) -> float:
    """The "garbage" sensor fault's nonsense for component ``i`` at physics step ``step``: uniform on [−10, 10),
    from a splitmix64 hash of (step, i). It depends on neither the sensor noise settings (the shipped vehicle's
    sigmas are 0) nor the loop's generator, so a fault does not change the noise of the rest of a seeded run."""
    z = np.uint64(step * 64 + i) + _MIX0
    z = (z ^ (z >> np.uint64(30))) * _MIX1
    z = (z ^ (z >> np.uint64(27))) * _MIX2
    z = z ^ (z >> np.uint64(31))
    return 20.0 * (float(z >> np.uint64(11)) / 9007199254740992.0) - 10.0


@njit(cache=True)
def _log_row(r: np.ndarray, t: float, y: np.ndarray, out: np.ndarray, diag: np.ndarray, d: np.ndarray,
             base: np.ndarray, meas: np.ndarray) -> None:
    """One row of the per-tick log, in the order of :data:`fahex_sitl.sim.layout.LOG_COLUMNS`."""
    r[_R_T] = t
    for i in range(3):
        r[_R_POS + i] = y[_Y_POS + i]
        r[_R_VEL + i] = y[_Y_VEL + i]
    r[_R_EULER], r[_R_EULER + 1], r[_R_EULER + 2] = quat_to_euler(y[_Y_Q], y[_Y_Q + 1], y[_Y_Q + 2], y[_Y_Q + 3])
    for i in range(3):
        r[_R_OMEGA + i] = y[_Y_OMEGA + i]
        r[_R_REF_POS + i] = out[CL.O_REF_POS + i]
    r[_R_REF_YAW] = out[CL.O_REF_YAW]
    r[_R_ATT_REF], r[_R_ATT_REF + 1] = out[CL.O_ATT_REF], out[CL.O_ATT_REF + 1]
    for i in range(6):
        r[_R_WRENCH_CMD + i] = out[CL.O_WRENCH + i]
        r[_R_WRENCH + i] = out[CL.O_ACHIEVED + i]
        r[_R_ROTOR + i] = y[_Y_ROTOR + i]
    r[_R_N_SAT] = out[CL.O_N_SAT]
    r[_R_TENSION] = diag[L.DG_TENSION]
    for i in range(3):
        r[_R_DIST_FORCE + i] = d[_D_FORCE + i]
        r[_R_DIST_TORQUE + i] = d[_D_TORQUE + i]
        r[_R_WIND + i] = base[_D_WIND + i]
        r[_R_CABLE_Q + i] = y[_Y_CABLE_Q + i]
    for i in range(N_MEAS):
        r[_R_MEAS + i] = meas[i]
    for i in range(4):
        r[_R_GUID + i] = out[CL.O_GUID + i]


# The tick loop stays one body: the wind, sensor, physics and statistics steps written as separate njit functions cost
# 4.5 % more CPU (measured on a 60 s flight, interleaved with this version; numba counts a reference for each array
# argument of a call).
@njit(cache=True)
def run_ticks(n: int, t: float, row0: int, log: np.ndarray, log_row: int, settings: np.ndarray, plant, wind, ctrl,
              alloc, work: np.ndarray, stats: np.ndarray, faults: np.ndarray) -> float:
    """Advance ``n`` control ticks from time ``t``; returns the new time.

    Parameters
    ----------
    n, t : ticks to run and the time they start at
    row0 : tick ``k`` uses row ``row0 + k`` of the noise blocks
    log, log_row : ``log`` (rows ≥ log_row + n, or 0 rows for no log) receives one row per tick from ``log_row``
    settings : (N_SETTINGS,) the run's scalars (``sim.layout.K_*``)
    plant, wind, ctrl, alloc : :class:`~fahex_sitl.sim.ports.PlantPorts`, :class:`~.ports.WindPorts`,
        :class:`~.ports.ControlPorts`, :class:`~.ports.AllocationPorts`, as plain tuples
    work : (N_WORK,) the per-tick arrays (``sim.layout.W_*``)
    stats : (N_STATS,) run statistics, accumulated (``sim.layout.ST_*``)
    faults : (N_FAULTS,) fault of each measurement group (``sim.layout.FAULT_*``)
    """
    # the ports are unpacked here, once per call: unpacking a tuple in the tick loop costs a reference count per array
    y, p, base, table, rk_work, diag = plant
    wind_mean, turb, gusts, turb_noise, sens_noise, sigma = wind
    cmd, cst, thr, gui, rp, yw = ctrl
    M, lb, ub, wv, wu, kt_eff, wset, ws_a, ws_b, ws_d, ws_r, ws_rhs, ws_p = alloc
    ws = WlsWorkspace(ws_a, ws_b, ws_d, ws_r, ws_rhs, ws_p)
    h = settings[S.K_H]
    steps = int(settings[S.K_STEPS])
    mass, g, gamma = settings[S.K_MASS], settings[S.K_G], settings[S.K_GAMMA]
    max_iter = int(settings[S.K_MAX_ITER])
    meas, held = work[_W_MEAS:_W_MEAS + N_MEAS], work[_W_HELD:_W_HELD + N_MEAS]
    out, d = work[_W_OUT:_W_OUT + CL.N_OUT], work[_W_DIST:_W_DIST + L.N_DIST]
    gust, scratch = work[_W_GUST:_W_GUST + 3], work[_W_CASCADE:_W_CASCADE + S.N_CASCADE_SCRATCH]
    omega = out[CL.O_OMEGA:CL.O_OMEGA + 6]
    dt = h * steps
    turb_sigma, turb_tc = settings[S.K_TURB_SIGMA], settings[S.K_TURB_TC]
    for k in range(n):
        # wind: mean + gusts + turbulence, held over the tick
        if turb_sigma > 0.0:
            turbulence_update(turb, turb_sigma, turb_tc, dt, turb_noise[row0 + k])
        gust_sum(t, gusts, gust)
        for i in range(3):
            base[_D_WIND + i] = wind_mean[i] + turb[i] + gust[i]
        # the measurement the cascade sees: each group as its fault says
        measure(y, sens_noise[row0 + k], sigma, meas)
        for grp in range(S.N_FAULTS):
            f = faults[grp]
            for i in range(3 * grp, 3 * grp + 3):
                if f == S.FAULT_OK or (f == S.FAULT_STUCK_XY and i % 3 == 2):   # STUCK_XY: z stays healthy
                    held[i] = meas[i]
                elif f == S.FAULT_STUCK or f == S.FAULT_STUCK_XY:
                    meas[i] = held[i]
                else:
                    meas[i] = garbage_value(int(round(t / h)), i)
        cascade_tick(meas, cmd, cst, dt, mass, g, thr, gui, rp, yw, M, lb, ub, wv, wu, gamma, kt_eff, wset, ws,
                     max_iter, scratch, out)
        # physics, with the rotor speed commands held over the tick
        for _ in range(steps):
            _disturbance(t, table, base, d)
            rk4_step(t, y, omega, d, p, 0, h, rk_work, diag)
            t += h
            if diag[0] < 0.0 and p[L.P_PAY_ON] != 0.0:
                stats[S.ST_SLACK_STEPS] += 1.0
            if diag[1] > stats[S.ST_TOUCHDOWN]:
                stats[S.ST_TOUCHDOWN] = diag[1]
        stats[S.ST_ON_GROUND] = diag[2]
        if out[CL.O_N_SAT] > 0.0:
            stats[S.ST_SAT_TICKS] += 1.0
        tilt = tilt_angle(y[6], y[7], y[8], y[9])
        if tilt > stats[S.ST_MAX_TILT]:
            stats[S.ST_MAX_TILT] = tilt
        ok = True
        for i in range(L.N_STATE):
            if not math.isfinite(y[i]):
                ok = False
        if not ok or abs(y[0]) > 1e6 or abs(y[1]) > 1e6 or abs(y[2]) > 1e6:   # non-finite, or beyond 1000 km
            stats[S.ST_DIVERGED] = 1.0
            return t
        if log.shape[0] > 0:
            _log_row(log[log_row + k], t, y, out, diag, d, base, meas)
    return t
