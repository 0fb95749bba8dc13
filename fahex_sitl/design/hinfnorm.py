"""H∞ norm of continuous-time LTI systems by the Hamiltonian level-set iteration.

For a stable :math:`G(s) = C (sI - A)^{-1} B + D` the H∞ norm (paper Eq. (10)) is
:math:`\\|G\\|_\\infty = \\sup_\\omega \\bar\\sigma(G(j\\omega))`.  For :math:`\\gamma > \\bar\\sigma(D)`
let :math:`R = \\gamma^2 I - D^T D` and

.. math::

    H(\\gamma) = \\begin{bmatrix} A + B R^{-1} D^T C & B R^{-1} B^T \\\\
                 -C^T (I + D R^{-1} D^T) C & -(A + B R^{-1} D^T C)^T \\end{bmatrix}.

Then :math:`\\gamma` is a singular value of :math:`G(j\\omega)` iff :math:`j\\omega` is an eigenvalue
of :math:`H(\\gamma)` (Boyd, Balakrishnan & Kabamba 1989).  The iteration of Boyd & Balakrishnan
(1990) / Bruinsma & Steinbuch (1990) keeps a lower bound :math:`\\gamma_{lb}` (a value actually
attained at a frequency), finds the imaginary-axis eigenvalues :math:`j\\omega_i` of
:math:`H((1 + 2\\,\\mathrm{tol})\\gamma_{lb})`, evaluates :math:`\\bar\\sigma` at the midpoints of
consecutive :math:`\\omega_i` and raises :math:`\\gamma_{lb}` to the largest value; when no eigenvalue
is left on the axis, :math:`\\|G\\|_\\infty \\in [\\gamma_{lb}, (1 + 2\\,\\mathrm{tol})\\gamma_{lb}]`.
Convergence is quadratic.  The start uses :math:`\\bar\\sigma` at 0, at ∞ (:math:`\\bar\\sigma(D)`) and
at the pole frequencies :math:`|\\lambda_i|` and :math:`\\operatorname{Im}\\lambda_i` (Bruinsma &
Steinbuch), which catches the narrow peaks of lightly damped modes.

References
----------
- S. Boyd, V. Balakrishnan, P. Kabamba, "A bisection method for computing the H∞ norm of a transfer
  matrix and related problems", Math. Control Signals Systems 2 (1989) 207–219.
- S. Boyd, V. Balakrishnan, "A regularity result for the singular values of a transfer matrix and a
  quadratically convergent algorithm for computing its L∞-norm", Systems & Control Letters 15 (1990).
- N. A. Bruinsma, M. Steinbuch, "A fast algorithm to compute the H∞-norm of a transfer function
  matrix", Systems & Control Letters 14 (1990) 287–293 (the algorithm of SLICOT AB13DD).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from .lti import StateSpace, freqresp

__all__ = ["hinf_norm", "channel_norms", "sigma_max", "Channel"]

Channel = tuple[Sequence[int], Sequence[int]]
"""A closed-loop channel: (input indices into ``w``, output indices into ``z``)."""

#: eigenvalues of H with |Re λ| <= _IMAG_TOL·|λ| are treated as imaginary; false positives only cost
#: one extra evaluation, false negatives would under-report the norm, so the test is generous
_IMAG_TOL = 1e-5
#: modal evaluation of G(jω) is used when cond(V) of the eigenvector matrix is below this
_MODAL_COND = 1e5


class _FreqEval:
    """Fast repeated evaluation of :math:`\\bar\\sigma(G(j\\omega))` for one system.

    Uses the eigendecomposition :math:`A = V \\Lambda V^{-1}` when it is well conditioned
    (:math:`G(j\\omega) = C V (j\\omega - \\Lambda)^{-1} V^{-1} B + D`, O(n·ny·nu) per frequency),
    otherwise a batched linear solve.
    """

    __slots__ = ("A", "B", "C", "D", "lam", "M", "modal", "siso", "sD", "kind")

    def __init__(
        self,
        A: NDArray,
        B: NDArray,
        C: NDArray,
        D: NDArray,
        lam: NDArray | None = None,
        V: NDArray | None = None,
        Vinv: NDArray | None = None,
    ) -> None:
        self.A, self.B, self.C, self.D = A, B, C, D
        self.siso = D.shape == (1, 1)
        self.sD = _sv_max(D)
        k = min(D.shape)
        self.kind = "vec" if k == 1 else ("2x2" if k == 2 else "svd")
        self.modal = False
        n = A.shape[0]
        if n and (lam is None or V is None):
            lam, V = np.linalg.eig(A)
            Vinv = None
        self.lam = lam if n else np.zeros(0, complex)
        if n:
            if Vinv is None:
                c = np.linalg.cond(V)
                if np.isfinite(c) and c < _MODAL_COND:
                    Vinv = np.linalg.inv(V)
            if Vinv is not None:
                self.modal = True
                # residues: G(jw) = D + sum_k M_k / (jw - lam_k), M_k = (C V)[:, k] (V^-1 B)[k, :]
                CV = C @ V
                WB = Vinv @ B
                self.M = (CV.T[:, :, None] * WB[:, None, :]).reshape(n, -1)

    def resp(self, w: NDArray) -> NDArray:
        """:math:`G(j\\omega)`, shape (nw, ny, nu); ``w`` may contain ``inf``."""
        if not self.modal:
            return freqresp(self.A, self.B, self.C, self.D, w)
        D = self.D
        out = np.empty((w.size, *D.shape), dtype=complex)
        out[:] = D
        fin = np.isfinite(w)
        wf = w[fin] if not fin.all() else w
        if wf.size == 0:
            return out
        r = 1.0 / (1j * wf[:, None] - self.lam[None, :])  # (nw, n)
        G = (r @ self.M).reshape(wf.size, *D.shape)
        if fin.all():
            out += G
        else:
            out[fin] += G
        return out

    def sigma(self, w: NDArray) -> NDArray:
        """:math:`\\bar\\sigma(G(j\\omega))`, shape (nw,)."""
        G = self.resp(w)
        if self.siso:
            return np.abs(G[:, 0, 0])
        if self.kind == "vec":
            return np.sqrt(np.sum(G.real**2 + G.imag**2, axis=(1, 2)))
        if self.kind == "2x2":
            # largest eigenvalue of the 2x2 Hermitian Gram matrix, in closed form
            if G.shape[1] == 2:
                r0, r1 = G[:, 0, :], G[:, 1, :]
            else:
                r0, r1 = G[:, :, 0], G[:, :, 1]
            a = np.sum(r0.real**2 + r0.imag**2, axis=1)
            c = np.sum(r1.real**2 + r1.imag**2, axis=1)
            b = np.sum(r0 * r1.conj(), axis=1)
            h = 0.5 * (a - c)
            return np.sqrt(0.5 * (a + c) + np.sqrt(h * h + b.real**2 + b.imag**2))
        return np.linalg.svd(G, compute_uv=False)[:, 0]


def _sv_max(D: NDArray) -> float:
    if D.size == 0:
        return 0.0
    if D.shape[0] == 1 or D.shape[1] == 1:
        return float(np.sqrt(np.sum(D * D)))
    return float(np.linalg.norm(D, 2))


def _hamiltonian(A: NDArray, B: NDArray, C: NDArray, D: NDArray, gam: float, Dzero: bool) -> NDArray:
    n = A.shape[0]
    H = np.empty((2 * n, 2 * n))
    if Dzero:
        Ah = A
        BRB = (B @ B.T) / gam**2
        CQC = C.T @ C
    else:
        R = gam**2 * np.eye(D.shape[1]) - D.T @ D
        RiDt = np.linalg.solve(R, D.T)  # R^{-1} D^T
        Ah = A + B @ (RiDt @ C)
        BRB = B @ np.linalg.solve(R, B.T)
        CQC = C.T @ C + (C.T @ D) @ (RiDt @ C)
    H[:n, :n] = Ah
    H[:n, n:] = BRB
    H[n:, :n] = -CQC
    H[n:, n:] = -Ah.T
    return H


def _pencil(A: NDArray, B: NDArray, C: NDArray, D: NDArray, gam: float) -> tuple[NDArray, NDArray]:
    """Extended Hamiltonian pencil :math:`M - sE` (no inverse of :math:`\\gamma^2 I - D^T D`).

    With unknowns ``(x, p, u, y)``: :math:`s x = A x + B u`, :math:`s p = -A^T p - C^T y`,
    :math:`0 = C x + D u - \\gamma y`, :math:`0 = B^T p + D^T y - \\gamma u`; its finite eigenvalues are
    those of :math:`H(\\gamma)`.
    """
    n, m, p = A.shape[0], B.shape[1], C.shape[0]
    N = 2 * n + m + p
    M = np.zeros((N, N))
    M[:n, :n] = A
    M[:n, 2 * n : 2 * n + m] = B
    M[n : 2 * n, n : 2 * n] = -A.T
    M[n : 2 * n, 2 * n + m :] = -C.T
    M[2 * n : 2 * n + p, :n] = C
    M[2 * n : 2 * n + p, 2 * n : 2 * n + m] = D
    M[2 * n : 2 * n + p, 2 * n + m :] = -gam * np.eye(p)
    M[2 * n + p :, n : 2 * n] = B.T
    M[2 * n + p :, 2 * n : 2 * n + m] = -gam * np.eye(m)
    M[2 * n + p :, 2 * n + m :] = D.T
    E = np.zeros((N, N))
    E[: 2 * n, : 2 * n] = np.eye(2 * n)
    return M, E


def _crossings(
    A: NDArray, B: NDArray, C: NDArray, D: NDArray, gam: float, Dzero: bool, sD: float | None = None
) -> NDArray:
    """Sorted nonnegative ω where γ is a singular value of G(jω) (imaginary eigenvalues of H(γ)).

    The Hamiltonian matrix is used unless γ is within a factor 1.05 of :math:`\\bar\\sigma(D)`, where
    :math:`R = \\gamma^2 I - D^T D` is ill-conditioned and the eigenvalues of :math:`H` lose their
    accuracy; there the extended pencil is solved by QZ instead.
    """
    if not Dzero and gam < 1.05 * (_sv_max(D) if sD is None else sD):
        M, E = _pencil(A, B, C, D, gam)
        ev = scipy.linalg.eigvals(M, E, check_finite=False)
        ev = ev[np.isfinite(ev)]
    else:
        ev = np.linalg.eigvals(_hamiltonian(A, B, C, D, gam, Dzero))
    mag = np.abs(ev)
    mask = np.abs(ev.real) <= _IMAG_TOL * np.maximum(mag, 1e-300)
    if not mask.any():
        return np.zeros(0)
    return np.unique(np.abs(ev.imag[mask]))


def _level_set(
    ev: _FreqEval, tol: float, w_guess: NDArray | None = None, max_iter: int = 60
) -> tuple[float, float]:
    """Bruinsma–Steinbuch iteration on a prepared evaluator; returns (γ_lb, ω_peak)."""
    A, B, C, D = ev.A, ev.B, ev.C, ev.D
    sD = ev.sD
    n = A.shape[0]
    if n == 0:
        return sD, 0.0
    lam = ev.lam
    pos = lam[lam.imag > 0]
    cand = [np.zeros(1), np.abs(lam), pos.imag]
    if w_guess is not None:
        cand.append(np.asarray(w_guess, dtype=float).ravel())
    wc = np.concatenate(cand)
    wc = wc[np.isfinite(wc)]
    s = ev.sigma(wc)
    j = int(np.argmax(s))
    if s[j] > sD:
        g_lb, w_pk = float(s[j]), float(wc[j])
    else:
        g_lb, w_pk = sD, np.inf
    if g_lb == 0.0:
        return 0.0, 0.0
    Dzero = not np.any(D)
    for _ in range(max_iter):
        gam = (1.0 + 2.0 * tol) * g_lb
        w = _crossings(A, B, C, D, gam, Dzero, sD)
        if w.size == 0:
            break
        pts = [w[:1] * 0.0] if w[0] > 0 else []
        if w.size > 1:
            pts.append(0.5 * (w[:-1] + w[1:]))
            lo = w[:-1]
            ok = lo > 0
            pts.append(np.sqrt(lo[ok] * w[1:][ok]))
        if not pts:
            break
        pts = np.concatenate(pts)
        s = ev.sigma(pts)
        j = int(np.argmax(s))
        if s[j] <= g_lb:
            break  # no point above the bound: the crossings were spurious/at tolerance level
        g_lb, w_pk = float(s[j]), float(pts[j])
    return g_lb, w_pk


def hinf_norm(sys: StateSpace, tol: float = 1e-9) -> tuple[float, float]:
    """H∞ norm of a continuous-time system (paper Eq. (10)).

    Parameters
    ----------
    sys : StateSpace
        Continuous-time system; any D, MIMO.
    tol : float
        Relative accuracy: the true norm lies in ``[gamma, (1 + 2 tol) gamma]``.

    Returns
    -------
    gamma : float
        :math:`\\|G\\|_\\infty` (``inf`` if some pole has :math:`\\operatorname{Re}\\lambda \\ge 0`).
    omega_peak : float
        A frequency (rad/s) where :math:`\\bar\\sigma(G(j\\omega)) = \\gamma` (``inf`` if the supremum is
        :math:`\\bar\\sigma(D)` at infinite frequency, ``nan`` for unstable systems).
    """
    if sys.nx == 0:
        return _sv_max(sys.D), 0.0
    if sys.spectral_abscissa() >= 0.0:
        return np.inf, np.nan
    return _level_set(_FreqEval(sys.A, sys.B, sys.C, sys.D), tol)


def sigma_max(sys: StateSpace, w: ArrayLike) -> NDArray:
    """Largest singular value :math:`\\bar\\sigma(G(j\\omega))` on a frequency grid, shape (nw,)."""
    w = np.atleast_1d(np.asarray(w, dtype=float))
    return _FreqEval(sys.A, sys.B, sys.C, sys.D).sigma(w)


def channel_norms(sys: StateSpace, channels: Sequence[Channel], tol: float = 1e-9) -> tuple[NDArray, NDArray]:
    """H∞ norms of several input→output channels of one system (paper Eq. (12)).

    Parameters
    ----------
    sys : StateSpace
        Typically the closed loop :math:`\\mathcal F_l(P, K)` from ``w`` to ``z``.
    channels : sequence of (inputs, outputs)
        Index lists into the inputs and outputs of ``sys``, e.g. ``([0], [0])`` for r → z1.
    tol : float
        Relative accuracy of each norm.

    Returns
    -------
    norms : ndarray, shape (n_channels,)
    omega_peak : ndarray, shape (n_channels,)
    """
    norms = np.empty(len(channels))
    wpk = np.empty(len(channels))
    if sys.nx and sys.spectral_abscissa() >= 0.0:
        norms[:] = np.inf
        wpk[:] = np.nan
        return norms, wpk
    lam, V = (np.linalg.eig(sys.A) if sys.nx else (None, None))
    Vinv = None
    if sys.nx:
        c = np.linalg.cond(V)
        Vinv = np.linalg.inv(V) if np.isfinite(c) and c < _MODAL_COND else None
    for k, (ins, outs) in enumerate(channels):
        i = np.asarray(ins, dtype=int)
        o = np.asarray(outs, dtype=int)
        B, C, D = sys.B[:, i], sys.C[o, :], sys.D[np.ix_(o, i)]
        if Vinv is None and sys.nx:
            ev = _FreqEval(sys.A, B, C, D)  # triggers the solve path with its own eig
            ev.modal = False
        else:
            ev = _FreqEval(sys.A, B, C, D, lam, V, Vinv)
        norms[k], wpk[k] = _level_set(ev, tol)
    return norms, wpk


def _local_peaks(
    ev: _FreqEval,
    level: float,
    w_top: float,
    g_top: float,
    per_decade: int = 12,
    per_interval: int = 4,
    max_rounds: int = 8,
) -> list[tuple[float, float]]:
    """Local maxima of :math:`\\bar\\sigma(G(j\\omega))` above ``level``.

    The intervals where :math:`\\bar\\sigma > \\text{level}` come from the imaginary eigenvalues at
    that level (:func:`_crossings`); the last one is unbounded when :math:`\\bar\\sigma(D) > \\text{level}`
    and then ω = ∞ is a piece of its own.  Each interval is scanned on a log grid (``per_decade``
    points per decade, which separates peaks 1.2× apart on a plateau); the best
    ``per_interval`` grid maxima are refined by a vectorised grid contraction (17 points, 8× per round)
    down to 1 % of ω and a final parabolic step.
    The known global peak ``(w_top, g_top)`` is always the first entry; near-duplicates are dropped.

    Returns
    -------
    list of (omega, sigma)
    """
    peaks = [(float(w_top), float(g_top))]
    if ev.A.shape[0] == 0:
        return peaks
    sD = ev.sD
    if sD >= level and np.isfinite(w_top):
        peaks.append((np.inf, sD))
    rho = float(np.max(np.abs(ev.lam))) if ev.lam.size else 1.0
    cand_lo, cand_hi = [], []
    for a, b in _intervals_above(ev, level):
        lo, hi = _grid_maxima(ev, a, b, level, rho, per_decade, per_interval)
        cand_lo += lo
        cand_hi += hi
    if cand_lo:
        best_w, best_s = _contract(ev, np.array(cand_lo), np.array(cand_hi), max_rounds)
        for k in np.argsort(-best_s):
            wk, sk = float(best_w[k]), float(best_s[k])
            if sk < level:
                continue
            if any(np.isfinite(wp) and abs(wk - wp) <= 1e-4 * max(wp, 1e-9) or (wp == 0.0 and wk <= 1e-9)
                   for wp, _ in peaks):
                continue
            peaks.append((wk, sk))
    return peaks


def _intervals_above(ev: _FreqEval, level: float) -> list[tuple[float, float]]:
    """The frequency intervals ``(a, b)`` where σ̄ lies above ``level`` (``b = inf`` for the last one when
    σ̄(D) > level), bounded by the crossings at that level."""
    sD = ev.sD
    w = _crossings(ev.A, ev.B, ev.C, ev.D, level, not np.any(ev.D), sD)
    w = w[w > 0]
    bounds = np.concatenate([[0.0], w, [np.inf]])
    lo_b, hi_b = bounds[:-1], bounds[1:]
    mid = np.where(np.isfinite(hi_b), 0.5 * (lo_b + hi_b), 0.0)
    s_mid = ev.sigma(mid[np.isfinite(hi_b)]) if np.isfinite(hi_b).any() else np.zeros(0)
    above = np.zeros(lo_b.size, bool)
    above[np.isfinite(hi_b)] = s_mid > level
    above[-1] = sD > level  # beyond the last crossing sigma stays on the side of sigma(D)
    return list(zip(lo_b[above], hi_b[above]))


def _grid_maxima(ev: _FreqEval, a: float, b: float, level: float, rho: float, per_decade: int,
                 per_interval: int) -> tuple[list[float], list[float]]:
    """Brackets ``(lo, hi)`` of the best ``per_interval`` local maxima of σ̄ on a log grid over [a, b]
    (an unbounded b is taken well beyond the fastest pole, ``rho``)."""
    b_eff = b if np.isfinite(b) else max(10.0 * a, 100.0 * rho, 1.0)
    a_eff = a if a > 0 else 1e-6 * b_eff
    n_grid = int(np.clip(per_decade * np.log10(b_eff / a_eff), 8, 240))
    grid = np.concatenate([[a] if a == 0 else [], np.geomspace(a_eff, b_eff, n_grid)])
    sg = ev.sigma(grid)
    left = np.r_[-np.inf, sg[:-1]]
    right = np.r_[sg[1:], -np.inf]
    loc = np.where((sg >= left) & (sg >= right) & (sg >= level * (1 - 1e-9)))[0]
    loc = loc[np.argsort(-sg[loc])][:per_interval]
    return [grid[max(j - 1, 0)] for j in loc], [grid[min(j + 1, grid.size - 1)] for j in loc]


def _contract(ev: _FreqEval, lo: NDArray, hi: NDArray, max_rounds: int) -> tuple[NDArray, NDArray]:
    """Each bracket contracted around its best point of a 17-point grid (8× per round) down to 1 % of ω, then a
    parabola through the best point and its neighbours; returns the maxima's (ω, σ̄)."""
    t = np.linspace(0.0, 1.0, 17)
    r = np.arange(lo.size)
    best_w = 0.5 * (lo + hi)
    best_s = np.full(lo.size, -np.inf)
    for _ in range(max_rounds):
        grid = lo[:, None] + (hi - lo)[:, None] * t[None, :]
        sg = ev.sigma(grid.ravel()).reshape(grid.shape)
        j = np.argmax(sg, axis=1)
        best_w, best_s = grid[r, j], sg[r, j]
        jl, jh = np.maximum(j - 1, 0), np.minimum(j + 1, 16)
        lo, hi = grid[r, jl], grid[r, jh]
        if np.all(hi - lo <= 1e-2 * np.maximum(hi, 1e-12)):
            interior = (j > 0) & (j < 16)
            if np.any(interior):
                best_w, best_s = _parabola_step(ev, interior, (grid[r, jl], best_w, grid[r, jh]),
                                                (sg[r, jl], best_s, sg[r, jh]))
            break
    return best_w, best_s


def _parabola_step(ev: _FreqEval, interior: NDArray, x: tuple, y: tuple) -> tuple[NDArray, NDArray]:
    """The vertex of the parabola through three points per bracket, kept where σ̄ is higher there."""
    x0, x1, x2 = x
    y0, y1, y2 = y
    den = (x1 - x0) * (y1 - y2) - (x1 - x2) * (y1 - y0)
    num = (x1 - x0) ** 2 * (y1 - y2) - (x1 - x2) ** 2 * (y1 - y0)
    ok = interior & (np.abs(den) > 0)
    xv = np.where(ok, x1 - 0.5 * num / np.where(ok, den, 1.0), x1)
    xv = np.clip(xv, x0, x2)
    sv = ev.sigma(xv)
    better = sv > y1
    return np.where(better, xv, x1), np.where(better, sv, y1)
