"""The closed-loop engine: sensors → cascade → allocation → motors → RK4 physics, compiled as one loop.

``run_ticks`` advances ``n`` control ticks (each ``steps_per_tick`` physics steps) without returning to Python, so
the interpreter costs nothing per tick (DESIGN.md §6). :class:`ClosedLoop` owns every array (state, memory,
commands, logs) and is what the scenario runner and the SITL daemon drive: set commands, ``advance(seconds)``,
read the state. The tick reads as ArduPilot's SIM_Aircraft: disturbances and wind → forces → dynamics → time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..allocation.wls import (DEFAULT_GAMMA, DEFAULT_MAX_ITER, DEFAULT_PRIORITY, WlsWorkspace, make_workspace,
                              priority_weights)
from ..control import layout as CL
from ..control.artifact import ControllerArtifact, load_cascade
from ..control.cascade import cascade_tick, pack_controller
from ..model import layout as L
from ..model.dynamics import new_workspace, rk4_step
from ..model.geometry import effectiveness_matrix
from ..model.params import WinchProfile, initial_state, pack_params
from ..model.rotation import quat_to_euler, tilt_angle
from ..model.sensors import N_MEAS, measure
from ..model.vehicle import VehicleConfig
from ..model.wind import WindConfig, gust_sum, turbulence_update

__all__ = ["run_ticks", "ClosedLoop", "EngineOptions", "LOG_COLUMNS", "DIST_FORCE", "DIST_TORQUE"]

DIST_FORCE, DIST_TORQUE = 0, 1

#: Columns of the per-tick log (one row per control tick).
LOG_COLUMNS = (
    ("t", 1), ("pos", 3), ("vel", 3), ("euler", 3), ("omega_b", 3), ("ref_pos", 3), ("ref_yaw", 1),
    ("att_ref", 2), ("wrench_cmd", 6), ("wrench", 6), ("rotor_speed", 6), ("n_sat", 1), ("tension", 1),
    ("dist_force", 3), ("dist_torque", 3), ("wind", 3), ("cable_q", 3), ("meas", N_MEAS), ("guidance_raw", 4),
)
_LOG_INDEX = {}
_o = 0
for _n, _k in LOG_COLUMNS:
    _LOG_INDEX[_n] = slice(_o, _o + _k)
    _o += _k
N_LOG = _o


@njit(cache=True)
def _disturbance(t: float, table: np.ndarray, base: np.ndarray, d: np.ndarray) -> None:
    """``d ← base`` plus every disturbance row active at ``t``: (t_start, t_end, kind, axis, value)."""
    for i in range(9):
        d[i] = base[i]
    for k in range(table.shape[0]):
        if table[k, 0] <= t < table[k, 1]:
            off = 0 if table[k, 2] == 0.0 else 3
            d[off + int(table[k, 3])] += table[k, 4]


_MIX0, _MIX1, _MIX2 = np.uint64(0x9E3779B97F4A7C15), np.uint64(0xBF58476D1CE4E5B9), np.uint64(0x94D049BB133111EB)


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
def run_ticks(n: int, t: float, row0: int, log: np.ndarray, log_row: int, y: np.ndarray, p: np.ndarray, h: float,
              steps: int, base: np.ndarray, table: np.ndarray, gusts: np.ndarray, wind_mean: np.ndarray,
              turb: np.ndarray, turb_sigma: float, turb_tc: float, turb_noise: np.ndarray,
              sens_noise: np.ndarray, sigma: np.ndarray,
              cmd: np.ndarray, cst: np.ndarray, mass: float, g: float,
              thr: np.ndarray, gui: np.ndarray, rp: np.ndarray, yw: np.ndarray,
              M: np.ndarray, lb: np.ndarray, ub: np.ndarray, wv: np.ndarray, wu: np.ndarray, gamma: float,
              kt_eff: np.ndarray, wset: np.ndarray, ws_a: np.ndarray, ws_b: np.ndarray, ws_d: np.ndarray,
              ws_r: np.ndarray, ws_rhs: np.ndarray, ws_p: np.ndarray, max_iter: int,
              work: np.ndarray, diag: np.ndarray, meas: np.ndarray, scratch: np.ndarray, out: np.ndarray,
              d: np.ndarray, gust: np.ndarray, stats: np.ndarray, faults: np.ndarray, held: np.ndarray) -> float:
    """Advance ``n`` control ticks from time ``t``; returns the new time.

    Tick ``k`` uses row ``row0 + k`` of the noise blocks ``turb_noise`` and ``sens_noise``. The arguments after
    ``log_row`` are the loop's own arrays and settings, the same on every call (:meth:`ClosedLoop.advance_ticks`
    binds them once).

    ``stats`` accumulates: [0] ticks with a saturated rotor, [1] max tilt (rad), [2] slack-cable steps,
    [3] max touchdown speed (m/s), [4] on-ground flag of the last step, [5] diverged (non-finite state).
    ``log`` (rows ≥ log_row + n, or 0 rows for no log) receives one row per tick.
    ``faults`` (4,) is the state of the four measurement groups (position, velocity, attitude, rates): 0 healthy,
    1 stuck (the last healthy value, kept in ``held`` (12,)), 2 garbage (uniform nonsense on ±10 units,
    :func:`garbage_value`), 3 stuck
    in x and y only (a lost GPS: the altitude still comes from the barometer).
    The allocation workspace comes as its six arrays (``ws_*``, :class:`~fahex_sitl.allocation.wls.WlsWorkspace`
    order) and is reassembled here: typing a named tuple argument costs the caller several µs per call.
    """
    ws = WlsWorkspace(ws_a, ws_b, ws_d, ws_r, ws_rhs, ws_p)
    dt = h * steps
    for k in range(n):
        # wind: mean + gusts + turbulence, held over the tick
        if turb_sigma > 0.0:
            turbulence_update(turb, turb_sigma, turb_tc, dt, turb_noise[row0 + k])
        gust_sum(t, gusts, gust)
        for i in range(3):
            base[6 + i] = wind_mean[i] + turb[i] + gust[i]
        measure(y, sens_noise[row0 + k], sigma, meas)
        for grp in range(4):
            f = faults[grp]
            for i in range(3 * grp, 3 * grp + 3):
                if f == 0.0 or (f == 3.0 and i % 3 == 2):  # healthy (3: only the horizontal part is stuck)
                    held[i] = meas[i]
                elif f == 1.0 or f == 3.0:
                    meas[i] = held[i]
                else:
                    meas[i] = garbage_value(int(round(t / h)), i)
        cascade_tick(meas, cmd, cst, dt, mass, g, thr, gui, rp, yw, M, lb, ub, wv, wu, gamma, kt_eff, wset, ws,
                     max_iter, scratch, out)
        omega = out[0:6]
        for j in range(steps):
            _disturbance(t, table, base, d)
            rk4_step(t, y, omega, d, p, 0, h, work, diag)
            t += h
            if diag[0] < 0.0 and p[L.P_PAY_ON] != 0.0:
                stats[2] += 1.0
            if diag[1] > stats[3]:
                stats[3] = diag[1]
        stats[4] = diag[2]
        if out[CL.O_N_SAT] > 0.0:
            stats[0] += 1.0
        qw, qx, qy = y[6], y[7], y[8]
        qz = y[9]
        tilt = tilt_angle(qw, qx, qy, qz)
        if tilt > stats[1]:
            stats[1] = tilt
        ok = True
        for i in range(25):
            if not math.isfinite(y[i]):
                ok = False
        if not ok or abs(y[0]) > 1e6 or abs(y[1]) > 1e6 or abs(y[2]) > 1e6:
            stats[5] = 1.0
            return t
        if log.shape[0] > 0:
            r = log[log_row + k]
            c = 0
            r[c] = t
            c += 1
            for i in range(6):
                r[c + i] = y[i]
            c += 6
            r[c], r[c + 1], r[c + 2] = quat_to_euler(qw, qx, qy, qz)
            c += 3
            for i in range(3):
                r[c + i] = y[10 + i]
            c += 3
            for i in range(3):
                r[c + i] = out[CL.O_REF_POS + i]
            c += 3
            r[c] = out[CL.O_REF_YAW]
            c += 1
            r[c], r[c + 1] = out[CL.O_ATT_REF], out[CL.O_ATT_REF + 1]
            c += 2
            for i in range(6):
                r[c + i] = out[CL.O_WRENCH + i]
                r[c + 6 + i] = out[CL.O_ACHIEVED + i]
                r[c + 12 + i] = y[13 + i]
            c += 18
            r[c] = out[CL.O_N_SAT]
            r[c + 1] = diag[0]
            c += 2
            for i in range(6):
                r[c + i] = d[i]
            c += 6
            for i in range(3):
                r[c + i] = base[6 + i]
                r[c + 3 + i] = y[19 + i]
            c += 6
            for i in range(N_MEAS):
                r[c + i] = meas[i]
            c += N_MEAS
            for i in range(4):
                r[c + i] = out[CL.O_GUID + i]
    return t



@dataclass(frozen=True)
class EngineOptions:
    """Rates and cascade settings of a closed-loop run."""

    physics_hz: float = 1000.0
    control_hz: float = 500.0
    lateral_mode: str = "force_first"     # or "paper"
    flat_limit: float = 1.0               # N, lateral force before banking (hover set is 1.19 N in any direction)
    tilt_time_constant: float = 0.5       # s, low-pass on the tilt that carries the lateral excess
    flat_share: float = 0.7               # share of flat_limit kept by the force when banking
    max_tilt_deg: float = 30.0
    max_speed_h: float = 5.0
    max_speed_up: float = 2.0
    max_speed_down: float = 1.0
    max_accel: float = 1.0               # m/s^2: m a stays inside the lateral force, so manoeuvres fly level
    max_yaw_rate_deg: float = 60.0
    priority: tuple[float, ...] = DEFAULT_PRIORITY
    gamma: float = DEFAULT_GAMMA
    max_iter: int = DEFAULT_MAX_ITER

    @property
    def steps_per_tick(self) -> int:
        n = self.physics_hz / self.control_hz
        if abs(n - round(n)) > 1e-9 or round(n) < 1:
            raise ValueError(f"control rate {self.control_hz} Hz must divide the physics rate {self.physics_hz} Hz")
        return int(round(n))


class ClosedLoop:
    """A vehicle flying the cascade: owns the state, the controller memory, commands, disturbances and logs.

    Parameters
    ----------
    vehicle : physical parameters
    controllers : the four artifacts (default: the shipped ones, validated against ``vehicle``)
    options : rates and cascade settings
    rng : seeded generator for sensor noise and turbulence
    payload, winch : attach the cable payload and its length profile
    wind : wind configuration
    state : initial state (default: at rest on the ground at the origin)
    log_capacity : rows of per-tick log to keep (0: no log)
    """

    def __init__(self, vehicle: VehicleConfig, controllers: dict[str, ControllerArtifact] | None = None,
                 options: EngineOptions = EngineOptions(), rng: np.random.Generator | None = None, *,
                 payload: bool = False, winch: WinchProfile | None = None, wind: WindConfig = WindConfig(),
                 state: np.ndarray | None = None, log_capacity: int = 0, ground: bool = True,
                 time_constants: np.ndarray | None = None, mass_scale: float = 1.0,
                 inertia_scale: np.ndarray | None = None):
        self.vehicle = vehicle
        self.options = options
        self.rng = rng if rng is not None else np.random.default_rng(0)
        dt = 1.0 / options.control_hz
        self.controllers = controllers if controllers is not None else load_cascade(
            vehicle_hash=vehicle.hash(), dt=dt)
        self.h = 1.0 / options.physics_hz
        self.steps = options.steps_per_tick
        self.dt = dt
        self.p = pack_params(vehicle, payload=payload, winch=winch, ground=ground, time_constants=time_constants)
        # the "true" plant may differ from the one the controllers and the allocation assume (Monte Carlo)
        self.p[L.P_MASS] *= mass_scale
        if inertia_scale is not None:
            self.p[L.P_IXX:L.P_IZZ + 1] *= np.asarray(inertia_scale, dtype=float)
        self.y = initial_state() if state is None else np.array(state, dtype=float)
        self.t = 0.0
        self.packs = tuple(pack_controller(c.A, c.B, c.C, c.D, c.L, c.low, c.high)
                           for c in (self.controllers[n] for n in ("thrust", "guidance", "rollpitch", "yaw")))
        # allocation problem
        self.m_nominal = effectiveness_matrix(vehicle)
        self.health = np.ones(6)
        self.lb = np.full(6, vehicle.f_min)
        self.ub = np.full(6, vehicle.f_max)
        self.wv = priority_weights(vehicle.mass, vehicle.inertia, options.priority)
        self.wu = np.ones(6)
        self.ws = make_workspace()
        self.wset = np.zeros(6, dtype=np.int8)
        self._apply_health()
        # commands and memory
        self.cmd = np.zeros(CL.N_CMD)
        self.cst = np.zeros(CL.N_CSTATE)
        self.cmd[CL.C_POS:CL.C_POS + 3] = self.y[L.POS]
        self.cmd[CL.C_VMAX_H] = options.max_speed_h
        self.cmd[CL.C_VMAX_UP] = options.max_speed_up
        self.cmd[CL.C_VMAX_DN] = options.max_speed_down
        self.cmd[CL.C_AMAX] = options.max_accel
        self.cmd[CL.C_YAWRATE_MAX] = math.radians(options.max_yaw_rate_deg)
        self.cmd[CL.C_LATERAL] = {"force_first": 0.0, "paper": 1.0}[options.lateral_mode]
        self.cmd[CL.C_FLAT_LIMIT] = options.flat_limit
        self.cmd[CL.C_MAX_TILT] = math.radians(options.max_tilt_deg)
        self.cmd[CL.C_RESET_REF] = 1.0  # the reference starts where the vehicle is
        self.cmd[CL.C_TILT_TC] = options.tilt_time_constant
        self.cmd[CL.C_FLAT_SHARE] = options.flat_share
        # disturbances, wind, sensors
        self.base = np.zeros(L.N_DIST)
        self.table = np.zeros((0, 5))
        self.set_wind(wind)
        s = vehicle.sensors
        self.sigma = np.array([s.pos_noise, s.vel_noise, s.att_noise, s.rate_noise])
        # work arrays
        self.work, self.diag = new_workspace()
        self.meas = np.zeros(N_MEAS)
        self.scratch = np.zeros(64)
        self.out = np.zeros(CL.N_OUT)
        self.d = np.zeros(L.N_DIST)
        self.gust = np.zeros(3)
        self.stats = np.zeros(6)
        self.faults = np.zeros(4)
        self._held = np.zeros(N_MEAS)
        self.log = np.zeros((log_capacity, N_LOG))
        self.log_rows = 0
        self._noise_row = self.NOISE_BLOCK   # drawn at the first tick (which also binds the kernel's arguments)
        self._args: tuple = ()

    # ---- configuration -------------------------------------------------------------------------------------------
    def _apply_health(self) -> None:
        self.M = np.ascontiguousarray(self.m_nominal * self.health[None, :])
        self.kt_eff = self.vehicle.rotors.k_t * self.health
        self.p[L.P_ROTOR_MUL:L.P_ROTOR_MUL + 6] = self.health
        self.ub_eff = np.where(self.health > 0, self.ub, 0.0)
        self.lb_eff = np.minimum(self.lb, self.ub_eff)
        self._bind()

    def set_rotor_health(self, health: np.ndarray) -> None:
        """Thrust multipliers per rotor (1 healthy, 0 off), seen by the plant and by the allocation."""
        self.health = np.clip(np.asarray(health, dtype=float), 0.0, 1.0)
        self._apply_health()

    SENSOR_GROUPS = ("position", "velocity", "attitude", "rates")

    def set_sensor_fault(self, group: str, mode: str) -> None:
        """Corrupt a measurement group seen by the cascade: ``mode`` is ``"ok"``, ``"stuck"`` (frozen at its last
        healthy value), ``"stuck_xy"`` (horizontal part only) or ``"garbage"`` (nonsense); ``group`` one of
        :data:`SENSOR_GROUPS`."""
        self.faults[self.SENSOR_GROUPS.index(group)] = {"ok": 0.0, "stuck": 1.0, "garbage": 2.0, "stuck_xy": 3.0}[mode]

    def set_wind(self, wind: WindConfig) -> None:
        self.wind = wind
        self.wind_mean = wind.mean_ned()
        self.gusts = np.array([[g.t_start, g.duration, *g.amplitude] for g in wind.gusts], dtype=float).reshape(-1, 5)
        self.turb = np.zeros(3)
        if wind.turbulence > 0 and hasattr(self, "_turb_noise") and not self._turb_noise.any():
            self._noise_row = self.NOISE_BLOCK   # turbulence switched on: draw it from the next tick
        self._bind()

    def add_disturbance(self, t_start: float, t_end: float, kind: int, axis: int, value: float) -> None:
        """A force (NED, N; ``kind=DIST_FORCE``) or torque (body, N m; ``DIST_TORQUE``) on ``axis`` over
        ``[t_start, t_end)``."""
        self.table = np.vstack([self.table, [t_start, t_end, float(kind), float(axis), value]])
        self._bind()

    # ---- commands ----------------------------------------------------------------------------------------------------
    def arm(self, armed: bool = True) -> None:
        """Arm (motors run, the reference starts at the current state) or disarm (motors stop)."""
        if armed and not self.armed:
            self.cmd[CL.C_RESET_REF] = 1.0
        self.cmd[CL.C_ARMED] = 1.0 if armed else 0.0

    @property
    def armed(self) -> bool:
        return self.cmd[CL.C_ARMED] != 0.0

    def goto(self, pos_ned, yaw: float | None = None) -> None:
        """Fly to a position (NED, m) and optionally a heading (rad)."""
        self.cmd[CL.C_POS:CL.C_POS + 3] = pos_ned
        self.cmd[CL.C_MODE_XY] = 0.0
        self.cmd[CL.C_MODE_Z] = 0.0
        if yaw is not None:
            self.cmd[CL.C_YAW] = yaw
            self.cmd[CL.C_MODE_YAW] = 0.0

    def attitude(self, roll: float | None, pitch: float | None = None) -> None:
        """Hold roll and pitch (rad) independently of the position loop; ``None`` gives them back to guidance."""
        if roll is None:
            self.cmd[CL.C_ATT_OVR] = 0.0
        else:
            self.cmd[CL.C_ATT_OVR] = 1.0
            self.cmd[CL.C_ROLL] = roll
            self.cmd[CL.C_PITCH] = pitch or 0.0

    def set_speed_limit(self, horizontal: float | None = None) -> None:
        if horizontal is not None:
            self.cmd[CL.C_VMAX_H] = horizontal

    # ---- running -------------------------------------------------------------------------------------------------------
    #: Ticks of sensor noise and turbulence drawn from the generator at once. Each tick consumes one row whatever the
    #: size of the calls, so the noise sequence (hence a seeded run) does not depend on how a run is cut into calls,
    #: and a short call (the SITL advances 20 ms at a time) does not pay a generator call of its own.
    NOISE_BLOCK = 512

    def _refill_noise(self) -> None:
        b = self.NOISE_BLOCK
        self._sens = self.rng.standard_normal((b, N_MEAS)) if self.sigma.any() else np.zeros((b, N_MEAS))
        self._turb_noise = self.rng.standard_normal((b, 3)) if self.wind.turbulence > 0 else np.zeros((b, 3))
        self._noise_row = 0
        self._bind()

    def _bind(self) -> None:
        """Collect the arguments of :func:`run_ticks` that stay the same from call to call (the loop's arrays and
        settings), once: rebuilding the tuple of ~45 arguments on every call cost about as much as a control tick.
        Called again whenever one of those arrays is replaced (rotor health, wind, disturbances, new noise)."""
        if not hasattr(self, "_sens"):
            return          # before the first noise block: bound by _refill_noise
        o = self.options
        self._args = (self.y, self.p, self.h, self.steps, self.base, self.table, self.gusts, self.wind_mean,
                      self.turb, self.wind.turbulence, self.wind.turbulence_time, self._turb_noise, self._sens, self.sigma,
                      self.cmd, self.cst, self.vehicle.mass, self.vehicle.gravity, *self.packs, self.M,
                      self.lb_eff, self.ub_eff, self.wv, self.wu, o.gamma, self.kt_eff, self.wset, *self.ws,
                      o.max_iter, self.work, self.diag, self.meas, self.scratch, self.out, self.d, self.gust,
                      self.stats, self.faults, self._held)

    def advance_ticks(self, n: int) -> None:
        """Run ``n`` control ticks."""
        n = int(n)
        if n <= 0:
            return
        log = self.log
        if log.shape[0] and self.log_rows + n > log.shape[0]:
            grow = max(n, log.shape[0])
            self.log = log = np.vstack([log, np.zeros((grow, N_LOG))])
        args = self._args
        while n > 0:
            i = self._noise_row
            if i >= self.NOISE_BLOCK:
                self._refill_noise()
                args = self._args
                i = 0
            k = min(n, self.NOISE_BLOCK - i)
            self.t = run_ticks(k, self.t, i, log, self.log_rows, *args)
            self._noise_row = i + k
            n -= k
            if log.shape[0]:
                self.log_rows += k
            if self.stats[5]:   # diverged: the rest would not run either
                break

    def advance(self, seconds: float) -> None:
        """Run for ``seconds`` of simulated time (rounded to whole control ticks)."""
        self.advance_ticks(int(round(seconds / self.dt)))

    @property
    def diverged(self) -> bool:
        return bool(self.stats[5])

    def logged(self, name: str) -> np.ndarray:
        """A logged signal (rows × width) by column name (:data:`LOG_COLUMNS`)."""
        return self.log[: self.log_rows, _LOG_INDEX[name]]
