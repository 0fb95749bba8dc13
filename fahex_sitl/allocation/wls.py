"""Bounded weighted-least-squares control allocation, solved exactly by an active-set method (docs/vehicle.md §4).

Problem (paper Sect. 3.4, Eq. (16) with rotor bounds; the WLS form of Smeur et al. 2017, the paper's ref. [22])::

    minimise   ‖W_u (f − f_d)‖² + γ ‖W_v (M f − v)‖²      subject to   f_min ≤ f ≤ f_max

with ``f`` (6,) rotor thrusts (N), ``v`` (6,) the demanded body wrench ``[F_x, F_y, F_z, τ_x, τ_y, τ_z]`` (N, N m,
FRD body frame), ``M`` (6×6) the effectiveness matrix of :func:`fahex_sitl.model.geometry.effectiveness_matrix`
(optionally with per-rotor effectiveness multipliers), ``W_v``/``W_u`` positive diagonal weights and ``f_d`` the
preferred thrusts. Stacked, it is the bounded linear least-squares problem ``min ‖A f − b‖²`` with::

    A = [√γ W_v M; W_u]   (12×6),      b = [√γ W_v v; W_u f_d]   (12,)

which is solved **exactly** (to rounding) by the primal active-set method of Härkegård (2002), "Efficient active set
algorithms for solving constrained least squares problems in aircraft control allocation" (algorithm of QCAT's
``wls_alloc``): each iteration solves the equality-constrained sub-problem on the free rotors by Householder QR of
the free columns of ``A`` (never the normal equations, which square the condition number), takes
the longest feasible step and, at a sub-problem optimum, releases the bound with the most negative Lagrange
multiplier. It terminates at the global optimum of this strictly convex QP (``W_u > 0``) in finitely many steps,
and warm-starts from the previous working set, so at a steady demand it needs one least-squares solve.

Priorities and unit scaling (the defaults)
------------------------------------------
``W_v = diag(priority) · diag(1/m, 1/m, 1/m, 1/I_xx, 1/I_yy, 1/I_zz)``: dividing by mass and inertia turns each
wrench residual into the linear (m/s²) or angular (rad/s²) acceleration error it causes, so the axes are compared in
what the control loops feel, and the priorities are pure numbers (Smeur et al. 2017 weigh angular and thrust
accelerations the same way). The default ``priority`` is ``(100, 100, 300, 1000, 1000, 1)`` for
``[F_x, F_y, F_z, τ_x, τ_y, τ_z]``: roll/pitch torque first, then thrust ``F_z``, then lateral force, yaw last
(docs/vehicle.md §4); for the default vehicle that is ``W_v ≈ diag(150, 150, 451, 24331, 20921, 16.7)``
(1/N, 1/(N m)).
A WLS allocator trades the axes softly (it is not a strict lexicographic allocator): the squared weights set the
exchange rate, so each step between levels must beat the physical exchange rate between the two axes. Lateral
force and yaw torque trade about 1 N for 1 N m on this vehicle while ``1/m ≈ 1.5`` and ``1/I_zz ≈ 16.7``, hence the
factor 100 there; ``1/I_xx ≈ 24`` already favours roll/pitch over forces, hence the small steps above. Measured at
hover on the default vehicle with demands outside the attainable set (tests/test_allocation.py): roll/pitch keep
~2 % of their demand as error when thrust gives way, thrust ~0.5 % when lateral force does, lateral force ~1 %
when yaw does. Steeper steps sharpen this but square into the conditioning of the QP: the weight spread is
``max W_v / min W_v ≈ 1.5e3``, ``cond(AᵀA) ≈ 6e5``, which the active-set QR does not feel but the OSQP cross-check
(which works on ``AᵀA``) needs to stay accurate to 1e-10 N; at a spread of 1.5e4 OSQP's answers drift by up to 0.25 N.
``γ = 1e9`` with ``W_u = I`` (1/N) makes the ``f − f_d`` term a tie-breaker only. Because ``M`` is square and
invertible, the weighted wrench term alone already has a unique minimiser, so ``W_u`` is not needed for
regularisation, while any finite ``γ`` biases an attainable demand towards ``f_d``: the achieved wrench misses
``v`` by ``W_v⁻² M⁻ᵀ W_u² (f − f_d) / γ`` (to first order), at most 2.7e-7 (N, N m; yaw worst) at γ = 1e6 (the value
of Härkegård's examples, where ``M`` is wide) but 2.7e-10 at γ = 1e9 on the default vehicle, which is what makes
attainable demands come out exact to 1e-9. A larger γ costs the active set nothing (its QR works on ``A``, whose
conditioning the top block sets); the OSQP cross-check slows down above ~1e9.

Layout
------
:func:`wls_active_set` is the numba core (``@njit(cache=True)``) on caller-owned arrays (no allocation); the
closed-loop engine calls it from compiled code with a :class:`WlsWorkspace` made once by :func:`make_workspace`.
:class:`WlsAllocator` is the thin Python wrapper that owns the weights, the bounds, the warm-start state and returns
an :class:`AllocationResult`. This module imports only numpy and numba (it is on the tick path).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np

from .defaults import DEFAULT_GAMMA, DEFAULT_MAX_ITER, DEFAULT_PRIORITY, SATURATION_TOL

__all__ = [
    "AllocationResult", "WlsAllocator", "WlsWorkspace", "make_workspace", "wls_active_set", "wls_achieved",
    "wls_saturation", "priority_weights", "DEFAULT_PRIORITY", "DEFAULT_GAMMA", "DEFAULT_MAX_ITER",
    "SATURATION_TOL", "apply_rotor_health",
]

# Relative tolerance on the Lagrange multipliers: a multiplier counts as negative (release the bound) only below
# ``−_LAMBDA_RTOL · ‖A_j‖ · ‖d‖``, the size of its rounding error. Without it a degenerate (zero) multiplier that
# rounds negative would release and re-fix the same bound until max_iter.
_LAMBDA_RTOL = 1e-11


@dataclass(frozen=True)
class AllocationResult:
    """Outcome of one allocation.

    Attributes
    ----------
    f : (6,) float
        Rotor thrusts (N), within the bounds.
    achieved_wrench : (6,) float
        ``M f``: the body wrench ``[F_x, F_y, F_z, τ_x, τ_y, τ_z]`` (N, N m, FRD) these thrusts really produce
        (with the per-rotor effectiveness in force). Differs from the demand when the demand is not attainable.
    saturated_low, saturated_high : (6,) bool
        Rotor at its lower / upper bound (within :data:`SATURATION_TOL`). A rotor with equal bounds (failed: upper
        bound 0) is flagged on the side it pushes against: ``saturated_high`` when the optimum wants more thrust.
    iterations : int
        Active-set iterations (least-squares solves) used; OSQP: ADMM iterations.
    exact : bool
        True when the solver certified optimality (active set: KKT conditions met before ``max_iter``; OSQP:
        solved and polished). When False, ``f`` is still feasible (bounded) but may be sub-optimal.
    """

    f: np.ndarray
    achieved_wrench: np.ndarray
    saturated_low: np.ndarray
    saturated_high: np.ndarray
    iterations: int
    exact: bool


class WlsWorkspace(NamedTuple):
    """Scratch arrays of :func:`wls_active_set` for ``k`` wrench axes and ``n`` rotors (``r = k + n`` rows).

    Attributes
    ----------
    A : (r, n)  stacked matrix ``[√γ W_v M; W_u]``
    b : (r,)    stacked target ``[√γ W_v v; W_u f_d]``
    d : (r,)    residual ``b − A f``
    R : (r, n)  free columns of ``A``, overwritten by their Householder QR
    rhs : (r,)  ``d``, overwritten by ``Qᵀ d``; its head holds the free-rotor step after back substitution
    p : (n,)    full step (zero on the working set)
    """

    A: np.ndarray
    b: np.ndarray
    d: np.ndarray
    R: np.ndarray
    rhs: np.ndarray
    p: np.ndarray


def make_workspace(n_axes: int = 6, n_rotors: int = 6) -> WlsWorkspace:
    """Allocate a :class:`WlsWorkspace` (once, outside the tick loop)."""
    r = n_axes + n_rotors
    return WlsWorkspace(
        A=np.zeros((r, n_rotors)), b=np.zeros(r), d=np.zeros(r), R=np.zeros((r, n_rotors)), rhs=np.zeros(r),
        p=np.zeros(n_rotors),
    )


# ---- numba core ----------------------------------------------------------------------------------------------------

@numba.njit(cache=True)
def _residual(A, b, f, d):
    """``d ← b − A f``."""
    r, n = A.shape
    for i in range(r):
        s = b[i]
        for j in range(n):
            s -= A[i, j] * f[j]
        d[i] = s


@numba.njit(cache=True)
def _is_fixed(lb, ub, j):
    """Rotor ``j`` has no freedom (``lb ≥ ub``, e.g. failed: upper bound 0): it never leaves the working set."""
    return lb[j] >= ub[j]


@numba.njit(cache=True)
def _free_lstsq(A, wset, lb, ub, d, R, rhs, p):
    """Step ``p`` minimising ``‖A_free p_free − d‖`` (``p`` = 0 on the working set), by Householder QR.

    Returns the number of free rotors. ``A_free`` has full column rank because ``W_u > 0``.
    """
    r, n = A.shape
    nf = 0
    for j in range(n):
        if wset[j] == 0 and not _is_fixed(lb, ub, j):
            for i in range(r):
                R[i, nf] = A[i, j]
            nf += 1
    for i in range(r):
        rhs[i] = d[i]
    # Householder QR, applying each reflector to the remaining columns and to rhs as it is formed.
    for c in range(nf):
        norm2 = 0.0
        for i in range(c, r):
            norm2 += R[i, c] * R[i, c]
        norm = np.sqrt(norm2)
        if norm == 0.0:
            continue  # a zero column cannot occur with W_u > 0; leave the step component at 0 below
        alpha = -norm if R[c, c] >= 0.0 else norm
        v0 = R[c, c] - alpha  # reflector v = [v0, R[c+1:, c]]
        vtv = v0 * v0 + (norm2 - R[c, c] * R[c, c])
        R[c, c] = alpha
        if vtv == 0.0:
            continue
        for k in range(c + 1, nf):
            s = v0 * R[c, k]
            for i in range(c + 1, r):
                s += R[i, c] * R[i, k]
            s *= 2.0 / vtv
            R[c, k] -= s * v0
            for i in range(c + 1, r):
                R[i, k] -= s * R[i, c]
        s = v0 * rhs[c]
        for i in range(c + 1, r):
            s += R[i, c] * rhs[i]
        s *= 2.0 / vtv
        rhs[c] -= s * v0
        for i in range(c + 1, r):
            rhs[i] -= s * R[i, c]
    # back substitution R[:nf, :nf] x = rhs[:nf], in place in rhs
    for c in range(nf - 1, -1, -1):
        s = rhs[c]
        for k in range(c + 1, nf):
            s -= R[c, k] * rhs[k]
        rhs[c] = s / R[c, c] if R[c, c] != 0.0 else 0.0
    k = 0
    for j in range(n):
        if wset[j] == 0 and not _is_fixed(lb, ub, j):
            p[j] = rhs[k]
            k += 1
        else:
            p[j] = 0.0
    return nf


# A numba kernel of 136 lines (40 of them its docstring) that stays whole: it is Härkegård's active-set iteration read
# as one algorithm (stack the problem, feasible start, then per iteration: free least squares, full step and the
# multiplier test, or the blocked step). Its helpers (_free_lstsq, _residual, _is_fixed) already hold the linear
# algebra; what remains shares f, the working set and the residual across the branches and the loop's two exits.
@numba.njit(cache=True)
def wls_active_set(M, v, f_d, lb, ub, wv, wu, gamma, f, wset, ws, max_iter):
    """Solve the bounded WLS allocation exactly by Härkegård's active-set method, warm-started, in place.

    Parameters
    ----------
    M : (k, n) float
        Effectiveness matrix (wrench per unit rotor thrust: N/N, N m/N), per-rotor multipliers already applied.
    v : (k,) float
        Demanded body wrench ``[F_x, F_y, F_z, τ_x, τ_y, τ_z]`` (N, N m, FRD).
    f_d : (n,) float
        Preferred rotor thrusts (N). May alias ``f`` (use the previous solution): it is read before ``f`` changes.
    lb, ub : (n,) float
        Rotor thrust bounds (N), ``lb ≤ ub``. ``lb == ub`` fixes a rotor (failed rotor: both 0).
    wv : (k,) float
        Diagonal of ``W_v`` (> 0; units 1/N and 1/(N m) as the caller scales them).
    wu : (n,) float
        Diagonal of ``W_u`` (> 0, 1/N).
    gamma : float
        Weight ``γ > 0`` of the wrench error.
    f : (n,) float, in/out
        On entry the warm start (previous solution; clipped to the bounds); on exit the solution (N).
    wset : (n,) int8, in/out
        Working set: −1 at lower bound, +1 at upper bound, 0 free. On entry the previous working set (all 0 for
        a cold start); on exit the optimal one, with fixed rotors signed by the side they push against.
    ws : WlsWorkspace
        Scratch arrays from :func:`make_workspace`.
    max_iter : int
        Cap on iterations (least-squares solves).

    Returns
    -------
    iterations : int
        Least-squares solves used (1 when the warm start's working set was already optimal).
    exact : bool
        True when the KKT conditions hold at exit; False if ``max_iter`` was hit (``f`` is then feasible but
        sub-optimal) or ``v`` is not finite (``f`` is then the clipped warm start, unchanged otherwise).
    """
    A, b, d, R, rhs, p = ws.A, ws.b, ws.d, ws.R, ws.rhs, ws.p
    k, n = M.shape
    r = k + n
    for i in range(k):
        if not np.isfinite(v[i]):
            for j in range(n):
                f[j] = min(max(f[j], lb[j]), ub[j]) if np.isfinite(f[j]) else lb[j]
            return 0, False
    # stacked problem; b reads f_d before f is touched (f_d may alias f)
    sg = np.sqrt(gamma)
    for i in range(k):
        s = sg * wv[i]
        for j in range(n):
            A[i, j] = s * M[i, j]
        b[i] = s * v[i]
    for i in range(n):
        for j in range(n):
            A[k + i, j] = 0.0
        A[k + i, i] = wu[i]
        b[k + i] = wu[i] * f_d[i]
    # a feasible start consistent with the working set
    for j in range(n):
        if _is_fixed(lb, ub, j):
            wset[j] = -1
            f[j] = lb[j]
        elif wset[j] < 0:
            wset[j] = -1
            f[j] = lb[j]
        elif wset[j] > 0:
            wset[j] = 1
            f[j] = ub[j]
        else:
            fj = f[j] if np.isfinite(f[j]) else f_d[j]
            f[j] = min(max(fj, lb[j]), ub[j]) if np.isfinite(fj) else lb[j]
    _residual(A, b, f, d)

    for it in range(1, max_iter + 1):
        _free_lstsq(A, wset, lb, ub, d, R, rhs, p)
        feasible = True
        for j in range(n):
            if p[j] != 0.0:
                fo = f[j] + p[j]
                if fo < lb[j] or fo > ub[j]:
                    feasible = False
                    break
        if feasible:
            for j in range(n):
                f[j] += p[j]
            _residual(A, b, f, d)
            dnorm = 0.0
            for i in range(r):
                dnorm += d[i] * d[i]
            dnorm = np.sqrt(dnorm)
            lam_min = 0.0
            i_neg = -1
            for j in range(n):
                if wset[j] == 0:
                    continue
                g = 0.0  # (A_j)ᵀ d = minus the gradient of ½‖A f − b‖² along rotor j
                cn = 0.0
                for i in range(r):
                    g += A[i, j] * d[i]
                    cn += A[i, j] * A[i, j]
                if _is_fixed(lb, ub, j):
                    wset[j] = 1 if g > 0.0 else -1
                    continue
                lam = wset[j] * g
                if lam < -_LAMBDA_RTOL * np.sqrt(cn) * dnorm and lam < lam_min:
                    lam_min = lam
                    i_neg = j
            if i_neg < 0:
                return it, True
            wset[i_neg] = 0
        else:
            # longest step along p that keeps every free rotor within its bounds; the blocking rotor joins the set
            alpha = np.inf
            i_alpha = -1
            for j in range(n):
                if p[j] < 0.0:
                    dist = (lb[j] - f[j]) / p[j]
                elif p[j] > 0.0:
                    dist = (ub[j] - f[j]) / p[j]
                else:
                    continue
                if dist < alpha:
                    alpha = dist
                    i_alpha = j
            alpha = min(max(alpha, 0.0), 1.0)
            for j in range(n):
                if p[j] != 0.0:
                    f[j] = min(max(f[j] + alpha * p[j], lb[j]), ub[j])
            if p[i_alpha] < 0.0:
                f[i_alpha] = lb[i_alpha]
                wset[i_alpha] = -1
            else:
                f[i_alpha] = ub[i_alpha]
                wset[i_alpha] = 1
            _residual(A, b, f, d)
    return max_iter, False


@numba.njit(cache=True)
def wls_achieved(M, f, out):
    """``out ← M f``: the wrench (N, N m, FRD) the thrusts ``f`` (N) produce. Shapes (k, n), (n,), (k,)."""
    k, n = M.shape
    for i in range(k):
        s = 0.0
        for j in range(n):
            s += M[i, j] * f[j]
        out[i] = s


@numba.njit(cache=True)
def wls_saturation(f, lb, ub, wset, low, high):
    """Saturation flags of thrusts ``f`` (n,) within ``lb ≤ f ≤ ub`` (N), written into ``low``/``high`` (n,) bool.

    A rotor within :data:`SATURATION_TOL` of a bound is saturated there. A rotor with ``lb == ub`` (failed) is
    flagged on the side its working-set sign ``wset`` gives: ``high`` when the optimum wants more thrust
    (``wset > 0``), else ``low``.
    """
    for j in range(f.shape[0]):
        if lb[j] >= ub[j]:
            high[j] = wset[j] > 0
            low[j] = not high[j]
        else:
            low[j] = f[j] <= lb[j] + SATURATION_TOL
            high[j] = f[j] >= ub[j] - SATURATION_TOL


@numba.njit(cache=True)
def _allocate_report(M, v, f_d, lb, ub, wv, wu, gamma, f, wset, ws, max_iter):
    """:func:`wls_active_set`, then fresh copies of ``f``, ``M f`` and the saturation flags (one dispatch)."""
    iterations, exact = wls_active_set(M, v, f_d, lb, ub, wv, wu, gamma, f, wset, ws, max_iter)
    n = f.shape[0]
    f_out = f.copy()
    wrench = np.empty(M.shape[0])
    wls_achieved(M, f, wrench)
    low = np.empty(n, dtype=np.bool_)
    high = np.empty(n, dtype=np.bool_)
    wls_saturation(f, lb, ub, wset, low, high)
    return iterations, exact, f_out, wrench, low, high


# ---- Python wrapper ------------------------------------------------------------------------------------------------

def apply_rotor_health(m_nominal: np.ndarray, lb: np.ndarray, ub: np.ndarray, scale: np.ndarray,
                       failed: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The allocation problem of a vehicle with damaged or failed rotors: ``(M, lb, ub)``, new arrays.

    Column j of ``m_nominal`` is scaled by ``scale[j]`` (1 nominal, e.g. 0.7 for a damaged propeller); a failed rotor
    (``failed[j]``) gets the bounds ``[0, 0]``: it has no range, so the active set fixes it.
    """
    m = np.ascontiguousarray(m_nominal * np.asarray(scale, dtype=float)[None, :])
    dead = np.asarray(failed, dtype=bool)
    return m, np.where(dead, 0.0, lb), np.where(dead, 0.0, ub)


def priority_weights(mass: float, inertia: tuple[float, float, float] | np.ndarray,
                     priority: tuple[float, ...] | np.ndarray = DEFAULT_PRIORITY) -> np.ndarray:
    """``W_v`` diagonal (6,): ``priority / [m, m, m, I_xx, I_yy, I_zz]`` (1/kg, 1/(kg m²)).

    The division turns force residuals (N) into accelerations (m/s²) and torque residuals (N m) into angular
    accelerations (rad/s²), so ``priority`` compares the axes in what the loops feel.
    """
    scale = np.array([mass, mass, mass, *np.asarray(inertia, dtype=float)], dtype=float)
    pr = np.asarray(priority, dtype=float)
    if pr.shape != (6,) or np.any(~np.isfinite(pr)) or np.any(pr <= 0.0):
        raise ValueError(f"priority: expected 6 positive finite numbers, got {priority!r}")
    return pr / scale


def _vector(name: str, value, n: int, positive: bool = False) -> np.ndarray:
    arr = np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy()
    if np.any(~np.isfinite(arr)):
        raise ValueError(f"{name}: expected {n} finite numbers, got {value!r}")
    if positive and np.any(arr <= 0.0):
        raise ValueError(f"{name}: expected {n} positive numbers, got {value!r}")
    return arr


class WlsAllocator:
    """Bounded WLS allocation by the exact active-set core :func:`wls_active_set`, warm-started between calls.

    Parameters
    ----------
    effectiveness : (6, 6) float
        Nominal effectiveness matrix ``M`` (body wrench per rotor thrust, FRD), e.g.
        :func:`fahex_sitl.model.geometry.effectiveness_matrix`.
    f_min, f_max : float or (6,) float
        Rotor thrust bounds (N).
    wv : (6,) float
        Diagonal of ``W_v`` (> 0). See :func:`priority_weights` and :meth:`from_vehicle` for the defaults.
    wu : float or (6,) float, optional
        Diagonal of ``W_u`` (> 0, 1/N). Default 1.
    gamma : float, optional
        ``γ > 0``. Default :data:`DEFAULT_GAMMA`.
    f_preferred : (6,) float or "previous", optional
        Preferred thrusts ``f_d`` (N), or ``"previous"`` to prefer the last solution (smooth thrust changes when
        saturated). Default: ``f_init``.
    f_init : (6,) float, optional
        Warm start of the first call and of :meth:`reset` (N); default the middle of the bounds. Pass the hover
        thrusts (as :meth:`from_vehicle` does).
    max_iter : int, optional
        Cap on active-set iterations per call. Default :data:`DEFAULT_MAX_ITER`.
    """

    def __init__(self, effectiveness: np.ndarray, f_min: float | np.ndarray, f_max: float | np.ndarray, *,
                 wv: np.ndarray, wu: float | np.ndarray = 1.0, gamma: float = DEFAULT_GAMMA,
                 f_preferred: np.ndarray | str | None = None, f_init: np.ndarray | None = None,
                 max_iter: int = DEFAULT_MAX_ITER):
        m = np.array(effectiveness, dtype=float)
        if m.shape != (6, 6) or np.any(~np.isfinite(m)):
            raise ValueError(f"effectiveness: expected a finite 6×6 matrix, got shape {m.shape}")
        self._m_nominal = m
        self._lb_nominal = _vector("f_min", f_min, 6)
        self._ub_nominal = _vector("f_max", f_max, 6)
        if np.any(self._lb_nominal > self._ub_nominal):
            raise ValueError(f"f_min/f_max: need f_min ≤ f_max, got {f_min!r} / {f_max!r}")
        self.wv = _vector("wv", wv, 6, positive=True)
        self.wu = _vector("wu", wu, 6, positive=True)
        if not (np.isfinite(gamma) and gamma > 0.0):
            raise ValueError(f"gamma: expected a positive number, got {gamma!r}")
        self.gamma = float(gamma)
        if int(max_iter) < 1:
            raise ValueError(f"max_iter: expected an integer ≥ 1, got {max_iter!r}")
        self.max_iter = int(max_iter)
        mid = 0.5 * (self._lb_nominal + self._ub_nominal)
        self._f_init = mid if f_init is None else _vector("f_init", f_init, 6)
        if isinstance(f_preferred, str):
            if f_preferred != "previous":
                raise ValueError(f"f_preferred: expected 6 thrusts (N) or 'previous', got {f_preferred!r}")
            self._prefer_previous = True
            self.f_preferred = self._f_init.copy()
        else:
            self._prefer_previous = False
            self.f_preferred = self._f_init.copy() if f_preferred is None else _vector("f_preferred", f_preferred, 6)
        self.workspace = make_workspace(6, 6)
        self._rotor_scale = np.ones(6)
        self.effectiveness = m.copy()
        self.lb = self._lb_nominal.copy()
        self.ub = self._ub_nominal.copy()
        self.f = np.empty(6)
        self.working_set = np.zeros(6, dtype=np.int8)
        self.reset()

    @classmethod
    def from_vehicle(cls, vehicle, *, priority: tuple[float, ...] | np.ndarray = DEFAULT_PRIORITY,
                     wv: np.ndarray | None = None, **kwargs) -> "WlsAllocator":
        """Allocator for a :class:`~fahex_sitl.model.vehicle.VehicleConfig`: its ``M``, thrust bounds and hover start.

        ``W_v`` is :func:`priority_weights` of the vehicle's mass and inertia unless ``wv`` is given; other keyword
        arguments go to the constructor (``f_init`` and ``f_preferred`` default to the hover thrusts).
        """
        from ..model.geometry import effectiveness_matrix, hover_thrusts

        hover = hover_thrusts(vehicle)
        kwargs.setdefault("f_init", hover)
        wv_ = priority_weights(vehicle.mass, vehicle.inertia, priority) if wv is None else wv
        return cls(effectiveness_matrix(vehicle), vehicle.f_min, vehicle.f_max, wv=wv_, **kwargs)

    # ---- state ------------------------------------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the warm start: ``f ← f_init``, empty working set (rotor health is kept)."""
        self.f[:] = np.clip(self._f_init, self.lb, self.ub)
        self.working_set[:] = 0
        if self._prefer_previous:
            self.f_preferred[:] = self._f_init

    def set_rotor_health(self, scale: np.ndarray | None = None, failed: np.ndarray | None = None) -> None:
        """Per-rotor effectiveness multipliers and failures (for rotor-failure scenarios).

        Parameters
        ----------
        scale : (6,) float ≥ 0, optional
            Column multipliers of ``M`` (1 = nominal, e.g. 0.7 for a damaged propeller). Default all 1.
        failed : (6,) bool, optional
            Failed rotors get the bounds ``[0, 0]`` (upper bound 0). Default none.
        """
        s = np.ones(6) if scale is None else _vector("scale", scale, 6)
        if np.any(s < 0.0):
            raise ValueError(f"scale: expected 6 numbers ≥ 0, got {scale!r}")
        dead = np.zeros(6, dtype=bool) if failed is None else np.broadcast_to(np.asarray(failed, dtype=bool), (6,))
        self._rotor_scale = s
        self.effectiveness[:], self.lb[:], self.ub[:] = apply_rotor_health(self._m_nominal, self._lb_nominal,
                                                                           self._ub_nominal, s, dead)

    def fail_rotor(self, index: int) -> None:
        """Mark rotor ``index`` (0-based) failed: bounds ``[0, 0]``; other rotors keep their current health."""
        if not 0 <= int(index) < 6:
            raise ValueError(f"index: expected a rotor 0..5, got {index!r}")
        failed = self.ub <= 0.0
        failed[int(index)] = True
        self.set_rotor_health(self._rotor_scale, failed)

    def kernel_args(self) -> tuple:
        """``(M, f_d, lb, ub, wv, wu, gamma, f, working_set, workspace, max_iter)`` for calling
        :func:`wls_active_set` ``(M, v, f_d, ...)`` from compiled code; the arrays are this allocator's own
        (``f_d`` is ``f`` itself when preferring the previous solution)."""
        f_d = self.f if self._prefer_previous else self.f_preferred
        return (self.effectiveness, f_d, self.lb, self.ub, self.wv, self.wu, self.gamma, self.f,
                self.working_set, self.workspace, self.max_iter)

    # ---- allocation -------------------------------------------------------------------------------------------------
    def allocate(self, v: np.ndarray) -> AllocationResult:
        """Rotor thrusts for the demanded body wrench ``v`` (6,) ``[F_x, F_y, F_z, τ_x, τ_y, τ_z]`` (N, N m, FRD)."""
        v = np.ascontiguousarray(v, dtype=float)
        if v.shape != (6,):
            raise ValueError(f"v: expected a (6,) wrench, got shape {v.shape}")
        f_d = self.f if self._prefer_previous else self.f_preferred
        iters, exact, f, wrench, low, high = _allocate_report(
            self.effectiveness, v, f_d, self.lb, self.ub, self.wv, self.wu, self.gamma, self.f, self.working_set,
            self.workspace, self.max_iter)
        return AllocationResult(f=f, achieved_wrench=wrench, saturated_low=low, saturated_high=high,
                                iterations=int(iters), exact=bool(exact))
