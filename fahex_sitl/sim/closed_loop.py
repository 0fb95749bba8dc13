"""The closed loop: a vehicle flying the cascade. :class:`ClosedLoop` owns every array the compiled tick
(:func:`fahex_sitl.sim.kernel.run_ticks`) reads and writes (state, memory, commands, logs) and is what the scenario
runner and the SITL daemon drive: set commands, ``advance(seconds)``, read the state."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from ..allocation.wls import apply_rotor_health, make_workspace, priority_weights
from ..control import layout as CL
from ..control.cascade import pack_controller
from ..model import layout as L
from ..model.dynamics import new_workspace
from ..model.params import WinchProfile, initial_state, pack_params
from ..model.geometry import effectiveness_matrix
from ..model.sensors import N_MEAS, sigma_of
from ..model.vehicle import VehicleConfig
from ..model.wind import WindConfig
from . import layout as S
from .kernel import run_ticks
from .options import EngineOptions
from .ports import AllocationPorts, ControlPorts, PlantPorts, WindPorts

if TYPE_CHECKING:  # pragma: no cover
    from ..control.artifact import ControllerArtifact

__all__ = ["ClosedLoop", "shipped_controllers"]

LOOPS = ("thrust", "guidance", "rollpitch", "yaw")


def shipped_controllers(vehicle: VehicleConfig, control_hz: float) -> dict[str, ControllerArtifact]:
    """The shipped controllers, validated against ``vehicle`` and the control period."""
    from ..control.artifact import load_cascade

    return load_cascade(vehicle_hash=vehicle.hash(), dt=1.0 / control_hz)


class ClosedLoop:
    """A vehicle flying the cascade: owns the state, the controller memory, commands, disturbances and logs.

    Parameters
    ----------
    vehicle : physical parameters
    controllers : the four artifacts, loaded by the caller (default: the shipped ones, validated against ``vehicle``)
    options : rates and cascade settings
    rng : seeded generator for sensor noise and turbulence
    payload, winch : attach the cable payload and its length profile
    wind : wind configuration
    state : initial state (default: at rest on the ground at the origin)
    log_capacity : rows of per-tick log to keep (0: no log)
    ground, time_constants, mass_scale, inertia_scale : the true plant (it may differ from the one the controllers
        and the allocation assume: Monte Carlo)
    """

    SENSOR_GROUPS = S.SENSOR_GROUPS
    #: Ticks of sensor noise and turbulence drawn from the generator at once. Each tick consumes one row whatever the
    #: size of the calls, so the noise sequence (hence a seeded run) does not depend on how a run is cut into calls,
    #: and a short call (the SITL advances 20 ms at a time) does not pay a generator call of its own.
    NOISE_BLOCK = 512

    def __init__(self, vehicle: VehicleConfig, controllers: dict[str, ControllerArtifact] | None = None,
                 options: EngineOptions = EngineOptions(), rng: np.random.Generator | None = None, *,
                 payload: bool = False, winch: WinchProfile | None = None, wind: WindConfig = WindConfig(),
                 state: np.ndarray | None = None, log_capacity: int = 0, ground: bool = True,
                 time_constants: np.ndarray | None = None, mass_scale: float = 1.0,
                 inertia_scale: np.ndarray | None = None):
        self.vehicle = vehicle
        self.options = options
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.dt = 1.0 / options.control_hz
        self.h = 1.0 / options.physics_hz
        self.steps = options.steps_per_tick
        self.controllers = controllers if controllers is not None else shipped_controllers(vehicle,
                                                                                           options.control_hz)
        self.packs = tuple(pack_controller(c.A, c.B, c.C, c.D, c.L, c.low, c.high)
                           for c in (self.controllers[n] for n in LOOPS))
        self.p = pack_params(vehicle, payload=payload, winch=winch, ground=ground, time_constants=time_constants)
        self.p[L.P_MASS] *= mass_scale
        if inertia_scale is not None:
            self.p[L.P_IXX:L.P_IZZ + 1] *= np.asarray(inertia_scale, dtype=float)
        self.y = initial_state() if state is None else np.array(state, dtype=float)
        self.t = 0.0
        self._init_allocation()
        self._init_commands()
        self._init_buffers(log_capacity)
        self.base = np.zeros(L.N_DIST)
        self.table = np.zeros((0, 5))
        self.set_wind(wind)
        self._apply_health()

    # ---- set-up --------------------------------------------------------------------------------------------------
    def _init_allocation(self) -> None:
        v, o = self.vehicle, self.options
        self.m_nominal = effectiveness_matrix(v)
        self.health = np.ones(6)
        self.lb = np.full(6, v.f_min)
        self.ub = np.full(6, v.f_max)
        self.wv = priority_weights(v.mass, v.inertia, o.priority)
        self.wu = np.ones(6)
        self.ws = make_workspace()
        self.wset = np.zeros(6, dtype=np.int8)

    def _init_commands(self) -> None:
        o = self.options
        self.cmd = np.zeros(CL.N_CMD)
        self.cst = np.zeros(CL.N_CSTATE)
        self.cmd[CL.C_POS:CL.C_POS + 3] = self.y[L.POS]
        self.cmd[CL.C_VMAX_H] = o.max_speed_h
        self.cmd[CL.C_VMAX_UP] = o.max_speed_up
        self.cmd[CL.C_VMAX_DN] = o.max_speed_down
        self.cmd[CL.C_AMAX] = o.max_accel
        self.cmd[CL.C_YAWRATE_MAX] = math.radians(o.max_yaw_rate_deg)
        self.cmd[CL.C_LATERAL] = {"force_first": 0.0, "paper": 1.0}[o.lateral_mode]
        self.cmd[CL.C_FLAT_LIMIT] = o.flat_limit
        self.cmd[CL.C_MAX_TILT] = math.radians(o.max_tilt_deg)
        self.cmd[CL.C_RESET_REF] = 1.0  # the reference starts where the vehicle is
        self.cmd[CL.C_TILT_TC] = o.tilt_time_constant
        self.cmd[CL.C_FLAT_SHARE] = o.flat_share

    def _init_buffers(self, log_capacity: int) -> None:
        v, o = self.vehicle, self.options
        self.sigma = sigma_of(v.sensors)
        self.settings = np.zeros(S.N_SETTINGS)
        self.settings[[S.K_H, S.K_STEPS, S.K_MASS, S.K_G, S.K_GAMMA, S.K_MAX_ITER]] = (
            self.h, self.steps, v.mass, v.gravity, o.gamma, o.max_iter)
        self.rk_work, self.diag = new_workspace()
        self.work = np.zeros(S.N_WORK)
        self.meas = self.work[S.W_MEAS:S.W_MEAS + N_MEAS]
        self._held = self.work[S.W_HELD:S.W_HELD + N_MEAS]
        self.out = self.work[S.W_OUT:S.W_OUT + CL.N_OUT]
        self.d = self.work[S.W_DIST:S.W_DIST + L.N_DIST]
        self.gust = self.work[S.W_GUST:S.W_GUST + 3]
        self.stats = np.zeros(S.N_STATS)
        self.faults = np.zeros(S.N_FAULTS)
        self.log = np.zeros((log_capacity, S.N_LOG))
        self.log_rows = 0
        self._sens = np.zeros((self.NOISE_BLOCK, N_MEAS))
        self._turb_noise = np.zeros((self.NOISE_BLOCK, 3))
        self._noise_row = self.NOISE_BLOCK   # drawn at the first tick
        self._args: tuple = ()

    # ---- configuration -------------------------------------------------------------------------------------------
    def _apply_health(self) -> None:
        self.M, self.lb_eff, self.ub_eff = apply_rotor_health(self.m_nominal, self.lb, self.ub, self.health,
                                                              self.health <= 0.0)
        self.kt_eff = self.vehicle.rotors.k_t * self.health
        self.p[L.P_ROTOR_MUL:L.P_ROTOR_MUL + 6] = self.health
        self._bind()

    def set_rotor_health(self, health: np.ndarray) -> None:
        """Thrust multipliers per rotor (1 healthy, 0 off), seen by the plant and by the allocation."""
        self.health = np.clip(np.asarray(health, dtype=float), 0.0, 1.0)
        self._apply_health()

    def set_sensor_fault(self, group: str, mode: str) -> None:
        """Corrupt a measurement group seen by the cascade: ``mode`` is ``"ok"``, ``"stuck"`` (frozen at its last
        healthy value), ``"stuck_xy"`` (horizontal part only) or ``"garbage"`` (nonsense); ``group`` one of
        :data:`SENSOR_GROUPS`."""
        self.faults[self.SENSOR_GROUPS.index(group)] = S.FAULT_MODES[mode]

    def set_wind(self, wind: WindConfig) -> None:
        self.wind = wind
        self.wind_mean = wind.mean_ned()
        self.gusts = np.array([[g.t_start, g.duration, *g.amplitude] for g in wind.gusts], dtype=float).reshape(-1, 5)
        self.turb = np.zeros(3)
        self.settings[S.K_TURB_SIGMA] = wind.turbulence
        self.settings[S.K_TURB_TC] = wind.turbulence_time
        if wind.turbulence > 0 and not self._turb_noise.any():
            self._noise_row = self.NOISE_BLOCK   # turbulence switched on: draw it from the next tick
        self._bind()

    def add_disturbance(self, t_start: float, t_end: float, kind: int, axis: int, value: float) -> None:
        """A force (NED, N; ``kind=DIST_FORCE``) or torque (body, N m; ``DIST_TORQUE``) on ``axis`` over
        ``[t_start, t_end)``."""
        self.table = np.vstack([self.table, [t_start, t_end, float(kind), float(axis), value]])
        self._bind()

    # ---- commands ------------------------------------------------------------------------------------------------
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

    # ---- running -------------------------------------------------------------------------------------------------
    def _refill_noise(self) -> None:
        b = self.NOISE_BLOCK
        self._sens = self.rng.standard_normal((b, N_MEAS)) if self.sigma.any() else np.zeros((b, N_MEAS))
        self._turb_noise = self.rng.standard_normal((b, 3)) if self.wind.turbulence > 0 else np.zeros((b, 3))
        self._noise_row = 0
        self._bind()

    def _bind(self) -> None:
        """Collect the kernel's ports (the arrays that stay the same from call to call), once: rebuilding them on
        every call would cost about as much as a control tick. Called again whenever one of those arrays is
        replaced (rotor health, wind, disturbances, new noise)."""
        if not hasattr(self, "M"):
            return          # during set-up: bound by _apply_health
        plant = PlantPorts(self.y, self.p, self.base, self.table, self.rk_work, self.diag)
        wind = WindPorts(self.wind_mean, self.turb, self.gusts, self._turb_noise, self._sens, self.sigma)
        ctrl = ControlPorts(self.cmd, self.cst, *self.packs)
        alloc = AllocationPorts(self.M, self.lb_eff, self.ub_eff, self.wv, self.wu, self.kt_eff, self.wset, *self.ws)
        self._args = (self.settings, tuple(plant), tuple(wind), tuple(ctrl), tuple(alloc), self.work, self.stats,
                      self.faults)

    def advance_ticks(self, n: int) -> None:
        """Run ``n`` control ticks."""
        n = int(n)
        if n <= 0:
            return
        log = self.log
        if log.shape[0] and self.log_rows + n > log.shape[0]:
            grow = max(n, log.shape[0])
            self.log = log = np.vstack([log, np.zeros((grow, S.N_LOG))])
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
            if self.stats[S.ST_DIVERGED]:   # diverged: the rest would not run either
                break

    def advance(self, seconds: float) -> None:
        """Run for ``seconds`` of simulated time (rounded to whole control ticks)."""
        self.advance_ticks(int(round(seconds / self.dt)))

    @property
    def diverged(self) -> bool:
        return bool(self.stats[S.ST_DIVERGED])

    def logged(self, name: str) -> np.ndarray:
        """A logged signal (rows × width) by column name (:data:`fahex_sitl.sim.layout.LOG_COLUMNS`)."""
        return self.log[: self.log_rows, S.LOG_INDEX[name]]
