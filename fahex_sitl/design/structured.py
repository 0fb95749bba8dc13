"""Structured (fixed-order, fixed-structure) H∞ synthesis by non-smooth optimisation.

This is the Python counterpart of MATLAB ``hinfstruct``/``systune`` used by the paper (Sect. 3.1,
Eq. (12)): given a generalized plant :math:`P` with inputs ``[w; u]`` and outputs ``[z; y]`` and a
controller structure :math:`\\theta \\mapsto K(\\theta)` (state-space matrices affine in θ), solve

.. math::

    \\min_{\\theta} \\; f(\\theta) = \\max_{i} \\|T_i(\\theta)\\|_\\infty, \\qquad
    T_i = \\text{channel } i \\text{ of } \\mathcal F_l(P, K(\\theta)),
    \\quad \\text{s.t. } \\mathcal F_l(P, K(\\theta)) \\text{ stable}
    \\;(\\text{optionally } \\alpha(A_{cl}) \\le -\\alpha_{min}).

Method
------
*Closed loop as a static problem.*  An order-:math:`n_K` controller is the static gain
:math:`\\tilde K = [[A_K, B_K], [C_K, D_K]]` on the augmented plant (:func:`lti.augment`), so with
:math:`S_1 = (I - \\tilde K \\tilde D_{22})^{-1}`, :math:`S_2 = (I - \\tilde D_{22} \\tilde K)^{-1}`
and :math:`\\Phi(s) = (sI - A_{cl})^{-1}` the closed loop varies as

.. math::

    dT(s) = \\underbrace{(\\tilde D_{12} + C_{cl} \\Phi \\tilde B_2) S_1}_{L(s)} \\; d\\tilde K \\;
            \\underbrace{S_2 (\\tilde C_2 \\Phi B_{cl} + \\tilde D_{21})}_{R(s)} .

*Clarke subgradients* (Apkarian & Noll 2006, Sect. III–IV).  At a frequency ω where
:math:`\\bar\\sigma(T(j\\omega)) = \\sigma` is simple with singular vectors :math:`T v = \\sigma u`,

.. math::

    \\nabla_{\\tilde K}\\, \\bar\\sigma(T(j\\omega)) = \\operatorname{Re}\\big(R(j\\omega)\\, v\\, u^H L(j\\omega)\\big)^T ,
    \\qquad \\nabla_\\theta = J(\\theta)^T \\operatorname{vec}(\\nabla_{\\tilde K}),

with :math:`J = d\\tilde K / d\\theta` given by the structure.  The Clarke subdifferential of
:math:`f` is the convex hull of these gradients over the *active* channels and peak frequencies.

*Descent step.*  The iteration works on :math:`\\log f` (same minimisers and kinks, but a curvature
that no longer scales with γ, which spans decades between a barely stabilising start and the
optimum).  At each iterate the model pieces are: every local maximum :math:`(i, \\omega_k)` of
:math:`\\bar\\sigma(T_i(j\\omega))` with value :math:`\\ge (1 - \\nu) f` (Apkarian & Noll's enriched
set :math:`\\Omega_e`, found from the imaginary eigenvalues of the Hamiltonian at that level, see
:mod:`hinfnorm`), the top peak of every other channel (so that a quiet channel a long step would
wake up is in the model), and, for a cluster of near-equal singular values, rank-one samples of
its subdifferential.  The step solves the tangent minimax QP

.. math::

    \\min_d \\; \\max_k \\,(\\phi_k + g_k^T d) + \\tfrac12 d^T (B + \\mu I) d
    \\;\\Longleftrightarrow\\;
    \\max_{\\lambda \\in \\Delta} \\; \\lambda^T \\phi - \\tfrac12 \\lambda^T G (B + \\mu I)^{-1} G^T \\lambda,
    \\quad d = -(B + \\mu I)^{-1} G^T \\lambda ,

exactly, by a small active-set method on the simplex; an Armijo backtracking (safeguarded quadratic
interpolation) on the true :math:`\\log f` follows, and every destabilising trial point has
:math:`f = +\\infty`.  :math:`B` is a Powell-damped BFGS approximation of the Hessian of the
Lagrangian :math:`\\sum_k \\lambda_k \\phi_k(\\theta)`: each active piece is followed to the nearest
peak of its channel at the new point (the envelope gradient), a cluster by its subgradient nearest
to the old one.  The proximity term :math:`\\mu` is raised when the line search had to cut the step
and lowered after full steps (proximity control, as in bundle methods); :math:`B` is reset to a
scaled identity when it becomes ill-conditioned or the line search fails.  This is a sequential-QP
method for the finite minimax model, in the spirit of BFGS for non-smooth functions (Lewis &
Overton), and it handles the optima where several channels tie — the typical solution of Eq. (12).

*Stabilisation.*  A start that does not stabilise is first driven to stability by the same minimax
method applied to the spectral abscissa :math:`\\alpha = \\max \\operatorname{Re}\\lambda_i(A_{cl})`
with eigenvalue gradients :math:`\\operatorname{Re}(S_2 \\tilde C_2 v w^H \\tilde B_2 S_1)^T`
(:math:`w^H v = 1`), as in HIFOO (Burke, Henrion, Lewis & Overton 2006).  Fixed modes of
:math:`(A, B_2, C_2)` (e.g. the slow pole of the paper's :math:`W_e`, which no controller moves)
are excluded from the decay-rate constraint but must be stable.

*Several starts* are drawn from a seeded ``numpy.random.Generator``; the best local solution is
returned.  Each start is monotone (only decreasing steps are accepted), so the result is never worse
than the best stabilising starting point.

References
----------
- P. Apkarian, D. Noll, "Nonsmooth H∞ synthesis", IEEE Trans. Automatic Control 51(1) 71–86, 2006.
- A. S. Lewis, M. L. Overton, "Nonsmooth optimization via quasi-Newton methods", Mathematical
  Programming 141, 135–163, 2013 (BFGS on non-smooth functions).
- J. V. Burke, D. Henrion, A. S. Lewis, M. L. Overton, "HIFOO — a MATLAB package for fixed-order
  controller design and H∞ optimization", IFAC ROCOND 2006.
- M. J. D. Powell, "A fast algorithm for nonlinearly constrained optimization calculations", 1978
  (damped BFGS update).
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .epigraph import PoleRegion, epigraph_descent
from .hinfnorm import Channel, _FreqEval, _level_set, _local_peaks
from .lti import StateSpace, augment, lft_lower, partition

__all__ = [
    "Structure",
    "AffineStructure",
    "TunableSS",
    "TunableGain",
    "TunablePID",
    "TunableTF",
    "BlockDiagonal",
    "SolverOptions",
    "StartRecord",
    "Model",
    "PoleRegion",
    "StructuredResult",
    "hinfstruct",
    "evaluate",
    "fixed_modes",
]


# ====================================================================================== structures
class Structure(ABC):
    """A controller parametrisation :math:`\\theta \\mapsto \\tilde K(\\theta) = [[A_K, B_K], [C_K, D_K]]`.

    Attributes
    ----------
    order : int
        Controller order :math:`n_K`.
    ny : int
        Number of controller inputs (measurements of P).
    nu : int
        Number of controller outputs (control inputs of P).
    n_params : int
        Length of θ.
    """

    order: int
    ny: int
    nu: int
    n_params: int
    names: tuple[str, ...]

    @abstractmethod
    def ktilde(self, theta: NDArray) -> NDArray:
        """:math:`\\tilde K(\\theta)`, shape (order + nu, order + ny)."""

    @abstractmethod
    def jacobian(self, theta: NDArray) -> NDArray:
        """:math:`\\partial \\tilde K / \\partial \\theta_j`, shape (n_params, order + nu, order + ny)."""

    def matrices(self, theta: ArrayLike) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """``(A_K, B_K, C_K, D_K)`` for θ."""
        Kt = self.ktilde(np.asarray(theta, dtype=float))
        n = self.order
        return Kt[:n, :n], Kt[:n, n:], Kt[n:, :n], Kt[n:, n:]

    def to_statespace(self, theta: ArrayLike) -> StateSpace:
        """The controller as a :class:`StateSpace` (inputs y, outputs u)."""
        return StateSpace(*self.matrices(theta))

    def random_theta(self, rng: np.random.Generator, scale: float = 1.0) -> NDArray:
        """A random starting point, :math:`\\theta \\sim \\mathcal N(0, \\text{scale}^2 I)`."""
        return scale * rng.standard_normal(self.n_params)


class AffineStructure(Structure):
    """:math:`\\tilde K(\\theta) = \\tilde K_0 + \\sum_j \\theta_j E_j` (constant Jacobian).

    Parameters
    ----------
    order, ny, nu : int
        Controller order and sizes.
    K0 : ndarray, shape (order + nu, order + ny)
        Fixed part.
    E : ndarray, shape (n_params, order + nu, order + ny)
        Basis matrices.
    names : sequence of str, optional
        Parameter names (for reports).
    """

    def __init__(
        self, order: int, ny: int, nu: int, K0: NDArray, E: NDArray, names: Sequence[str] | None = None
    ) -> None:
        self.order, self.ny, self.nu = int(order), int(ny), int(nu)
        shape = (self.order + self.nu, self.order + self.ny)
        K0 = np.asarray(K0, dtype=float)
        E = np.asarray(E, dtype=float).reshape(-1, *shape)
        if K0.shape != shape:
            raise ValueError(f"K0 has shape {K0.shape}, expected {shape}")
        self.K0 = K0
        self.E = E
        self.n_params = E.shape[0]
        self._Eflat = E.reshape(self.n_params, -1)
        self.names = tuple(names) if names is not None else tuple(f"theta{j}" for j in range(self.n_params))
        if len(self.names) != self.n_params:
            raise ValueError("one name per parameter expected")

    def ktilde(self, theta: NDArray) -> NDArray:
        return self.K0 + np.tensordot(theta, self.E, axes=1)

    def jacobian(self, theta: NDArray) -> NDArray:
        return self.E

    def theta_from(self, K: StateSpace, atol: float = 1e-9) -> NDArray:
        """θ reproducing the matrices of ``K`` (least squares; raises if K is not in the structure)."""
        Kt = np.block([[K.A, K.B], [K.C, K.D]])
        if Kt.shape != self.K0.shape:
            raise ValueError(f"K has the wrong size for this structure ({Kt.shape} vs {self.K0.shape})")
        theta, *_ = np.linalg.lstsq(self._Eflat.T, (Kt - self.K0).ravel(), rcond=None)
        res = np.max(np.abs(self.ktilde(theta) - Kt))
        if res > atol * max(1.0, np.max(np.abs(Kt))):
            raise ValueError(f"K is not representable by this structure (residual {res:.3g})")
        return theta

    def __repr__(self) -> str:
        return f"{type(self).__name__}(order={self.order}, ny={self.ny}, nu={self.nu}, n_params={self.n_params})"


def _basis(shape: tuple[int, int], entries: Sequence[tuple[int, int]]) -> NDArray:
    E = np.zeros((len(entries), *shape))
    for j, (r, c) in enumerate(entries):
        E[j, r, c] = 1.0
    return E


class TunableSS(AffineStructure):
    """Free state-space controller of order ``order`` (like MATLAB ``tunableSS``).

    Parameters
    ----------
    order : int
        Number of controller states.
    ny, nu : int
        Number of controller inputs / outputs.
    form : {"tridiag", "full", "diag"}
        Parametrisation of :math:`A_K`: ``"full"`` (all :math:`n_K^2` entries, over-parametrised by
        the similarity transforms), ``"tridiag"`` (main, sub- and super-diagonal, 3n−2 entries: every
        real-diagonalisable A and every A with complex pairs in 2×2 blocks is reached up to
        similarity; the default, as in MATLAB), ``"diag"`` (real modes only).
        :math:`B_K, C_K, D_K` are always full.
    strictly_proper : bool
        Fix :math:`D_K = 0`.
    """

    def __init__(self, order: int, ny: int, nu: int, form: str = "tridiag", strictly_proper: bool = False) -> None:
        n = int(order)
        shape = (n + nu, n + ny)
        ent: list[tuple[int, int]] = []
        names: list[str] = []
        for i in range(n):
            for j in range(n):
                if form == "full" or (form == "tridiag" and abs(i - j) <= 1) or (form == "diag" and i == j):
                    ent.append((i, j))
                    names.append(f"A[{i},{j}]")
        if form not in ("full", "tridiag", "diag"):
            raise ValueError(f"unknown form {form!r}")
        for i in range(n):
            for j in range(ny):
                ent.append((i, n + j))
                names.append(f"B[{i},{j}]")
        for i in range(nu):
            for j in range(n):
                ent.append((n + i, j))
                names.append(f"C[{i},{j}]")
        if not strictly_proper:
            for i in range(nu):
                for j in range(ny):
                    ent.append((n + i, n + j))
                    names.append(f"D[{i},{j}]")
        super().__init__(n, ny, nu, np.zeros(shape), _basis(shape, ent), names)
        self.form = form

    def random_theta(self, rng: np.random.Generator, scale: float = 1.0) -> NDArray:
        """Random start with a stable, well-separated :math:`A_K` diagonal (negative entries)."""
        th = scale * rng.standard_normal(self.n_params)
        for j, nm in enumerate(self.names):
            if nm.startswith("A["):
                r, c = (int(v) for v in nm[2:-1].split(","))
                if r == c:
                    th[j] = -scale * (0.5 + rng.random() * 2.0)
                else:
                    th[j] *= 0.3
        return th


class TunableGain(AffineStructure):
    """Static gain :math:`u = D_K y`, shape (nu, ny) (MATLAB ``tunableGain``)."""

    def __init__(self, ny: int, nu: int) -> None:
        shape = (nu, ny)
        ent = [(i, j) for i in range(nu) for j in range(ny)]
        super().__init__(0, ny, nu, np.zeros(shape), _basis(shape, ent), [f"D[{i},{j}]" for i, j in ent])


class TunablePID(AffineStructure):
    """SISO PID with a fixed derivative filter (MATLAB ``tunablePID`` with fixed ``Tf``).

    .. math::

        K(s) = K_p + \\frac{K_i}{s} + \\frac{K_d s}{T_f s + 1}

    realised with an integrator state :math:`x_1` and a filter state :math:`x_2`
    (:math:`\\dot x_2 = (e - x_2)/T_f`): :math:`u = K_p e + K_i x_1 + (K_d/T_f)(e - x_2)`, which is
    affine in :math:`\\theta = (K_p, K_i, K_d)`.

    Parameters
    ----------
    Tf : float
        Derivative filter time constant in s (> 0; ignored without the D term).
    kind : {"PID", "PI", "PD", "P"}
        Which terms are present.
    """

    def __init__(self, Tf: float = 0.01, kind: str = "PID") -> None:
        kind = kind.upper()
        if kind not in ("PID", "PI", "PD", "P"):
            raise ValueError(f"unknown PID kind {kind!r}")
        has_i, has_d = "I" in kind, "D" in kind
        if has_d and not Tf > 0:
            raise ValueError("Tf must be positive")
        n = int(has_i) + int(has_d)
        shape = (n + 1, n + 1)
        K0 = np.zeros(shape)
        Es, names = [], []
        ii = 0 if has_i else None
        jd = (1 if has_i else 0) if has_d else None
        # fixed dynamics: integrator (A=0, B=1) and filter (A=-1/Tf, B=1/Tf)
        if ii is not None:
            K0[ii, n] = 1.0
        if jd is not None:
            K0[jd, jd] = -1.0 / Tf
            K0[jd, n] = 1.0 / Tf
        E = np.zeros(shape)
        E[n, n] = 1.0
        Es.append(E)
        names.append("Kp")
        if ii is not None:
            E = np.zeros(shape)
            E[n, ii] = 1.0
            Es.append(E)
            names.append("Ki")
        if jd is not None:
            E = np.zeros(shape)
            E[n, jd] = -1.0 / Tf
            E[n, n] = 1.0 / Tf
            Es.append(E)
            names.append("Kd")
        super().__init__(n, 1, 1, K0, np.array(Es), names)
        self.Tf, self.kind = Tf, kind


class TunableTF(AffineStructure):
    """SISO transfer function of fixed order (MATLAB ``tunableTF``).

    .. math::

        K(s) = d + \\frac{c_{n-1} s^{n-1} + \\dots + c_0}{s^n + a_{n-1} s^{n-1} + \\dots + a_0}

    in controllable canonical form (affine in :math:`\\theta = (a, c, d)`); ``d`` is the high-frequency
    gain, so the numerator is :math:`d \\cdot den + c`.  Parameter order: ``a_{n-1}..a_0``,
    ``c_{n-1}..c_0``, then ``d`` when proper.

    Parameters
    ----------
    order : int
        Denominator degree n ≥ 1.
    proper : bool
        Include the feedthrough ``d`` (else strictly proper).
    integrator : bool
        Fix :math:`a_0 = 0` (a pole at s = 0, integral action).
    """

    def __init__(self, order: int, proper: bool = True, integrator: bool = False) -> None:
        n = int(order)
        if n < 1:
            raise ValueError("order must be >= 1 (use TunableGain for a static gain)")
        shape = (n + 1, n + 1)
        K0 = np.zeros(shape)
        K0[1:n, : n - 1] = np.eye(n - 1)  # companion sub-diagonal
        K0[0, n] = 1.0  # B = e1
        Es, names = [], []
        for k in range(n):  # A[0, k] = -a_{n-1-k}
            if integrator and k == n - 1:
                continue
            E = np.zeros(shape)
            E[0, k] = -1.0
            Es.append(E)
            names.append(f"a{n - 1 - k}")
        for k in range(n):
            E = np.zeros(shape)
            E[n, k] = 1.0
            Es.append(E)
            names.append(f"c{n - 1 - k}")
        if proper:
            E = np.zeros(shape)
            E[n, n] = 1.0
            Es.append(E)
            names.append("d")
        super().__init__(n, 1, 1, K0, np.array(Es), names)
        self.integrator = integrator

    def random_theta(self, rng: np.random.Generator, scale: float = 1.0) -> NDArray:
        """Random start whose denominator is stable (random negative real roots)."""
        n = self.order
        roots = -scale * (0.3 + 2.0 * rng.random(n))
        if self.integrator:
            roots[-1] = 0.0
        a = np.poly(roots)[1:]  # a_{n-1} .. a_0
        th = scale * rng.standard_normal(self.n_params)
        na = n - int(self.integrator)
        th[:na] = a[:na]
        return th


class BlockDiagonal(Structure):
    """Block-diagonal controller :math:`\\operatorname{diag}(K_1, K_2, \\dots)`: inputs, outputs and states stacked.

    E.g. roll/pitch (4 in, 2 out) and yaw (2 in, 1 out) tuned in one problem.
    """

    def __init__(self, blocks: Sequence[Structure]) -> None:
        self.blocks = tuple(blocks)
        self.order = sum(b.order for b in self.blocks)
        self.ny = sum(b.ny for b in self.blocks)
        self.nu = sum(b.nu for b in self.blocks)
        self.n_params = sum(b.n_params for b in self.blocks)
        self.names = tuple(f"K{i}.{nm}" for i, b in enumerate(self.blocks) for nm in b.names)
        n = self.order
        # index maps from each block's Ktilde rows/cols into the big Ktilde
        self._maps = []
        xo = yo = uo = po = 0
        for b in self.blocks:
            rows = np.r_[np.arange(xo, xo + b.order), n + np.arange(uo, uo + b.nu)]
            cols = np.r_[np.arange(xo, xo + b.order), n + np.arange(yo, yo + b.ny)]
            self._maps.append((rows, cols, slice(po, po + b.n_params)))
            xo, yo, uo, po = xo + b.order, yo + b.ny, uo + b.nu, po + b.n_params

    def ktilde(self, theta: NDArray) -> NDArray:
        Kt = np.zeros((self.order + self.nu, self.order + self.ny))
        for b, (r, c, p) in zip(self.blocks, self._maps):
            Kt[np.ix_(r, c)] = b.ktilde(theta[p])
        return Kt

    def jacobian(self, theta: NDArray) -> NDArray:
        J = np.zeros((self.n_params, self.order + self.nu, self.order + self.ny))
        for b, (r, c, p) in zip(self.blocks, self._maps):
            Jb = b.jacobian(theta[p])
            J[p][:, r[:, None], c[None, :]] = Jb
        return J

    def random_theta(self, rng: np.random.Generator, scale: float = 1.0) -> NDArray:
        return np.concatenate([b.random_theta(rng, scale) for b in self.blocks])

    def __repr__(self) -> str:
        return f"BlockDiagonal({list(self.blocks)!r})"


# ========================================================================================= results
@dataclass(frozen=True)
class SolverOptions:
    """Options of :func:`hinfstruct`.

    Attributes
    ----------
    max_iter : int
        Iterations per start (H∞ phase).
    rtol : float
        Stop a start when the relative decrease of γ stays below ``rtol`` for ``stall_iter``
        consecutive iterations, or when the QP predicts less than ``rtol·γ/10``.
    stall_iter : int
        See ``rtol``.
    max_time : float or None
        Wall-clock budget in s for the whole call (checked between iterations; at least one start
        is always completed up to its first iterate).
    min_decay : float
        Required decay rate α ≥ 0: closed-loop poles (fixed modes excepted) satisfy
        :math:`\\operatorname{Re}\\lambda \\le -\\alpha`.
    norm_tol : float
        Relative accuracy of each H∞ norm evaluation.
    enrich : float
        Relative band ν: local peaks with value ≥ (1 − ν)·γ enter the QP (Apkarian–Noll Ω_e).
    armijo : float
        Sufficient-decrease constant of the line search.
    start_scale : float
        Standard deviation of random starting parameters.
    stab_max_iter : int
        Iterations allowed to stabilise a start (spectral-abscissa phase).
    mult_tol : float
        Singular values within this relative distance of σ̄ are treated as a cluster (multiple σ̄).
    method : str
        Local method of each start: ``"sqp"`` (epigraph SQP over refined frequency grids, :mod:`epigraph`; takes
        pole regions and several plants) or ``"nonsmooth"`` (the tangent-QP / BFGS method of this module; one
        plant, decay rate only).
    sqp_budget : int
        SQP iterations allowed to a given start (``theta0``) over all its grid rounds; a random one gets a fifth.
    """

    max_iter: int = 300
    rtol: float = 1e-7
    stall_iter: int = 4
    max_time: float | None = None
    min_decay: float = 0.0
    norm_tol: float = 1e-10
    enrich: float = 0.25
    armijo: float = 1e-4
    start_scale: float = 1.0
    stab_max_iter: int = 300
    mult_tol: float = 0.02
    method: str = "sqp"
    sqp_budget: int = 600


@dataclass(frozen=True)
class StartRecord:
    """Outcome of one start: index, initial and final γ, iterations, seconds and why it stopped."""

    index: int
    gamma0: float
    gamma: float
    iterations: int
    seconds: float
    status: str


@dataclass(frozen=True)
class Model:
    """A further plant of a multi-model problem (same inputs ``[w; u]`` and outputs ``[z; y]`` partition sizes).

    ``objective``: its channel norms enter γ (multi-model ``hinfstruct``); ``poles``: a hard pole region for its
    closed loop (``TuningGoal.Poles``), or None for stability only.
    """

    P: StateSpace
    objective: bool = False
    poles: "PoleRegion | None" = None
    name: str = ""


@dataclass(frozen=True)
class StructuredResult:
    """Result of :func:`hinfstruct`.

    Attributes
    ----------
    K : StateSpace
        Best controller (inputs y, outputs u).
    gamma : float
        :math:`\\max_i \\|T_i\\|_\\infty` at the best θ (``inf`` if no start stabilised).
    channel_norms : ndarray, shape (n_channels,)
        Per-channel norms (paper Eq. (12)).
    peak_frequencies : ndarray, shape (n_channels,)
        Frequency of each channel's peak, rad/s.
    theta : ndarray, shape (n_params,)
    history : tuple of float
        γ after each iteration of the best start.
    n_starts : int
    seconds : float
    starts : tuple of StartRecord
    spectral_abscissa : float
        Largest real part of the closed-loop poles.
    structure : Structure
    """

    K: StateSpace
    gamma: float
    channel_norms: NDArray
    peak_frequencies: NDArray
    theta: NDArray
    history: tuple[float, ...]
    n_starts: int
    seconds: float
    starts: tuple[StartRecord, ...]
    spectral_abscissa: float
    structure: Structure = field(repr=False)

    @property
    def success(self) -> bool:
        """True if a stabilising controller was found."""
        return bool(np.isfinite(self.gamma))


# ==================================================================================== the problem
def fixed_modes(P: StateSpace, ny: int, nu: int, rtol: float = 1e-8) -> NDArray:
    """Fixed modes of :math:`(A, B_2, C_2)`: open-loop poles no controller can move.

    A pole λ is fixed when it is uncontrollable from u or unobservable from y (PBH rank test:
    :math:`\\operatorname{rank}[A - \\lambda I,\\, B_2] < n` or :math:`\\operatorname{rank}[A - \\lambda I;\\, C_2] < n`).

    Returns
    -------
    ndarray, complex
    """
    A, _, B2, _, C2, *_ = partition(P, ny, nu)
    n = A.shape[0]
    if n == 0:
        return np.zeros(0, complex)
    lam = np.linalg.eigvals(A)
    scale = max(1.0, np.linalg.norm(A, 1), np.linalg.norm(B2, 1), np.linalg.norm(C2, 1))
    out = []
    for l in lam:
        M = A - l * np.eye(n)
        sc = np.linalg.svd(np.hstack([M, B2]), compute_uv=False)
        so = np.linalg.svd(np.vstack([M, C2]), compute_uv=False)
        if (sc.size < n or sc[n - 1] <= rtol * scale) or (so.size < n or so[n - 1] <= rtol * scale):
            out.append(l)
    return np.array(out, dtype=complex)


@dataclass
class _Point:
    """Everything computed at one θ (closed loop, spectrum, channel norms)."""

    theta: NDArray
    f: float
    alpha: float  # spectral abscissa over the free (non-fixed) modes
    norms: NDArray | None = None
    wpk: NDArray | None = None
    cl: tuple | None = None  # (Acl, Bcl, Ccl, Dcl, S1, S2, Kt)
    lam: NDArray | None = None
    V: NDArray | None = None
    Vinv: NDArray | None = None
    free: NDArray | None = None  # mask of non-fixed eigenvalues
    evals: list | None = None  # per-channel _FreqEval


class _Problem:
    """Closed-loop evaluation, norms and subgradients for one plant/structure/channel set."""

    def __init__(
        self, P: StateSpace, structure: Structure, channels: Sequence[Channel], opts: SolverOptions
    ) -> None:
        self.structure = structure
        self.opts = opts
        ny, nu = structure.ny, structure.nu
        if ny > P.ny or nu > P.nu:
            raise ValueError("structure sizes exceed the plant's measurements/controls")
        self.ny, self.nu = ny, nu
        parts = partition(P, ny, nu)
        self.nx = P.nx
        self.nw = P.nu - nu
        self.nz = P.ny - ny
        self.aug = augment(parts, structure.order)
        self.D22zero = not np.any(parts[8])
        self.channels = []
        for ins, outs in channels:
            i = np.asarray(ins, dtype=int).ravel()
            o = np.asarray(outs, dtype=int).ravel()
            if i.size == 0 or o.size == 0 or i.min() < 0 or i.max() >= self.nw or o.min() < 0 or o.max() >= self.nz:
                raise ValueError(f"channel ({list(i)}, {list(o)}) is out of range (nw={self.nw}, nz={self.nz})")
            self.channels.append((i, o))
        if not self.channels:
            raise ValueError("at least one channel is needed")
        self.fixed = fixed_modes(P, ny, nu)
        if self.fixed.size and np.max(self.fixed.real) >= 0:
            raise ValueError(f"the plant has unstable fixed modes {self.fixed[self.fixed.real >= 0]}: no controller stabilises it")
        self.wguess: list[NDArray | None] = [None] * len(self.channels)

    # ------------------------------------------------------------------ closed loop
    def closed_loop(self, theta: NDArray) -> tuple | None:
        """``(A_cl, B_cl, C_cl, D_cl, S1, S2, K̃)``, or None if θ is not finite or the loop is ill-posed."""
        A, B1, B2, C1, C2, D11, D12, D21, D22 = self.aug
        if not np.all(np.isfinite(theta)):
            return None
        Kt = self.structure.ktilde(theta)
        if self.D22zero:
            S1 = S2 = None
            Q = Kt
        else:
            M2 = np.eye(D22.shape[0]) - D22 @ Kt
            if np.linalg.cond(M2) > 1e12:
                return None
            S2 = np.linalg.inv(M2)
            S1 = np.linalg.inv(np.eye(Kt.shape[0]) - Kt @ D22)
            Q = Kt @ S2
        B2Q = B2 @ Q
        D12Q = D12 @ Q
        return (A + B2Q @ C2, B1 + B2Q @ D21, C1 + D12Q @ C2, D11 + D12Q @ D21, S1, S2, Kt)

    def _free_mask(self, lam: NDArray) -> NDArray:
        free = np.ones(lam.size, bool)
        for fm in self.fixed:
            d = np.abs(lam - fm)
            d[~free] = np.inf
            j = int(np.argmin(d))
            if d[j] <= 1e-6 * (1.0 + abs(fm)):
                free[j] = False
        return free

    def spectrum(self, theta: NDArray) -> _Point:
        """Closed loop and its eigen-decomposition; ``f`` not yet computed."""
        cl = self.closed_loop(theta)
        if cl is None:
            return _Point(theta, np.inf, np.inf)
        Acl = cl[0]
        try:
            lam, V = np.linalg.eig(Acl)
        except np.linalg.LinAlgError:
            return _Point(theta, np.inf, np.inf)
        free = self._free_mask(lam)
        alpha_all = float(np.max(lam.real))
        alpha = float(np.max(lam.real[free])) if free.any() else -np.inf
        # an unstable eigenvalue that was matched to a (stable) fixed mode still counts
        alpha = alpha if alpha_all < 0 else max(alpha, alpha_all)
        return _Point(theta, np.inf, alpha, cl=cl, lam=lam, V=V, free=free)

    def feasible(self, pt: _Point) -> bool:
        return pt.cl is not None and float(np.max(pt.lam.real)) < 0 and pt.alpha <= -self.opts.min_decay

    def evaluate(self, theta: NDArray, bound: float = np.inf) -> _Point:
        """γ(θ) = max channel norm; ``inf`` if infeasible.  If a cheap lower bound already exceeds
        ``bound`` the point is returned early with that lower bound as ``f`` (it will be rejected)."""
        pt = self.spectrum(theta)
        if not self.feasible(pt):
            pt.f = np.inf
            return pt
        Acl, Bcl, Ccl, Dcl = pt.cl[:4]
        c = np.linalg.cond(pt.V)
        Vinv = np.linalg.inv(pt.V) if np.isfinite(c) and c < 1e5 else None
        pt.Vinv = Vinv
        evals = []
        for i, o in self.channels:
            ev = _FreqEval(Acl, Bcl[:, i], Ccl[o], Dcl[np.ix_(o, i)], pt.lam, pt.V, Vinv) if Vinv is not None else \
                _FreqEval(Acl, Bcl[:, i], Ccl[o], Dcl[np.ix_(o, i)])
            if Vinv is None:
                ev.modal = False
            evals.append(ev)
        pt.evals = evals
        if np.isfinite(bound):
            for k, ev in enumerate(evals):
                wg = self.wguess[k]
                if wg is not None and wg.size:
                    if float(np.max(ev.sigma(wg))) > bound:
                        pt.f = float(np.max(ev.sigma(wg)))
                        return pt
        norms = np.empty(len(evals))
        wpk = np.empty(len(evals))
        for k, ev in enumerate(evals):
            norms[k], wpk[k] = _level_set(ev, self.opts.norm_tol, self.wguess[k])
        pt.norms, pt.wpk = norms, wpk
        pt.f = float(np.max(norms))
        return pt

    def remember_peaks(self, pt: _Point, pieces: list[tuple[int, float, float, int]] | None = None) -> None:
        """Warm-start frequencies for the next evaluations (each channel's peak and local maxima)."""
        for k in range(len(self.channels)):
            ws = [pt.wpk[k]] if pt.wpk is not None and np.isfinite(pt.wpk[k]) else []
            if pieces:
                ws += [w for (c, w, _, _) in pieces if c == k and np.isfinite(w)]
            self.wguess[k] = np.array(ws) if ws else None

    # ------------------------------------------------------------------ subgradients
    def peaks(self, pt: _Point) -> list[tuple[int, float, float, int]]:
        """Pieces (channel, ω, value, 0) of the tangent model.

        Every local peak with value ≥ (1 − ν)·f of every channel (the enriched set Ω_e), plus the
        top peak of each channel below the band, so that the model sees a quiet channel that a
        long step would make active.
        """
        level = (1.0 - self.opts.enrich) * pt.f
        out = []
        for k, ev in enumerate(pt.evals):
            if pt.norms[k] < level:
                out.append((k, float(pt.wpk[k]), float(pt.norms[k]), 0))
                continue
            for w, s in _local_peaks(ev, level, pt.wpk[k], pt.norms[k]):
                if s >= level:
                    out.append((k, w, s, 0))
        return out

    def _freq_terms(self, pt: _Point, k: int, w: float) -> tuple[NDArray, NDArray, NDArray]:
        """Closed-loop :math:`T_k(j\\omega)` and the factors :math:`L, R` of :math:`dT = L\\,d\\tilde K\\,R`.

        :math:`L = (\\tilde D_{12} + C_{cl} \\Phi \\tilde B_2) S_1`,
        :math:`R = S_2 (\\tilde C_2 \\Phi B_{cl} + \\tilde D_{21})`, :math:`\\Phi = (j\\omega I - A_{cl})^{-1}`
        (:math:`\\Phi = 0` at ω = ∞).
        """
        Acl, Bcl, Ccl, Dcl, S1, S2, _ = pt.cl
        _, _, B2a, _, C2a, _, D12a, D21a, _ = self.aug
        i, o = self.channels[k]
        if np.isfinite(w):
            rhs = np.hstack([Bcl[:, i], B2a]).astype(complex)
            if pt.Vinv is not None:
                X = pt.V @ ((pt.Vinv @ rhs) / (1j * w - pt.lam)[:, None])
            else:
                X = np.linalg.solve(1j * w * np.eye(Acl.shape[0]) - Acl, rhs)
            X1, X2 = X[:, : i.size], X[:, i.size :]
            T = Ccl[o] @ X1 + Dcl[np.ix_(o, i)]
            L = D12a[o] + Ccl[o] @ X2
            R = C2a @ X1 + D21a[:, i]
        else:
            T = Dcl[np.ix_(o, i)].astype(complex)
            L = D12a[o].astype(complex)
            R = D21a[:, i].astype(complex)
        if S1 is not None:
            L = L @ S1
            R = S2 @ R
        return T, L, R

    def gradients(
        self, pt: _Point, pieces: list[tuple[int, float, float, int]]
    ) -> tuple[NDArray, NDArray, NDArray]:
        """Values and θ-gradients of the pieces at ``pt`` (Clarke subgradients of σ̄).

        For a simple :math:`\\bar\\sigma(T_c(j\\omega))` with :math:`T v = \\sigma u` a piece gives one
        row, :math:`J^T \\operatorname{vec}\\operatorname{Re}(L^T \\bar u\\, v^T R^T)`, i.e.
        :math:`\\partial\\sigma/\\partial\\tilde K_{ij} = \\operatorname{Re}((u^H L)_i (R v)_j)`.
        When singular values cluster at the top (:math:`\\sigma_i \\ge (1 - \\nu_m)\\sigma_1`, e.g.
        the two equal axes of the guidance loop) the subdifferential is
        :math:`\\{\\operatorname{Re}(R V_c Y U_c^H L)^T : Y \\succeq 0, \\operatorname{tr} Y = 1\\}`
        (Apkarian & Noll 2006, Sect. IV); it is sampled by rank-one :math:`Y = z z^H` with
        :math:`z \\in \\{e_i, (e_i \\pm e_j)/\\sqrt2, (e_i \\pm j e_j)/\\sqrt2\\}`, whose value in the
        tangent model is :math:`z^H \\Sigma_c z`.

        Returns
        -------
        vals : ndarray, shape (m,)
        G : ndarray, shape (m, n_params)
        owner : ndarray of int, shape (m,)
            Index into ``pieces`` of each row.
        """
        Jf = self.structure.jacobian(pt.theta).reshape(self.structure.n_params, -1)
        vals: list[float] = []
        rows: list[NDArray] = []
        owner: list[int] = []
        for idx, (k, w, _, _) in enumerate(pieces):
            T, L, R = self._freq_terms(pt, k, w)
            if T.shape == (1, 1):
                sv = np.abs(T[0])
                U = (T[:, :1] / sv[0]) if sv[0] > 0 else np.ones((1, 1), complex)
                Vh = np.ones((1, 1), complex)
                c = 1
            else:
                U, sv, Vh = np.linalg.svd(T)
                c = min(int(np.sum(sv >= (1.0 - self.opts.mult_tol) * sv[0])), 3)
            Uc, Vc = U[:, :c], Vh[:c].conj().T
            for z in _cluster_directions(c):
                u = Uc @ z
                v = Vc @ z
                vals.append(float(np.sum(np.abs(z) ** 2 * sv[:c])))
                rows.append(Jf @ np.real(np.outer(u.conj() @ L, R @ v)).ravel())
                owner.append(idx)
        return np.array(vals), np.array(rows).reshape(len(vals), -1), np.array(owner, dtype=int)

    def abscissa_pieces(
        self, pt: _Point, band: float, targets: NDArray | None = None
    ) -> tuple[NDArray, NDArray, NDArray]:
        """Real parts of free closed-loop eigenvalues and their θ-gradients.

        Without ``targets``: the eigenvalues (one per conjugate pair) within ``band`` of the free
        spectral abscissa.  With ``targets``: for each target, the nearest free eigenvalue (used to
        re-evaluate the same pieces at a new point for the BFGS update).

        Returns
        -------
        vals : ndarray, shape (m,)
        G : ndarray, shape (m, n_params)
        lam_sel : ndarray, shape (m,), complex
        """
        _, _, _, _, S1, S2, _ = pt.cl
        _, _, B2a, _, C2a, *_ = self.aug
        lam, V = pt.lam, pt.V
        try:
            Vinv = np.linalg.inv(V)
        except np.linalg.LinAlgError:
            Vinv = np.linalg.pinv(V)
        Jf = self.structure.jacobian(pt.theta).reshape(self.structure.n_params, -1)
        idx_free = np.where(pt.free)[0]
        if targets is None:
            re = lam.real[idx_free]
            amax = float(np.max(re))
            sel = idx_free[(re >= amax - band) & (lam.imag[idx_free] >= 0)]
        else:
            sel = np.array([idx_free[int(np.argmin(np.abs(lam[idx_free] - t)))] for t in targets], dtype=int)
        vals = np.empty(sel.size)
        G = np.empty((sel.size, self.structure.n_params))
        for r, j in enumerate(sel):
            M = np.outer(C2a @ V[:, j], Vinv[j] @ B2a)  # d lambda = tr(M dQ), (nk+ny, nk+nu)
            if S1 is not None:
                M = S2 @ M @ S1
            vals[r] = lam[j].real
            G[r] = Jf @ np.real(M).T.ravel()
        return vals, G, lam[sel]


def _cluster_directions(c: int) -> list[NDArray]:
    """Unit vectors z sampling rank-one Y = z z^H of a singular-value cluster of size c."""
    if c == 1:
        return [np.ones(1, complex)]
    out = [np.eye(c, dtype=complex)[i] for i in range(c)]
    r = 1.0 / np.sqrt(2.0)
    for i in range(c):
        for j in range(i + 1, c):
            for ph in (1.0, -1.0, 1j, -1j):
                z = np.zeros(c, complex)
                z[i], z[j] = r, r * ph
                out.append(z)
    return out


# ============================================================================= QP on the simplex
def _simplex_qp(M: NDArray, c: NDArray, max_iter: int = 200) -> NDArray:
    """Solve :math:`\\min_{\\lambda \\in \\Delta} \\tfrac12 \\lambda^T M \\lambda - c^T \\lambda` exactly (active set).

    Parameters
    ----------
    M : ndarray, shape (m, m), symmetric positive semidefinite
    c : ndarray, shape (m,)

    Returns
    -------
    ndarray, shape (m,)
        The minimiser on the unit simplex :math:`\\Delta = \\{\\lambda \\ge 0, \\sum \\lambda = 1\\}`.
    """
    m = c.size
    if m == 1:
        return np.ones(1)
    scale = max(float(np.max(np.abs(np.diag(M)))), 1e-300)
    Mr = M + 1e-11 * scale * np.eye(m)
    j0 = int(np.argmin(0.5 * np.diag(Mr) - c))
    lam = np.zeros(m)
    lam[j0] = 1.0
    F = [j0]
    tol = 1e-13 * (scale + float(np.max(np.abs(c))))
    for _ in range(max_iter):
        f = np.array(F)
        nf = f.size
        K = np.zeros((nf + 1, nf + 1))
        K[:nf, :nf] = Mr[np.ix_(f, f)]
        K[:nf, nf] = 1.0
        K[nf, :nf] = 1.0
        rhs = np.r_[c[f], 1.0]
        try:
            sol = np.linalg.solve(K, rhs)
        except np.linalg.LinAlgError:
            sol = np.linalg.lstsq(K, rhs, rcond=None)[0]
        lf, mu = sol[:nf], sol[nf]
        if np.all(lf >= -1e-15):
            lam[:] = 0.0
            lam[f] = np.maximum(lf, 0.0)
            lam /= lam.sum()
            nu = Mr @ lam - c + mu
            nu[f] = np.inf
            j = int(np.argmin(nu))
            if nu[j] >= -tol:
                return lam
            F.append(j)
        else:
            cur = lam[f]
            neg = lf < 0
            ratios = cur[neg] / (cur[neg] - lf[neg])
            t = float(np.min(ratios))
            newf = cur + t * (lf - cur)
            lam[:] = 0.0
            lam[f] = np.maximum(newf, 0.0)
            blocking = f[neg][int(np.argmin(ratios))]
            lam[blocking] = 0.0
            F = [q for q in F if q != blocking and lam[q] > 0.0] or [int(np.argmax(lam))]
            lam /= lam.sum()
    return lam


# ================================================================================== the minimax
@dataclass
class _RunStats:
    iterations: int = 0
    status: str = ""
    history: list = field(default_factory=list)


def _damped_bfgs(B: NDArray, s: NDArray, y: NDArray, fresh: bool) -> tuple[NDArray, bool]:
    sy = float(s @ y)
    if fresh:
        if sy > 1e-300:
            B = (float(y @ y) / sy) * np.eye(s.size)
        fresh = False
    Bs = B @ s
    sBs = float(s @ Bs)
    if sBs <= 1e-300:
        return B, fresh
    if sy < 0.2 * sBs:
        phi = 0.8 * sBs / (sBs - sy)
        y = phi * y + (1.0 - phi) * Bs
        sy = float(s @ y)
    B = B - np.outer(Bs, Bs) / sBs + np.outer(y, y) / sy
    return 0.5 * (B + B.T), fresh


def _match_peak(pieces: list, channel: int, w: float) -> int | None:
    """Index of the piece of ``channel`` nearest to ω = ``w`` (within a factor 2), else None."""
    best, dist = None, np.log(2.0)
    for j, (c, wj, _, _) in enumerate(pieces):
        if c != channel:
            continue
        if not np.isfinite(w) or not np.isfinite(wj):
            dj = 0.0 if (np.isfinite(w) == np.isfinite(wj)) else np.inf
        elif w <= 0.0 or wj <= 0.0:
            dj = 0.0 if max(w, wj) < 1e-8 else np.inf
        else:
            dj = abs(np.log(wj / w))
        if dj <= dist:
            best, dist = j, dj
    return best


def _minimax(
    prob: _Problem,
    pt: _Point,
    deadline: float,
    mode: str,
    max_iter: int,
    stats: _RunStats,
) -> _Point:
    """Tangent-QP / BFGS descent on f (mode "hinf") or on the free spectral abscissa (mode "abscissa").

    See the module docstring.  The QP uses :math:`B + \\mu I`: :math:`B` is the damped-BFGS Hessian of
    the Lagrangian and the proximity term :math:`\\mu = \\kappa\\,\\mathrm{tr}(B)/p` is raised (κ × 4)
    when the line search had to cut the step below 1/4 (the tangent model was too optimistic) and
    lowered after full steps.  The H∞ phase works on log γ; for "abscissa" the run stops as soon as
    the point is feasible (stable, decay rate met).
    """
    opts = prob.opts
    p = prob.structure.n_params

    # the H∞ phase works on log γ: the pieces keep their kinks, but the curvature no longer
    # scales with γ, which spans decades between a barely stabilising start and the optimum
    def fval(q: _Point) -> float:
        if mode == "hinf":
            return float(np.log(max(q.f, 1e-300))) if np.isfinite(q.f) else np.inf
        return q.alpha

    def eval_at(th: NDArray, bound: float) -> _Point:
        # ``bound`` is in the units of fval (log γ for the H∞ phase)
        return prob.evaluate(th, float(np.exp(min(bound, 700.0)))) if mode == "hinf" else prob.spectrum(th)

    def pieces_at(q: _Point) -> tuple[object, NDArray, NDArray, NDArray]:
        if mode == "hinf":
            pcs = prob.peaks(q)
            v, G, own = prob.gradients(q, pcs)
            v = np.maximum(v, 1e-300)
            return pcs, np.log(v), G / v[:, None], own
        v, G, lam_sel = prob.abscissa_pieces(q, 0.1 * max(abs(q.alpha), 1e-3))
        return lam_sel, v, G, np.arange(v.size)

    def reset_B(G: NDArray, theta: NDArray) -> NDArray:
        # steepest-descent scaling: a first step of about 10 % of |theta| (at least 0.1)
        gn = float(np.linalg.norm(G, axis=1).max()) if G.size else 0.0
        b = gn / (0.1 * max(1.0, float(np.linalg.norm(theta)))) if gn > 0 else 1.0
        return b * np.eye(p)

    theta = pt.theta
    f = fval(pt)
    pcs, vals, G, own = pieces_at(pt)
    if mode == "hinf":
        prob.remember_peaks(pt, pcs)
    B = reset_B(G, theta)
    fresh = True
    kappa = 0.0
    stall = 0
    for _it in range(max_iter):
        if mode == "abscissa" and prob.feasible(pt):
            stats.status = "stabilised"
            return pt
        if time.perf_counter() > deadline:
            stats.status = "max_time"
            break
        mu = max(kappa, 1e-12) * float(np.trace(B)) / p
        Beff = B + mu * np.eye(p)
        try:
            Lc = np.linalg.cholesky(Beff)
            HG = np.linalg.solve(Lc.T, np.linalg.solve(Lc, G.T))  # Beff^{-1} G^T, shape (p, m)
        except np.linalg.LinAlgError:
            B, fresh, kappa = reset_B(G, theta), True, 0.0
            continue
        Mq = G @ HG
        lam = _simplex_qp(0.5 * (Mq + Mq.T), vals - f)
        d = -HG @ lam
        model = float(np.max(vals + G @ d)) - f  # predicted change of the max (< 0)
        scale_f = 1.0 if mode == "hinf" else max(abs(f), 1e-6)
        if not np.all(np.isfinite(d)) or -model <= 0.1 * opts.rtol * scale_f:
            if not fresh or kappa > 0:
                B, fresh, kappa = reset_B(G, theta), True, 0.0
                continue
            stats.status = "stationary"
            break
        # Armijo backtracking (with extrapolation right after a reset)
        t = 1.0
        accepted = None
        for ls in range(40):
            target = f + opts.armijo * t * model
            q = eval_at(theta + t * d, target)
            ft = fval(q)
            ok = (q.cl is not None and ft <= target) if mode == "abscissa" else bool(np.isfinite(ft) and ft <= target)
            if ok:
                accepted = (t, q)
                if fresh and ls == 0:
                    for _ex in range(10):
                        t2 = 2.0 * accepted[0]
                        q2 = eval_at(theta + t2 * d, fval(accepted[1]))
                        f2 = fval(q2)
                        if np.isfinite(f2) and f2 < fval(accepted[1]) and q2.cl is not None:
                            accepted = (t2, q2)
                        else:
                            break
                break
            if np.isfinite(ft):  # safeguarded quadratic interpolation along the line
                t *= max(0.1, min(0.5, 0.5 * (-model * t) / max(ft - f - model * t, 1e-300)))
            else:
                t *= 0.25
        if accepted is None:
            if not fresh or kappa > 0:
                B, fresh, kappa = reset_B(G, theta), True, 0.0
                continue
            stats.status = "line_search"
            break
        t, q = accepted
        if t >= 1.0:
            kappa = 0.25 * kappa if kappa > 1e-6 else 0.0
        elif t <= 0.25:
            kappa = max(4.0 * kappa, 1e-3)
        if mode == "hinf" and q.norms is None:  # (cannot happen for an accepted point; safety)
            q = prob.evaluate(q.theta)
        s = q.theta - theta
        # gradient of the Lagrangian at the new point: each old piece is followed to the nearest
        # local peak of the same channel (envelope gradient, the curvature of the peak function);
        # pieces that vanished are re-evaluated at their old frequency
        pcs_new, vals_new, G_new, own_new = pieces_at(q)
        act = np.where(lam > 1e-12)[0]
        if mode == "hinf":
            y = np.zeros(p)
            for pc in np.unique(own[act]):
                rows = act[own[act] == pc]
                Lam = float(np.sum(lam[rows]))
                g_old = (lam[rows] @ G[rows]) / Lam
                j = _match_peak(pcs_new, pcs[pc][0], pcs[pc][1])
                if j is not None:
                    Gp = G_new[own_new == j]
                else:
                    vm, Gm, _ = prob.gradients(q, [pcs[pc]])
                    Gp = Gm / np.maximum(vm, 1e-300)[:, None]
                if Gp.shape[0] > 1:  # the subgradient of the new cluster nearest to the old one
                    w_cl = _simplex_qp(Gp @ Gp.T, Gp @ g_old)
                    g_new = w_cl @ Gp
                else:
                    g_new = Gp[0]
                y += Lam * (g_new - g_old)
        else:
            _, Gs, _ = prob.abscissa_pieces(q, 0.0, targets=pcs[act])
            y = (Gs - G[act]).T @ lam[act]
        B, fresh = _damped_bfgs(B, s, y, fresh)
        if np.linalg.cond(B) > 1e12:
            B, fresh, kappa = reset_B(G_new, q.theta), True, 0.0
        f_new = fval(q)
        rel = -np.expm1(f_new - f) if mode == "hinf" else (f - f_new) / max(abs(f), 1e-300)
        pt, theta, f = q, q.theta, f_new
        stats.iterations += 1
        stats.history.append(float(np.exp(f)) if mode == "hinf" else f)
        pcs, vals, G, own = pcs_new, vals_new, G_new, own_new
        if mode == "hinf":
            prob.remember_peaks(pt, pcs)
            stall = stall + 1 if rel < opts.rtol else 0
            if stall >= opts.stall_iter:
                stats.status = "converged"
                break
    else:
        stats.status = "max_iter"
    if mode == "abscissa" and prob.feasible(pt):
        stats.status = "stabilised"
    return pt


# ======================================================================================== driver
def hinfstruct(
    P: StateSpace,
    structure: Structure,
    channels: Sequence[Channel],
    *,
    n_starts: int = 4,
    seed: int | np.random.Generator | None = 0,
    theta0: ArrayLike | Sequence[ArrayLike] | None = None,
    options: SolverOptions | None = None,
    poles: PoleRegion | None = None,
    models: Sequence[Model] = (),
    callback: Callable[[StartRecord], None] | None = None,
    verbose: bool = False,
) -> StructuredResult:
    """Structured H∞ synthesis: minimise the max of channel H∞ norms of :math:`\\mathcal F_l(P, K(\\theta))`.

    Parameters
    ----------
    P : StateSpace
        Generalized plant, inputs ``[w; u]`` and outputs ``[z; y]`` (paper Eq. (11)); the last
        ``structure.nu`` inputs are controls, the last ``structure.ny`` outputs measurements.
    structure : Structure
        Controller parametrisation (:class:`TunableSS`, :class:`TunableGain`, :class:`TunablePID`,
        :class:`TunableTF`, :class:`BlockDiagonal`, or any :class:`Structure`).
    channels : sequence of (inputs, outputs)
        Index lists into ``w`` and ``z``; γ is the max of their H∞ norms (paper Eq. (12)).
        ``[(range(nw), range(nz))]`` gives the classical single-norm problem.
    n_starts : int
        Number of starts: the given ``theta0`` (if any) first, then random ones.
    seed : int or numpy.random.Generator or None
        Source of the random starts (same seed → same result, unless ``max_time`` cuts a run).
    theta0 : array_like, shape (n_params,), or a sequence of them, optional
        Caller-supplied starting points (e.g. a stabilising initial guess).
    options : SolverOptions, optional
    poles : PoleRegion, optional
        Hard pole region of the closed loop on ``P`` (MATLAB ``TuningGoal.Poles``; needs ``method="sqp"``).
    models : sequence of Model
        Further plants: more objectives (γ is then the max over all objective plants) and/or hard pole regions,
        e.g. the vertices and samples of a parameter box (needs ``method="sqp"``).
    callback : callable, optional
        Called with a :class:`StartRecord` after every start.
    verbose : bool
        Print one line per start (index, γ, iterations, seconds, status).

    Returns
    -------
    StructuredResult
    """
    opts = options or SolverOptions()
    t0 = time.perf_counter()
    deadline = t0 + opts.max_time if opts.max_time is not None else np.inf
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    prob = _Problem(P, structure, channels, opts)
    starts: list[NDArray] = []
    if theta0 is not None:
        arr = np.asarray(theta0, dtype=float)
        if arr.ndim == 1:
            arr = arr[None, :]
        for th in arr:
            if th.size != structure.n_params:
                raise ValueError(f"theta0 has {th.size} entries, the structure has {structure.n_params}")
            starts.append(th.copy())
    n_given = len(starts)
    n_total = max(int(n_starts), len(starts))
    while len(starts) < n_total:
        starts.append(structure.random_theta(rng, opts.start_scale))

    if opts.method not in ("sqp", "nonsmooth"):
        raise ValueError(f"unknown method {opts.method!r}")
    if opts.method == "nonsmooth" and (poles is not None or models):
        raise ValueError("pole regions and several plants need method='sqp'")
    extra = []
    for m in models:
        if (m.P.nu, m.P.ny) != (P.nu, P.ny):
            raise ValueError(f"model {m.name or '?'}: {m.P.ny} outputs / {m.P.nu} inputs, the plant has {P.ny} / {P.nu}")
        extra.append((_Problem(m.P, structure, channels, opts), m.objective, m.poles))
    region = poles if poles is not None else (PoleRegion(opts.min_decay) if opts.min_decay > 0 else None)

    best: _Point | None = None
    best_hist: list[float] = []
    records: list[StartRecord] = []
    for si, th0 in enumerate(starts):
        if si > 0 and time.perf_counter() > deadline:
            break
        ts = time.perf_counter()
        prob.wguess = [None] * len(prob.channels)
        stats = _RunStats()
        pt = prob.evaluate(th0)
        gamma0 = pt.f
        if not np.isfinite(pt.f):
            st = _RunStats()
            pt = prob.spectrum(th0)
            if pt.cl is not None:
                pt = _minimax(prob, pt, deadline, "abscissa", opts.stab_max_iter, st)
            if pt.cl is not None and prob.feasible(pt):
                pt = prob.evaluate(pt.theta)
            stats.iterations += st.iterations
        if np.isfinite(pt.f) and opts.method == "sqp":
            # a random start gets a fifth of the iteration budget of a given one
            er = epigraph_descent([(prob, True, region)] + extra, pt.theta, max_iter=opts.max_iter,
                                  rtol=min(opts.rtol, 1e-8), budget=opts.sqp_budget if si < n_given else
                                  opts.sqp_budget // 5)
            stats.iterations += er.iterations
            stats.status = er.status
            if np.isfinite(er.gamma):
                prob.wguess = [None] * len(prob.channels)
                pt = prob.evaluate(er.theta)
                pt.f = er.gamma  # max over every objective plant
                stats.history.append(pt.f)
            else:
                pt = _Point(pt.theta, np.inf, np.inf)
                stats.status = "not_feasible"
        elif np.isfinite(pt.f):
            stats.history.append(pt.f)
            pt = _minimax(prob, pt, deadline, "hinf", opts.max_iter, stats)
            if pt.norms is None:
                pt = prob.evaluate(pt.theta)
        else:
            stats.status = "not_stabilised"
        rec = StartRecord(si, float(gamma0), float(pt.f), stats.iterations, time.perf_counter() - ts, stats.status)
        records.append(rec)
        if verbose:
            print(
                f"start {si + 1}/{len(starts)}: gamma = {rec.gamma:.6g} (from {rec.gamma0:.4g}), "
                f"{rec.iterations} iterations, {rec.seconds:.2f} s, {rec.status}"
            )
        if callback is not None:
            callback(rec)
        # the best by value; an exact tie (same γ to 1e-12) goes to the lexicographically smaller θ, so the
        # choice never depends on the order in which starts finish
        if np.isfinite(pt.f) and (best is None or pt.f < best.f * (1 - 1e-12)
                                  or (abs(pt.f - best.f) <= 1e-12 * best.f and tuple(pt.theta) < tuple(best.theta))):
            best, best_hist = pt, list(stats.history)

    seconds = time.perf_counter() - t0
    if best is None:
        th = starts[0]
        return StructuredResult(
            structure.to_statespace(th), np.inf, np.full(len(prob.channels), np.inf),
            np.full(len(prob.channels), np.nan), th, (), len(records), seconds, tuple(records), np.nan, structure,
        )
    # final accurate norms at the best point
    prob.wguess = [None] * len(prob.channels)
    fin = prob.evaluate(best.theta)
    if extra or fin.f > best.f:  # several plants: γ is the max over all; else never report worse than seen
        fin = best
    return StructuredResult(
        K=structure.to_statespace(fin.theta),
        gamma=float(fin.f),
        channel_norms=fin.norms.copy(),
        peak_frequencies=fin.wpk.copy(),
        theta=fin.theta.copy(),
        history=tuple(best_hist),
        n_starts=len(records),
        seconds=seconds,
        starts=tuple(records),
        spectral_abscissa=float(np.max(fin.lam.real)),
        structure=structure,
    )


def evaluate(
    P: StateSpace, K: StateSpace, channels: Sequence[Channel], tol: float = 1e-10
) -> tuple[float, NDArray, NDArray]:
    """Max-of-channels criterion of Eq. (12) for a given controller.

    Parameters
    ----------
    P : StateSpace
        Generalized plant (last ``K.nu`` outputs measured, last ``K.ny`` inputs controlled).
    K : StateSpace
        Controller.
    channels : sequence of (inputs, outputs)

    Returns
    -------
    gamma : float
        :math:`\\max_i \\|T_i\\|_\\infty` (``inf`` if the loop is unstable).
    norms : ndarray, shape (n_channels,)
    omega_peak : ndarray, shape (n_channels,)
    """
    from .hinfnorm import channel_norms

    T = lft_lower(P, K, K.nu, K.ny)
    norms, w = channel_norms(T, channels, tol)
    return float(np.max(norms)), norms, w
