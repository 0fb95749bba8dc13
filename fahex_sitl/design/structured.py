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

*Local method* (``SolverOptions.method``).  Two local methods use these gradients:

- ``"sqp"``, the default: sequential quadratic programming on the epigraph of :math:`\\log f` over frequency grids
  refined at the exact peaks (:mod:`epigraph`): SciPy's SLSQP solves the grid problem, the exact H∞ norms
  (:mod:`hinfnorm`) add every new peak to the grid, until the exact γ is within a tolerance of the grid value. It
  takes hard pole regions (decay rate, damping, natural frequency: MATLAB's ``TuningGoal.Poles``) and several
  plants (γ the max over all objective plants), as the cascade design needs.
- ``"nonsmooth"``: a descent on the finite max itself (:mod:`nonsmooth`).  At each iterate the model pieces are
  every local maximum :math:`(i, \\omega_k)` of :math:`\\bar\\sigma(T_i(j\\omega))` with value
  :math:`\\ge (1 - \\nu) f` (Apkarian & Noll's enriched set :math:`\\Omega_e`, found from the imaginary eigenvalues of
  the Hamiltonian at that level), the top peak of every other channel, and, for a cluster of near-equal singular
  values, rank-one samples of its subdifferential.  The step solves the tangent minimax QP

  .. math::

      \\min_d \\; \\max_k \\,(\\phi_k + g_k^T d) + \\tfrac12 d^T (B + \\mu I) d

  exactly on the simplex of its dual, with :math:`B` a Powell-damped BFGS approximation of the Hessian of the
  Lagrangian and a proximity term :math:`\\mu` raised when the line search (Armijo, on the true :math:`\\log f`)
  had to cut the step (in the spirit of BFGS for non-smooth functions, Lewis & Overton).  One plant, decay rate
  only; it handles clusters of singular values, which the epigraph's smooth constraints assume away.

*Stabilisation.*  A start that does not stabilise is first driven to stability, whatever the local method, by the
non-smooth minimax descent applied to the spectral abscissa :math:`\\alpha = \\max \\operatorname{Re}\\lambda_i(A_{cl})`
with eigenvalue gradients :math:`\\operatorname{Re}(S_2 \\tilde C_2 v w^H \\tilde B_2 S_1)^T`
(:math:`w^H v = 1`), as in HIFOO (Burke, Henrion, Lewis & Overton 2006).  Fixed modes of
:math:`(A, B_2, C_2)` (e.g. the slow pole of the paper's :math:`W_e`, which no controller moves)
are excluded from the decay-rate constraint but must be stable.

*Several starts* are drawn from a seeded ``numpy.random.Generator``; the best local solution is
returned.  Each start is monotone (only decreasing steps are accepted), so the result is never worse
than the best stabilising starting point.

Layout
------
The structures are in :mod:`structures`, one plant's closed loop, norms and subgradients (and the solver options)
in :mod:`problem`, the non-smooth descents in :mod:`nonsmooth`, the SQP with pole regions and several plants in
:mod:`epigraph`; this module holds the results and the multi-start driver :func:`hinfstruct`.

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
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .epigraph import PoleRegion, epigraph_descent
from .hinfnorm import Channel
from .lti import StateSpace, lft_lower
from .nonsmooth import _RunStats, minimax_abscissa, minimax_hinf
from .problem import SolverOptions, _Point, _Problem, fixed_modes  # noqa: F401 - SolverOptions: public here
from .structures import (AffineStructure, BlockDiagonal, Structure, TunableGain, TunablePID, TunableSS,  # noqa: F401
                         TunableTF)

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


# ========================================================================================= results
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
    starts, n_given = _starting_points(structure, theta0, n_starts, rng, opts)
    extra, region = _further_plants(P, structure, channels, opts, poles, models)
    best: _Point | None = None
    best_hist: list[float] = []
    records: list[StartRecord] = []
    for si, th0 in enumerate(starts):
        if si > 0 and time.perf_counter() > deadline:
            break
        ts = time.perf_counter()
        # a random start gets a fifth of the SQP iteration budget of a given one
        budget = opts.sqp_budget if si < n_given else opts.sqp_budget // 5
        pt, stats, gamma0 = _run_start(prob, th0, deadline, budget, extra, region)
        rec = StartRecord(si, float(gamma0), float(pt.f), stats.iterations, time.perf_counter() - ts, stats.status)
        records.append(rec)
        if verbose:
            print(
                f"start {si + 1}/{len(starts)}: gamma = {rec.gamma:.6g} (from {rec.gamma0:.4g}), "
                f"{rec.iterations} iterations, {rec.seconds:.2f} s, {rec.status}"
            )
        if callback is not None:
            callback(rec)
        if _better(pt, best):
            best, best_hist = pt, list(stats.history)
    return _result(prob, structure, starts[0], best, best_hist, records, bool(extra), time.perf_counter() - t0)


def _starting_points(structure: Structure, theta0: ArrayLike | Sequence[ArrayLike] | None, n_starts: int,
                     rng: np.random.Generator, opts: SolverOptions) -> tuple[list[NDArray], int]:
    """The given starts (checked) followed by random ones up to ``n_starts``; and how many were given."""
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
    return starts, n_given


def _further_plants(P: StateSpace, structure: Structure, channels: Sequence[Channel], opts: SolverOptions,
                    poles: PoleRegion | None, models: Sequence[Model]) -> tuple[list, PoleRegion | None]:
    """The problems of the further plants as ``(problem, objective, region)`` and the pole region of ``P``."""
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
    return extra, region


def _run_start(prob: _Problem, th0: NDArray, deadline: float, budget: int, extra: list,
               region: PoleRegion | None) -> tuple[_Point, _RunStats, float]:
    """One start: stabilised first if needed, then the local method; returns (point, stats, γ at the start)."""
    opts = prob.opts
    prob.wguess = [None] * len(prob.channels)
    stats = _RunStats()
    pt = prob.evaluate(th0)
    gamma0 = pt.f
    if not np.isfinite(pt.f):
        pt = _stabilise(prob, th0, deadline, stats)
    if np.isfinite(pt.f) and opts.method == "sqp":
        pt = _sqp(prob, pt, budget, extra, region, stats)
    elif np.isfinite(pt.f):
        stats.history.append(pt.f)
        pt = minimax_hinf(prob, pt, deadline, opts.max_iter, stats)
        if pt.norms is None:
            pt = prob.evaluate(pt.theta)
    else:
        stats.status = "not_stabilised"
    return pt, stats, gamma0


def _stabilise(prob: _Problem, th0: NDArray, deadline: float, stats: _RunStats) -> _Point:
    """Drive a start that does not stabilise to stability (spectral abscissa descent); its iterations count."""
    st = _RunStats()
    pt = prob.spectrum(th0)
    if pt.cl is not None:
        pt = minimax_abscissa(prob, pt, deadline, prob.opts.stab_max_iter, st)
    if pt.cl is not None and prob.feasible(pt):
        pt = prob.evaluate(pt.theta)
    stats.iterations += st.iterations
    return pt


def _sqp(prob: _Problem, pt: _Point, budget: int, extra: list, region: PoleRegion | None,
         stats: _RunStats) -> _Point:
    """The epigraph SQP from a stabilising point; γ is the max over every objective plant."""
    opts = prob.opts
    er = epigraph_descent([(prob, True, region)] + extra, pt.theta, max_iter=opts.max_iter,
                          rtol=min(opts.rtol, 1e-8), budget=budget)
    stats.iterations += er.iterations
    stats.status = er.status
    if not np.isfinite(er.gamma):
        stats.status = "not_feasible"
        return _Point(pt.theta, np.inf, np.inf)
    prob.wguess = [None] * len(prob.channels)
    pt = prob.evaluate(er.theta)
    pt.f = er.gamma  # max over every objective plant
    stats.history.append(pt.f)
    return pt


def _better(pt: _Point, best: _Point | None) -> bool:
    """The best by value; an exact tie (same γ to 1e-12) goes to the lexicographically smaller θ, so the choice
    never depends on the order in which starts finish."""
    return bool(np.isfinite(pt.f) and (best is None or pt.f < best.f * (1 - 1e-12)
                or (abs(pt.f - best.f) <= 1e-12 * best.f and tuple(pt.theta) < tuple(best.theta))))


def _result(prob: _Problem, structure: Structure, th_first: NDArray, best: _Point | None, best_hist: list[float],
            records: list[StartRecord], several: bool, seconds: float) -> StructuredResult:
    """The result at the best point, with its norms evaluated afresh (``several`` plants: γ stays the max)."""
    if best is None:
        return StructuredResult(
            structure.to_statespace(th_first), np.inf, np.full(len(prob.channels), np.inf),
            np.full(len(prob.channels), np.nan), th_first, (), len(records), seconds, tuple(records), np.nan,
            structure,
        )
    # final accurate norms at the best point
    prob.wguess = [None] * len(prob.channels)
    fin = prob.evaluate(best.theta)
    if several or fin.f > best.f:  # several plants: γ is the max over all; else never report worse than seen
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
