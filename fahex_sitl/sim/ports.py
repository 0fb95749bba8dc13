"""The compiled tick kernel's ports: the arrays :func:`fahex_sitl.sim.kernel.run_ticks` reads and writes, grouped
by who owns them. Each group is a named tuple here, for the Python side; the kernel receives it as a plain tuple
(``tuple(ports)``: numba types a plain tuple of arrays in its fast path, a named one costs several µs per call) and
unpacks it in this field order.

The flat arrays inside have named layouts: :mod:`fahex_sitl.sim.layout` (settings, work buffer, statistics,
faults), :mod:`fahex_sitl.control.layout` (commands, cascade memory, outputs) and :mod:`fahex_sitl.model.layout`
(state, parameters, disturbances).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["PlantPorts", "WindPorts", "ControlPorts", "AllocationPorts"]


class PlantPorts(NamedTuple):
    """The simulated vehicle and what pushes it."""

    y: np.ndarray          # (N_STATE,) state, ``model.layout``
    p: np.ndarray          # (N_P,) parameters of the true plant, ``model.layout.P_*``
    base: np.ndarray       # (N_DIST,) constant disturbance + this tick's wind
    table: np.ndarray      # (k, 5) scheduled disturbances: t_start, t_end, kind, axis, value
    rk_work: np.ndarray    # (5, N_STATE) RK4 scratch
    diag: np.ndarray       # (N_DIAG,) last step's diagnostics (cable tension, touchdown speed, on ground)


class WindPorts(NamedTuple):
    """Wind and the pre-drawn noise blocks (one row per control tick)."""

    wind_mean: np.ndarray   # (3,) NED, m/s
    turb: np.ndarray        # (3,) turbulence state, m/s
    gusts: np.ndarray       # (k, 5) t_start, duration, amplitude NED
    turb_noise: np.ndarray  # (NOISE_BLOCK, 3) standard normal
    sens_noise: np.ndarray  # (NOISE_BLOCK, N_MEAS) standard normal
    sigma: np.ndarray       # (4,) sensor noise of the position, velocity, attitude and rate groups


class ControlPorts(NamedTuple):
    """The cascade's command vector, its memory and its four packed controllers (``control.cascade``)."""

    cmd: np.ndarray         # (N_CMD,) ``control.layout.C_*``
    cst: np.ndarray         # (N_CSTATE,) ``control.layout.S_*``
    thrust: np.ndarray
    guidance: np.ndarray
    rollpitch: np.ndarray
    yaw: np.ndarray


class AllocationPorts(NamedTuple):
    """The allocation problem with the rotor health applied, and the WLS solver's state and workspace."""

    M: np.ndarray           # (6, 6) effectiveness times health
    lb: np.ndarray          # (6,) thrust bounds (N); a failed rotor has lb == ub == 0
    ub: np.ndarray
    wv: np.ndarray          # (6,) wrench weights
    wu: np.ndarray          # (6,) thrust weights
    kt_eff: np.ndarray      # (6,) thrust coefficient times health (N s^2)
    wset: np.ndarray        # (6,) int8 working set (warm start)
    ws_A: np.ndarray        # the six arrays of allocation.wls.WlsWorkspace, in its order
    ws_b: np.ndarray
    ws_d: np.ndarray
    ws_R: np.ndarray
    ws_rhs: np.ndarray
    ws_p: np.ndarray
