"""Normalized real parametric uncertainty pulled out as a linear fractional transformation (paper Sect. 4.3, Fig. 10).

Each uncertain parameter is ``Y = (1 + K δ) Y⁰`` with ``δ ∈ [−1, 1]`` (paper Eq. 17). A parameter enters the model
as a gain ``c`` on a signal, either directly (``c = c⁰ (1 + K δ)``) or inverted (``c = c⁰ / (1 + K δ)``, as 1/m,
1/I and 1/τ do). The inverse is an exact rank-one LFT of δ::

    c⁰ / (1 + K δ) = c⁰ (1 − K δ / (1 + K δ)):   z = ℓ − K w,  w = δ z,  c ℓ = c⁰ (ℓ − K w),

and the direct one is ``z = ℓ, w = δ z, c ℓ = c⁰ (ℓ + K w)``. A parameter acting on r signals at once (1/m on the
three body forces) is a repeated block ``δ I_r``. Collecting all gains gives the interconnection ``N(s)`` with
inputs ``[w_Δ; w]``, outputs ``[z_Δ; z]`` and ``Δ = diag(δ_i I_{r_i})``; the perturbed model is the upper LFT
``F_u(N, Δ)`` — exact for every δ, not a first-order approximation (tests compare it with the model rebuilt from the
perturbed parameters).

Models built here (continuous time, at hover, with the *continuous* controllers ``Ac, Bc, Cc, Dc`` of the artifacts):

* :func:`cascade_lft` — the whole cascade (12 rigid-body states, six first-order rotor-thrust lags through the
  effectiveness matrix, the four controllers), uncertain m, I_xx, I_yy, I_zz, τ₁…τ₆ (10 parameters, Δ of size 12).
* :func:`thrust_lft` — the thrust loop alone (z, v_z, six rotor lags, the W_e template of Eq. 11 and the thrust
  controller), uncertain m and τ₁…τ₆, exogenous d → z₁ for the worst-case gain.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..design.analysis import LOOP_NAMES, controller_maps, hover_plant
from ..design.lti import StateSpace, static_lft
from .mu import Block

__all__ = ["UncertainParameter", "UncertainGain", "UncertainSystem", "build_lft", "cascade_system", "cascade_lft",
           "thrust_system", "thrust_lft", "CASCADE_PARAMETERS", "THRUST_PARAMETERS", "LOOP_NAMES"]

CASCADE_PARAMETERS = ("m", "Ixx", "Iyy", "Izz", "tau1", "tau2", "tau3", "tau4", "tau5", "tau6")
THRUST_PARAMETERS = ("m", "tau1", "tau2", "tau3", "tau4", "tau5", "tau6")


@dataclass(frozen=True)
class UncertainParameter:
    """``Y = (1 + k δ) Y⁰``, δ ∈ [−1, 1]; ``size`` = number of signals it multiplies (repetition in Δ)."""

    name: str
    nominal: float
    k: float = 0.2
    size: int = 1

    def value(self, delta: float) -> float:
        return self.nominal * (1.0 + self.k * delta)


@dataclass(frozen=True)
class UncertainGain:
    """Where a parameter acts: ``ẋ += E · c(δ) · (Lx x + Lw w)``, ``c = c⁰ (1+kδ)`` or ``c⁰/(1+kδ)`` (inverse)."""

    param: UncertainParameter
    E: np.ndarray   # (nx, r)
    Lx: np.ndarray  # (r, nx)
    Lw: np.ndarray  # (r, nw)
    c0: float
    inverse: bool


@dataclass(frozen=True)
class UncertainSystem:
    """``N(s)`` with inputs ``[w_Δ (nΔ); w (nw)]`` and outputs ``[z_Δ (nΔ); z (nz)]``; Δ = diag(δ_i I_{r_i})."""

    N: StateSpace
    params: tuple[UncertainParameter, ...]
    n_delta: int
    input_names: tuple[str, ...] = ()
    output_names: tuple[str, ...] = ()
    state_names: tuple[str, ...] = field(default=())

    @property
    def blocks(self) -> list[Block]:
        """The real repeated-scalar structure of Δ."""
        return [Block("real", p.size, p.name) for p in self.params]

    @property
    def N11(self) -> StateSpace:
        """Δ channel only (w_Δ → z_Δ): what robust stability and modal μ are computed on."""
        nd = self.n_delta
        return self.N.subsystem(list(range(nd)), list(range(nd)))

    def delta_matrix(self, delta: np.ndarray) -> np.ndarray:
        """Δ = diag(δ_i I_{r_i}), shape (nΔ, nΔ)."""
        return np.diag(np.repeat(np.asarray(delta, float), [p.size for p in self.params]))

    def delta_from_matrix(self, Delta: np.ndarray) -> np.ndarray:
        """One δ per parameter from a block-diagonal Δ (real part of the first entry of each block)."""
        out, k = [], 0
        for p in self.params:
            out.append(float(np.real(Delta[k, k])))
            k += p.size
        return np.asarray(out)

    def values(self, delta: np.ndarray) -> dict[str, float]:
        return {p.name: p.value(d) for p, d in zip(self.params, np.asarray(delta, float))}

    def close(self, delta: np.ndarray) -> StateSpace:
        """The perturbed model ``F_u(N, Δ(δ))`` (inputs w, outputs z): Δ closes N's first channel as a static
        controller closes a plant's last one (:func:`~fahex_sitl.design.lti.static_lft`, channels swapped)."""
        nd = self.n_delta
        N = self.N
        B, C, D = N.B, N.C, N.D
        return StateSpace(*static_lft(N.A, B[:, nd:], B[:, :nd], C[nd:], C[:nd], D[nd:, nd:], D[nd:, :nd],
                                      D[:nd, nd:], D[:nd, :nd], self.delta_matrix(delta), check=False))


def build_lft(A0: np.ndarray, B0: np.ndarray, C0: np.ndarray, D0: np.ndarray,
              gains: list[UncertainGain]) -> tuple[StateSpace, int]:
    """``N(s)`` from the nominal model (A0, B0, C0, D0) and the places where the parameters act.

    The nominal matrices must already contain the nominal gains ``E c⁰ (Lx, Lw)``.
    """
    nd = sum(g.param.size for g in gains)
    nx, nw = B0.shape
    nz = C0.shape[0]
    B = np.zeros((nx, nd + nw))
    C = np.zeros((nd + nz, nx))
    D = np.zeros((nd + nz, nd + nw))
    B[:, nd:] = B0
    C[nd:] = C0
    D[nd:, nd:] = D0
    k = 0
    for g in gains:
        r = g.param.size
        sl = slice(k, k + r)
        C[sl] = g.Lx
        D[sl, nd:] = g.Lw
        if g.inverse:
            B[:, sl] = -g.param.k * g.c0 * g.E
            D[sl, sl] = -g.param.k * np.eye(r)
        else:
            B[:, sl] = g.param.k * g.c0 * g.E
        k += r
    return StateSpace(A0, B, C, D), nd


# ------------------------------------------------------------------------------------------------------ cascade
def _controller_maps(artifacts: dict, n_all: int, mass_model: float, g: float, lateral_mode: str):
    """The continuous controllers' state equations and the commanded wrench as linear maps of x = [x12, f6, xc]."""
    mats = {n: (artifacts[n].Ac, artifacts[n].Bc, artifacts[n].Cc, artifacts[n].Dc) for n in LOOP_NAMES}
    return controller_maps(mats, n_all, mass_model, g, lateral_mode)


def cascade_system(vehicle, artifacts: dict, *, lateral_mode: str = "force_first",
                   time_constants: np.ndarray | None = None, mass_scale: float = 1.0,
                   inertia_scale=(1.0, 1.0, 1.0)) -> StateSpace:
    """Continuous closed-loop cascade at hover, assembled directly from (possibly perturbed) parameters.

    State ``[x, y, z, v_x, v_y, v_z, φ, θ, ψ, p, q, r, f₁…f₆, x_c]`` (x_c: controller states, loop order
    thrust, guidance, rollpitch, yaw); input: a disturbance wrench ``[F (N); τ (N m)]`` (body, added to the rotors'
    wrench); output: the 12 rigid-body states. The controllers keep their nominal model of the mass (force_first).
    """
    a12, b12, mm, minv, tau = hover_plant(vehicle, time_constants=time_constants, mass_scale=mass_scale,
                                          inertia_scale=inertia_scale)
    nc = sum(artifacts[n].Ac.shape[0] for n in LOOP_NAMES)
    n = 18 + nc
    w_cmd, ctrl = _controller_maps(artifacts, n, vehicle.mass, vehicle.gravity, lateral_mode)
    A = np.zeros((n, n))
    A[:12, :12] = a12
    rows = [3, 4, 5, 9, 10, 11]
    binv = np.diag(b12[rows])  # v̇ = F/m, Ω̇ = I⁻¹ τ
    A[rows, 12:18] = binv[:, None] * mm
    A[12:18] = (minv @ w_cmd) / tau[:, None]
    A[12:18, 12:18] -= np.diag(1.0 / tau)
    A[18:] = ctrl
    B = np.zeros((n, 6))
    B[:12] = b12
    C = np.zeros((12, n))
    C[:, :12] = np.eye(12)
    return StateSpace(A, B, C, np.zeros((12, 6)))


def cascade_lft(vehicle, artifacts: dict, *, k: float = 0.2, lateral_mode: str = "force_first") -> UncertainSystem:
    """LFT of the whole cascade with uncertain m, I_xx, I_yy, I_zz and the six rotor time constants (each ±k)."""
    nom = cascade_system(vehicle, artifacts, lateral_mode=lateral_mode)
    n = nom.nx
    _, _, mm, minv, tau = hover_plant(vehicle)
    w_cmd, _ = _controller_maps(artifacts, n, vehicle.mass, vehicle.gravity, lateral_mode)
    gains = []
    E = np.zeros((n, 3))
    E[3:6] = np.eye(3)
    Lx = np.zeros((3, n))
    Lx[:, 12:18] = mm[0:3]
    Lw = np.zeros((3, 6))
    Lw[:, 0:3] = np.eye(3)
    gains.append(UncertainGain(UncertainParameter("m", vehicle.mass, k, 3), E, Lx, Lw, 1.0 / vehicle.mass, True))
    for i, name in enumerate(("Ixx", "Iyy", "Izz")):
        E = np.zeros((n, 1))
        E[9 + i] = 1.0
        Lx = np.zeros((1, n))
        Lx[0, 12:18] = mm[3 + i]
        Lw = np.zeros((1, 6))
        Lw[0, 3 + i] = 1.0
        gains.append(UncertainGain(UncertainParameter(name, vehicle.inertia[i], k), E, Lx, Lw,
                                   1.0 / vehicle.inertia[i], True))
    cmd = minv @ w_cmd
    for i in range(6):
        E = np.zeros((n, 1))
        E[12 + i] = 1.0
        Lx = cmd[i:i + 1].copy()
        Lx[0, 12 + i] -= 1.0
        gains.append(UncertainGain(UncertainParameter(f"tau{i + 1}", tau[i], k), E, Lx, np.zeros((1, 6)),
                                   1.0 / tau[i], True))
    N, nd = build_lft(nom.A, nom.B, nom.C, nom.D, gains)
    return UncertainSystem(N, tuple(g.param for g in gains), nd,
                           ("Fx_d", "Fy_d", "Fz_d", "tx_d", "ty_d", "tz_d"),
                           ("x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "p", "q", "r"))


# ------------------------------------------------------------------------------------------------------ thrust loop
def _thrust_parts(vehicle, artifacts: dict, loop=None):
    from ..design.loops import default_loops

    loop = default_loops()["thrust"] if loop is None else loop
    _, _, mm, minv, _ = hover_plant(vehicle)
    return loop, mm[2], minv[:, 2], artifacts["thrust"]


def thrust_system(vehicle, artifacts: dict, *, time_constants: np.ndarray | None = None,
                  mass_scale: float = 1.0, loop=None, weighted: bool = True) -> StateSpace:
    """Thrust loop with the rotor lags, d → z₁ (weighted tracking error of Eq. 11 with r = n = 0), or, with
    ``weighted=False``, d → e, the unweighted tracking error ``e = r − z = −z`` (the paper's ‖S_d‖ of Sect. 4.3).

    State ``[z, v_z, f₁…f₆, x_We, x_K]``. The command F_z reaches the body through the six lags,
    ``F_z = Σ M_{3i} f_i``, ``ḟ_i = (M⁻¹_{i3} F_z,cmd − f_i)/τ_i``; the input disturbance ``W_d d`` is a force on the
    body (where the design's P adds it to the plant input); ``v̇_z = (F_z + W_d d)/m``.
    """
    loop, mrow, mcol, art = _thrust_parts(vehicle, artifacts, loop)
    m = vehicle.mass * mass_scale
    tau = np.asarray(vehicle.rotors.time_constant if time_constants is None else time_constants, float)
    ta, tb, tc, td = loop.We[0].state_space()
    nk = art.Ac.shape[0]
    n = 9 + nk
    e = np.zeros((2, n))  # controller input [e_z = −z, v_z]
    e[0, 0] = -1.0
    e[1, 1] = 1.0
    u = art.Dc @ e
    u[:, 9:] += art.Cc
    A = np.zeros((n, n))
    A[0, 1] = 1.0
    A[1, 2:8] = mrow / m
    A[2:8] = np.outer(mcol / tau, u[0])
    A[2:8, 2:8] -= np.diag(1.0 / tau)
    A[8, 8] = ta
    A[8, 0] = -tb
    A[9:] = art.Bc @ e
    A[9:, 9:] += art.Ac
    B = np.zeros((n, 1))
    B[1, 0] = loop.Wd[0] / m
    C = np.zeros((1, n))
    if weighted:
        C[0, 8] = tc
        C[0, 0] = -td
    else:
        C[0, 0] = -1.0
    return StateSpace(A, B, C, np.zeros((1, 1)))


def thrust_lft(vehicle, artifacts: dict, *, k: float = 0.2, loop=None, weighted: bool = True) -> UncertainSystem:
    """LFT of the thrust loop with uncertain m and τ₁…τ₆ (Δ = diag(δ_m, δ_τ1, …, δ_τ6)), w = d, z = z₁ (or the
    unweighted error e with ``weighted=False``)."""
    loop, mrow, mcol, art = _thrust_parts(vehicle, artifacts, loop)
    nom = thrust_system(vehicle, artifacts, loop=loop, weighted=weighted)
    n = nom.nx
    tau = np.asarray(vehicle.rotors.time_constant, float)
    gains = []
    E = np.zeros((n, 1))
    E[1] = 1.0
    Lx = np.zeros((1, n))
    Lx[0, 2:8] = mrow
    gains.append(UncertainGain(UncertainParameter("m", vehicle.mass, k), E, Lx, np.array([[loop.Wd[0]]]),
                               1.0 / vehicle.mass, True))
    for i in range(6):
        E = np.zeros((n, 1))
        E[2 + i] = 1.0
        Lx = (nom.A[2 + i] * tau[i]).reshape(1, n)  # = M⁻¹_{i3} u − e_{f_i}
        gains.append(UncertainGain(UncertainParameter(f"tau{i + 1}", tau[i], k), E, Lx, np.zeros((1, 1)),
                                   1.0 / tau[i], True))
    N, nd = build_lft(nom.A, nom.B, nom.C, nom.D, gains)
    return UncertainSystem(N, tuple(g.param for g in gains), nd, ("d",), ("z1",) if weighted else ("e",))
