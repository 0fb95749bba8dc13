"""Loop definitions (YAML) and the generalized plants P(s) of the paper's Eq. (11) / Fig. 4.

A loop definition names a sub-plant of the hover linearisation (states, inputs — which may be states of the full
model treated as inputs, as φ and θ are for the guidance loop of Eq. 14 — the tracked outputs y and their rates ẏ),
the weighting templates of Table 2 and the controller structure to synthesise. The shipped definitions, in
``fahex_sitl/data/loops/``, are the paper's four loops; a user changes a template and redesigns.

Generalized plant (Fig. 4), with ``G = [G₁; G₂]`` the plant from its inputs to (y, ẏ)::

    w = [r; d; n],  u          plant input  u_p = u + W_d d
    z₁ = W_e(s) (r − y − W_n n) measured tracking error, weighted
    z₂ = W_u u                 control effort, weighted
    ȳ  = [r − y − W_n n; ẏ]    what the controller measures

which is Eq. (11) row by row. The channels of Eq. (12) are r→z₁ (W_e S), d→z₁ (W_d S_d), n→z₁ (W_n S_n) and
r→z₂ (W_u K S).

Extension (``Wn_rate > 0``): noise ``n_v`` on the rate measurement, ``ȳ₂ = ẏ + W_nr n_v``, and a fifth channel
n_v→z₂ (W_u K_rate S). Eq. (11) measures ẏ without noise, which hands the optimiser an infinitely clean rate sensor:
nothing in the four channels bounds the rate gain, and the optimum drives it (and the fastest closed-loop poles) far
beyond what 20 ms motors and a 500 Hz controller tolerate. At high frequency the fifth channel bounds
``|K_rate| ≤ γ / (W_u W_nr)``. With ``Wn_rate = 0`` the plant is the paper's exactly.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..config import ConfigError, load_yaml, spec
from ..model.linearize import INPUT_NAMES, STATE_NAMES
from .lti import StateSpace

__all__ = ["TrackingTemplate", "LoopDefinition", "GeneralizedPlant", "Axis", "load_loop", "default_loops",
           "build_generalized_plant", "with_actuators", "split_axes", "PoleSpec", "RobustSpec", "assemble_axes", "LOOPS_DIR", "LOOP_ORDER"]

LOOPS_DIR = Path(__file__).resolve().parent.parent / "data" / "loops"
LOOP_ORDER = ("thrust", "guidance", "rollpitch", "yaw")


@dataclass(frozen=True)
class TrackingTemplate:
    """``W_e(s) = (s/M_s + ω_b) / (s + ω_b ε)`` (paper Sect. 3.1).

    ``M_s``: bound on the sensitivity peak; ``ω_b``: tracking bandwidth (rad/s); ``ε``: allowed steady-state error.
    """

    Ms: float = spec(unit="", min=1.0, min_exclusive=True)
    wb: float = spec(unit="rad/s", min=0.0, min_exclusive=True)
    eps: float = spec(unit="", min=0.0, min_exclusive=True, max=1.0, max_exclusive=True)

    def state_space(self) -> tuple[float, float, float, float]:
        """(a, b, c, d) of ``ẋ = a x + b e, z = c x + d e``."""
        a = -self.wb * self.eps
        return a, 1.0, self.wb * (1.0 - self.eps / self.Ms), 1.0 / self.Ms

    def __call__(self, s: complex | np.ndarray) -> complex | np.ndarray:
        return (s / self.Ms + self.wb) / (s + self.wb * self.eps)


@dataclass(frozen=True)
class ControllerStructure:
    """What to synthesise: a free state-space controller of ``order`` states."""

    order: int = spec(min=0, max=20)
    structure: str = spec("state_space", choices=("state_space",))
    decoupled: bool = spec(False, doc="one controller per independent axis of the plant (block diagonal), the "
                                      "order shared equally between the axes")


@dataclass(frozen=True)
class SynthesisOptions:
    """Non-smooth solver options (see :mod:`fahex_sitl.design.structured`)."""

    starts: int = spec(6, min=1, max=200)
    seed: int = spec(1, min=0)
    max_iter: int = spec(300, min=1)
    tol: float = spec(1e-6, min=0.0, min_exclusive=True)
    min_decay: float = spec(0.0, unit="1/s", min=0.0, doc="closed-loop spectral abscissa must stay below -min_decay")


@dataclass(frozen=True)
class PoleSpec:
    """A hard pole region (MATLAB ``TuningGoal.Poles``): Re λ ≤ −min_decay, ζ ≥ min_damping, |λ| ≤ max_frequency."""

    min_decay: float = spec(0.0, unit="1/s", min=0.0)
    min_damping: float = spec(0.0, unit="", min=0.0, max=1.0, max_exclusive=True)
    max_frequency: float | None = spec(None, unit="rad/s", min=0.0, min_exclusive=True)


ROBUST_PARAMETERS = ("m", "Ixx", "Iyy", "Izz", "tau")


@dataclass(frozen=True)
class RobustSpec:
    """Multi-model design over a box of relative parameter errors (the paper's ±20 % of Sect. 4.3).

    Every vertex of the box over the parameters that change this loop (the others are dropped), and ``samples``
    seeded random points inside it, must keep the closed loop, with the actuator lag, in ``poles``. ``tau`` scales
    the six rotor time constants together (a loop sees their common lag; six independent τ are the business of
    the cascade analysis, ``fahex-sitl analyze``).
    """

    box: float = spec(0.2, unit="", min=0.0, min_exclusive=True, max=1.0, max_exclusive=True,
                      doc="relative half-width of every parameter's range")
    parameters: tuple[str, ...] = spec(ROBUST_PARAMETERS, choices=ROBUST_PARAMETERS)
    samples: int = spec(8, min=0, max=1000, doc="random points of the box besides its vertices")
    seed: int = spec(0, min=0)
    poles: PoleSpec = field(default_factory=lambda: PoleSpec(0.6, 0.55))  # every model's region (the paper's sector)


@dataclass(frozen=True)
class OutputLimits:
    """Saturation of the controller outputs at runtime (same order as ``inputs``), in the loop's units."""

    low: tuple[float, ...] = spec()
    high: tuple[float, ...] = spec()


@dataclass(frozen=True)
class LoopDefinition:
    """One loop of the cascade (paper Sect. 3.2–3.3, Table 2)."""

    name: str = spec()
    states: tuple[str, ...] = spec(choices=STATE_NAMES, doc="sub-plant states (paper state names)")
    inputs: tuple[str, ...] = spec(choices=STATE_NAMES + INPUT_NAMES, doc="controller outputs = plant inputs")
    outputs: tuple[str, ...] = spec(choices=STATE_NAMES, doc="tracked outputs y")
    rates: tuple[str, ...] = spec(choices=STATE_NAMES, doc="their derivatives ẏ (measured)")
    We: tuple[TrackingTemplate, ...] = spec(doc="one tracking template per output")
    Wu: tuple[float, ...] = spec(min=0.0, min_exclusive=True, doc="one control weight per input")
    Wd: tuple[float, ...] = spec(min=0.0, min_exclusive=True, doc="one input-disturbance weight per input")
    Wn: float = spec(min=0.0, min_exclusive=True, doc="measurement-noise weight")
    controller: ControllerStructure = spec()
    description: str = spec("")
    Wn_rate: float = spec(0.0, min=0.0, doc="rate-measurement noise weight (0: the paper's P exactly)")
    synthesis: SynthesisOptions = field(default_factory=SynthesisOptions)
    limits: OutputLimits | None = spec(None)
    poles: PoleSpec | None = spec(None, doc="hard pole region of the nominal loop, with and without the actuator lag")
    robust: RobustSpec | None = spec(None, doc="multi-model pole constraints over a parameter box")

    def validate(self) -> None:
        ny, nu = len(self.outputs), len(self.inputs)
        if len(self.rates) != ny:
            raise ValueError(f"rates: need one rate per output ({ny}), got {len(self.rates)}")
        if len(self.We) != ny:
            raise ValueError(f"We: need one template per output ({ny}), got {len(self.We)}")
        for key, val in (("Wu", self.Wu), ("Wd", self.Wd)):
            if len(val) != nu:
                raise ValueError(f"{key}: need one weight per input ({nu}), got {len(val)}")
        for key, names in (("outputs", self.outputs), ("rates", self.rates)):
            for n in names:
                if n not in self.states:
                    raise ValueError(f"{key}: '{n}' is not one of the loop's states {list(self.states)}")
        for n in self.inputs:
            if n in self.states:
                raise ValueError(f"inputs: '{n}' is a state of this loop")
        if self.limits is not None and (len(self.limits.low) != nu or len(self.limits.high) != nu):
            raise ValueError(f"limits: need {nu} low and {nu} high values")

    # ------------------------------------------------------------------------------------------------------
    @property
    def measurement_names(self) -> tuple[str, ...]:
        """Controller input signal names: tracking errors ``e_<y>`` then rates."""
        return tuple(f"e_{y}" for y in self.outputs) + tuple(self.rates)

    @property
    def full_order(self) -> int:
        """Order of the full-order (Riccati) controller: plant states + one per tracking template."""
        return len(self.states) + len(self.outputs)


def load_loop(path: str | Path) -> LoopDefinition:
    """Read a loop definition YAML (raises :class:`~fahex_sitl.config.ConfigError`)."""
    return load_yaml(LoopDefinition, path)


def default_loops() -> dict[str, LoopDefinition]:
    """The paper's four loops as shipped, in cascade order."""
    return {name: load_loop(LOOPS_DIR / f"{name}.yaml") for name in LOOP_ORDER}


@dataclass(frozen=True)
class GeneralizedPlant:
    """P(s) with its partition and channel index sets.

    Inputs ``[r (ny), d (nu), n (ny), u (nu)]``, outputs ``[z₁ (ny), z₂ (nu), ȳ (2 ny)]``.
    """

    P: StateSpace
    loop: LoopDefinition
    plant: StateSpace  # G: inputs u_p, outputs [y; ẏ]
    n_meas: int
    n_ctrl: int
    channels: dict[str, tuple[tuple[int, ...], tuple[int, ...]]]

    @property
    def n_w(self) -> int:
        return self.P.nu - self.n_ctrl

    @property
    def n_z(self) -> int:
        return self.P.ny - self.n_meas


def _sub_plant(loop: LoopDefinition, a_full: np.ndarray, b_full: np.ndarray, source: str) -> StateSpace:
    si = [STATE_NAMES.index(s) for s in loop.states]
    # inputs: either wrench inputs (columns of B) or states of the full model treated as inputs (columns of A)
    cols = []
    for n in loop.inputs:
        cols.append(b_full[:, INPUT_NAMES.index(n)] if n in INPUT_NAMES else a_full[:, STATE_NAMES.index(n)])
    bcols = np.stack(cols, axis=1)
    a = a_full[np.ix_(si, si)]
    b = bcols[si, :]
    # the loop must be decoupled from the states it leaves out (up to numerical noise)
    others = [j for j in range(12) if j not in si and STATE_NAMES[j] not in loop.inputs]
    leak = np.max(np.abs(a_full[np.ix_(si, others)])) if others else 0.0
    if leak > 1e-6:
        raise ConfigError(source, "states", f"loop is coupled to states outside it (|A| = {leak:.3g})")
    c = np.zeros((2 * len(loop.outputs), len(si)))
    for i, n in enumerate(loop.outputs):
        c[i, loop.states.index(n)] = 1.0
    for i, n in enumerate(loop.rates):
        c[len(loop.outputs) + i, loop.states.index(n)] = 1.0
    # clean finite-difference noise so that structurally zero entries are exactly zero
    a = np.where(np.abs(a) < 1e-7, 0.0, a)
    b = np.where(np.abs(b) < 1e-9, 0.0, b)
    return StateSpace(a, b, c, np.zeros((c.shape[0], b.shape[1])))


def with_actuators(g: StateSpace, loop: LoopDefinition, tau: float) -> StateSpace:
    """The loop plant behind first-order actuators ``1 / (τ s + 1)`` on its wrench inputs (forces and torques;
    attitude references, as the guidance loop's φ and θ, pass straight). With equal rotor time constants the
    allocated wrench lags its command by exactly this: ``M diag(1/(τ s + 1)) M⁻¹ = 1/(τ s + 1)``."""
    lagged = [k for k, n in enumerate(loop.inputs) if n in INPUT_NAMES]
    if not lagged or tau <= 0.0:
        return g
    n, m, q = g.nx, g.nu, len(lagged)
    a = np.zeros((n + q, n + q))
    b = np.zeros((n + q, m))
    a[:n, :n] = g.A
    for j, k in enumerate(lagged):
        a[:n, n + j] = g.B[:, k]
        a[n + j, n + j] = -1.0 / tau
        b[n + j, k] = 1.0 / tau
    straight = [k for k in range(m) if k not in lagged]
    b[:n, straight] = g.B[:, straight]
    c = np.hstack([g.C, np.zeros((g.C.shape[0], q))])
    return StateSpace(a, b, c, g.D.copy())


def build_generalized_plant(loop: LoopDefinition, a_full: np.ndarray, b_full: np.ndarray,
                            source: str = "<loop>", actuator_tau: float | None = None) -> GeneralizedPlant:
    """P(s) of Eq. (11) for ``loop`` on the 12-state hover model ``(a_full, b_full)``.

    Parameters
    ----------
    loop : loop definition
    a_full, b_full : (12, 12), (12, 6) hover linearisation, paper state order (from
        :func:`fahex_sitl.model.linearize.linearize`)
    actuator_tau : float, optional
        Put first-order actuators of this time constant (s) before the wrench inputs (:func:`with_actuators`).
        None: the paper's P(s), without actuators.
    """
    g = _sub_plant(loop, a_full, b_full, source)
    if actuator_tau is not None:
        g = with_actuators(g, loop, actuator_tau)
    ny, nu, npx = len(loop.outputs), len(loop.inputs), g.nx
    cy, cv = g.C[:ny], g.C[ny:]
    nwe = ny  # one first-order state per tracking template
    nx = npx + nwe
    nv = ny if loop.Wn_rate > 0 else 0  # noise on the rate measurements (optional extension of Eq. 11)
    nw = ny + nu + ny + nv
    wd = np.diag(loop.Wd)
    wu = np.diag(loop.Wu)
    a = np.zeros((nx, nx))
    b = np.zeros((nx, nw + nu))
    c = np.zeros((ny + nu + 2 * ny, nx))
    d = np.zeros((ny + nu + 2 * ny, nw + nu))
    ir, id_, in_, iu = 0, ny, ny + nu, nw  # input column offsets
    oz1, oz2, oy1, oy2 = 0, ny, ny + nu, ny + nu + ny  # output row offsets
    # plant: x_p' = A x_p + B (u + Wd d)
    a[:npx, :npx] = g.A
    b[:npx, id_:id_ + nu] = g.B @ wd
    b[:npx, iu:iu + nu] = g.B
    # templates act on the measured error (Eq. 11, first row): e = r - y - Wn n;
    # x_w' = a x_w + b e;  z1 = c x_w + d e
    for i, tmpl in enumerate(loop.We):
        ta, tb, tc, td = tmpl.state_space()
        k = npx + i
        a[k, k] = ta
        a[k, :npx] = -tb * cy[i]
        b[k, ir + i] = tb
        b[k, in_ + i] = -tb * loop.Wn
        c[oz1 + i, k] = tc
        c[oz1 + i, :npx] = -td * cy[i]
        d[oz1 + i, ir + i] = td
        d[oz1 + i, in_ + i] = -td * loop.Wn
    # z2 = Wu u
    d[oz2:oz2 + nu, iu:iu + nu] = wu
    # ybar1 = r - y - Wn n ; ybar2 = y_dot
    c[oy1:oy1 + ny, :npx] = -cy
    d[oy1:oy1 + ny, ir:ir + ny] = np.eye(ny)
    d[oy1:oy1 + ny, in_:in_ + ny] = -loop.Wn * np.eye(ny)
    c[oy2:oy2 + ny, :npx] = cv
    inv = ny + nu + ny  # rate-noise input offset
    if nv:
        d[oy2:oy2 + ny, inv:inv + ny] = loop.Wn_rate * np.eye(ny)
    P = StateSpace(a, b, c, d)
    r_idx = tuple(range(ir, ir + ny))
    d_idx = tuple(range(id_, id_ + nu))
    n_idx = tuple(range(in_, in_ + ny))
    z1 = tuple(range(oz1, oz1 + ny))
    z2 = tuple(range(oz2, oz2 + nu))
    channels = {"r->z1": (r_idx, z1), "d->z1": (d_idx, z1), "n->z1": (n_idx, z1), "r->z2": (r_idx, z2)}
    if nv:
        channels["nv->z2"] = (tuple(range(inv, inv + ny)), z2)
    return GeneralizedPlant(P, loop, g, 2 * ny, nu, channels)



@dataclass(frozen=True)
class Axis:
    """One independent axis of a loop: its own loop definition and where its signals sit in the whole loop.

    ``outputs`` index ``loop.outputs`` (and the matching rates), ``inputs`` index ``loop.inputs``.
    """

    loop: LoopDefinition
    outputs: tuple[int, ...]
    inputs: tuple[int, ...]


def split_axes(loop: LoopDefinition, a_full: np.ndarray, b_full: np.ndarray, source: str = "<loop>") -> list[Axis]:
    """The independent axes of ``loop`` (connected components of its states and inputs), for a decoupled design.

    Two states are connected when one appears in the other's derivative, a state and an input when the input
    drives the state. Each component must hold at least one tracked output (with its rate) and one input; the
    weights of Eq. (11) are diagonal, so the generalized plant splits the same way and the H∞ criterion of the
    whole loop is the max of the axes' criteria (a block-diagonal controller is one point of the full structure:
    its γ can only be above or equal to the full structure's optimum, never below).

    Raises :class:`ConfigError` when the plant does not split or the order does not divide among the axes.
    """
    g = _sub_plant(loop, a_full, b_full, source)
    ns, ni = len(loop.states), len(loop.inputs)
    parent = list(range(ns + ni))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    def join(i: int, j: int) -> None:
        parent[find(i)] = find(j)

    for i in range(ns):
        for j in range(ns):
            if g.A[i, j] != 0.0:
                join(i, j)
        for k in range(ni):
            if g.B[i, k] != 0.0:
                join(i, ns + k)
    roots = []
    for y in loop.outputs:
        r = find(loop.states.index(y))
        if r not in roots:
            roots.append(r)
    axes = []
    for r in roots:
        outs = tuple(i for i, y in enumerate(loop.outputs) if find(loop.states.index(y)) == r)
        ins = tuple(k for k in range(ni) if find(ns + k) == r)
        states = tuple(s for i, s in enumerate(loop.states) if find(i) == r)
        for i in outs:
            if find(loop.states.index(loop.rates[i])) != r:
                raise ConfigError(source, "controller.decoupled", f"rate '{loop.rates[i]}' is not on the axis of "
                                                                   f"'{loop.outputs[i]}'")
        if not ins:
            raise ConfigError(source, "controller.decoupled", f"no input acts on the axis of "
                                                               f"{[loop.outputs[i] for i in outs]}")
        axes.append((outs, ins, states))
    covered = {s for _, _, st in axes for s in st}
    if len(covered) != ns or sum(len(i) for _, i, _ in axes) != ni:
        raise ConfigError(source, "controller.decoupled", "some states or inputs belong to no tracked output's axis")
    if len(axes) < 2:
        raise ConfigError(source, "controller.decoupled", "the plant does not split into independent axes")
    if loop.controller.order % len(axes):
        raise ConfigError(source, "controller.order", f"order {loop.controller.order} does not divide among "
                                                       f"{len(axes)} axes")
    order = loop.controller.order // len(axes)
    out = []
    for outs, ins, states in axes:
        sub = dataclasses.replace(
            loop, name=f"{loop.name}[{','.join(loop.outputs[i] for i in outs)}]", states=states,
            inputs=tuple(loop.inputs[k] for k in ins), outputs=tuple(loop.outputs[i] for i in outs),
            rates=tuple(loop.rates[i] for i in outs), We=tuple(loop.We[i] for i in outs),
            Wu=tuple(loop.Wu[k] for k in ins), Wd=tuple(loop.Wd[k] for k in ins),
            controller=dataclasses.replace(loop.controller, order=order, decoupled=False), limits=None)
        out.append(Axis(sub, outs, ins))
    return out


def assemble_axes(loop: LoopDefinition, axes: list[Axis], controllers: list[StateSpace]) -> StateSpace:
    """The block-diagonal controller of the whole loop from one controller per axis (signals in loop order:
    inputs ``[e_y…; ẏ…]``, outputs ``loop.inputs``)."""
    ny, nu = len(loop.outputs), len(loop.inputs)
    n = sum(k.nx for k in controllers)
    A = np.zeros((n, n))
    B = np.zeros((n, 2 * ny))
    C = np.zeros((nu, n))
    D = np.zeros((nu, 2 * ny))
    o = 0
    for ax, k in zip(axes, controllers):
        meas = list(ax.outputs) + [ny + i for i in ax.outputs]
        st = slice(o, o + k.nx)
        A[st, st] = k.A
        B[st, meas] = k.B
        C[np.ix_(list(ax.inputs), range(o, o + k.nx))] = k.C
        D[np.ix_(list(ax.inputs), meas)] = k.D
        o += k.nx
    return StateSpace(A, B, C, D)
