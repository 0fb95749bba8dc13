"""The non-smooth local method of :func:`structured.hinfstruct`: tangent-QP / BFGS descent on a finite max.

Two descents share one step (see :mod:`structured` for the method):

* :func:`minimax_hinf` — on log γ, γ = max of the channel H∞ norms (``method="nonsmooth"``);
* :func:`minimax_abscissa` — on the free spectral abscissa, to drive a start to stability (HIFOO's first phase);
  it stops as soon as the point is feasible (stable, decay rate met).

Each iteration solves the tangent minimax QP with :math:`B + \\mu I` (:class:`_TangentQP`): :math:`B` is the
damped-BFGS Hessian of the Lagrangian and the proximity term :math:`\\mu = \\kappa\\,\\mathrm{tr}(B)/p` is raised
(κ × 4) when the line search had to cut the step below 1/4 (the tangent model was too optimistic) and lowered after
full steps; then an Armijo backtracking (:func:`_line_search`) on the true objective.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, NamedTuple

import numpy as np
from numpy.typing import NDArray

from .problem import _Point, _Problem

__all__ = ["minimax_hinf", "minimax_abscissa"]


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


class _TangentQP:
    """The quasi-Newton model of one descent: B (damped BFGS), whether it is fresh, and the proximity weight κ."""

    def __init__(self, G: NDArray, theta: NDArray) -> None:
        self.p = theta.size
        self.reset(G, theta)

    def reset(self, G: NDArray, theta: NDArray) -> None:
        """Steepest-descent scaling: a first step of about 10 % of |theta| (at least 0.1)."""
        gn = float(np.linalg.norm(G, axis=1).max()) if G.size else 0.0
        b = gn / (0.1 * max(1.0, float(np.linalg.norm(theta)))) if gn > 0 else 1.0
        self.B, self.fresh, self.kappa = b * np.eye(self.p), True, 0.0

    def can_retry(self) -> bool:
        """A failed step is retried from a reset model unless the model already is fresh, without proximity."""
        return not self.fresh or self.kappa > 0

    def solve(self, G: NDArray) -> NDArray:
        """:math:`(B + \\mu I)^{-1} G^T`, shape (p, m) (raises LinAlgError when B + μI is not positive definite)."""
        p = self.p
        mu = max(self.kappa, 1e-12) * float(np.trace(self.B)) / p
        Lc = np.linalg.cholesky(self.B + mu * np.eye(p))
        return np.linalg.solve(Lc.T, np.linalg.solve(Lc, G.T))

    @staticmethod
    def direction(HG: NDArray, G: NDArray, vals: NDArray, f: float) -> tuple[NDArray, NDArray, float]:
        """Step d of the tangent QP, its multipliers λ and the predicted change of the max (< 0)."""
        Mq = G @ HG
        lam = _simplex_qp(0.5 * (Mq + Mq.T), vals - f)
        d = -HG @ lam
        return d, lam, float(np.max(vals + G @ d)) - f

    def after_step(self, t: float) -> None:
        """Proximity control: lowered after a full step, raised when the line search cut below 1/4."""
        if t >= 1.0:
            self.kappa = 0.25 * self.kappa if self.kappa > 1e-6 else 0.0
        elif t <= 0.25:
            self.kappa = max(4.0 * self.kappa, 1e-3)

    def update(self, s: NDArray, y: NDArray, G_new: NDArray, theta_new: NDArray) -> None:
        self.B, self.fresh = _damped_bfgs(self.B, s, y, self.fresh)
        if np.linalg.cond(self.B) > 1e12:
            self.reset(G_new, theta_new)


class _Line(NamedTuple):
    """The objective a descent minimises: ``fval`` of a point, ``eval_at(θ, bound)``, and the acceptance test."""

    fval: Callable[[_Point], float]
    eval_at: Callable[[NDArray, float], _Point]
    ok: Callable[[_Point, float, float], bool]
    armijo: float


def _line_search(line: _Line, theta: NDArray, d: NDArray, f: float, model: float,
                 fresh: bool) -> tuple[float, _Point] | None:
    """Armijo backtracking along d (safeguarded quadratic interpolation), extrapolating right after a reset."""
    t = 1.0
    for ls in range(40):
        target = f + line.armijo * t * model
        q = line.eval_at(theta + t * d, target)
        ft = line.fval(q)
        if line.ok(q, ft, target):
            accepted = (t, q)
            if fresh and ls == 0:
                for _ex in range(10):
                    t2 = 2.0 * accepted[0]
                    q2 = line.eval_at(theta + t2 * d, line.fval(accepted[1]))
                    f2 = line.fval(q2)
                    if np.isfinite(f2) and f2 < line.fval(accepted[1]) and q2.cl is not None:
                        accepted = (t2, q2)
                    else:
                        break
            return accepted
        if np.isfinite(ft):  # safeguarded quadratic interpolation along the line
            t *= max(0.1, min(0.5, 0.5 * (-model * t) / max(ft - f - model * t, 1e-300)))
        else:
            t *= 0.25
    return None


_RETRY = "retry"


class _Step(NamedTuple):
    status: str  # "" accepted, _RETRY (reset the model and try again), else why the descent stops
    t: float = 0.0
    q: _Point | None = None
    lam: NDArray | None = None


def _step(qp: _TangentQP, line: _Line, theta: NDArray, f: float, vals: NDArray, G: NDArray, tiny: float) -> _Step:
    """One tangent-QP step and its line search; ``tiny``: the least predicted decrease worth a step."""
    try:
        HG = qp.solve(G)
    except np.linalg.LinAlgError:
        return _Step(_RETRY)
    d, lam, model = qp.direction(HG, G, vals, f)
    if not np.all(np.isfinite(d)) or -model <= tiny:
        return _Step(_RETRY if qp.can_retry() else "stationary")
    accepted = _line_search(line, theta, d, f, model, qp.fresh)
    if accepted is None:
        return _Step(_RETRY if qp.can_retry() else "line_search")
    return _Step("", accepted[0], accepted[1], lam)


# ------------------------------------------------------------------------------------------------ H∞ descent
def _log_gamma(q: _Point) -> float:
    return float(np.log(max(q.f, 1e-300))) if np.isfinite(q.f) else np.inf


def _hinf_pieces(prob: _Problem, q: _Point) -> tuple[list, NDArray, NDArray, NDArray]:
    """Pieces of the tangent model of log γ at q: (peaks, values, gradients, owning peak of each row)."""
    pcs = prob.peaks(q)
    v, G, own = prob.gradients(q, pcs)
    v = np.maximum(v, 1e-300)
    return pcs, np.log(v), G / v[:, None], own


def _envelope_change(prob: _Problem, q: _Point, lam: NDArray, old: tuple, new: tuple) -> NDArray:
    """Change of the Lagrangian's gradient for the BFGS update: each active old piece followed to the nearest
    local peak of the same channel at q (envelope gradient, the curvature of the peak function); pieces that
    vanished are re-evaluated at their old frequency; a cluster by its subgradient nearest to the old one."""
    pcs, G, own = old
    pcs_new, G_new, own_new = new
    act = np.where(lam > 1e-12)[0]
    y = np.zeros(prob.structure.n_params)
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
    return y


def minimax_hinf(prob: _Problem, pt: _Point, deadline: float, max_iter: int, stats: _RunStats) -> _Point:
    """Tangent-QP / BFGS descent on log γ from the stabilising point ``pt`` (see the module docstring).

    Works on log γ: the pieces keep their kinks, but the curvature no longer scales with γ, which spans decades
    between a barely stabilising start and the optimum. Stops when the relative decrease stays below ``rtol`` for
    ``stall_iter`` iterations (``converged``), at ``max_iter``, at the deadline, or when no step helps.
    """
    opts = prob.opts
    line = _Line(_log_gamma, lambda th, bound: prob.evaluate(th, float(np.exp(min(bound, 700.0)))),
                 lambda q, ft, target: bool(np.isfinite(ft) and ft <= target), opts.armijo)
    theta, f = pt.theta, _log_gamma(pt)
    pcs, vals, G, own = _hinf_pieces(prob, pt)
    prob.remember_peaks(pt, pcs)
    qp = _TangentQP(G, theta)
    stall = 0
    for _it in range(max_iter):
        if time.perf_counter() > deadline:
            stats.status = "max_time"
            break
        st = _step(qp, line, theta, f, vals, G, 0.1 * opts.rtol)
        if st.status == _RETRY:
            qp.reset(G, theta)
            continue
        if st.status:
            stats.status = st.status
            break
        qp.after_step(st.t)
        q = st.q if st.q.norms is not None else prob.evaluate(st.q.theta)  # (an accepted point has norms; safety)
        pcs_new, vals_new, G_new, own_new = _hinf_pieces(prob, q)
        y = _envelope_change(prob, q, st.lam, (pcs, G, own), (pcs_new, G_new, own_new))
        qp.update(q.theta - theta, y, G_new, q.theta)
        f_new = _log_gamma(q)
        rel = -np.expm1(f_new - f)
        pt, theta, f = q, q.theta, f_new
        stats.iterations += 1
        stats.history.append(float(np.exp(f)))
        pcs, vals, G, own = pcs_new, vals_new, G_new, own_new
        prob.remember_peaks(pt, pcs)
        stall = stall + 1 if rel < opts.rtol else 0
        if stall >= opts.stall_iter:
            stats.status = "converged"
            break
    else:
        stats.status = "max_iter"
    return pt


# ------------------------------------------------------------------------------------------- stabilisation
def _abscissa_pieces(prob: _Problem, q: _Point) -> tuple[NDArray, NDArray, NDArray]:
    """(selected eigenvalues, their real parts, θ-gradients): those within 10 % of the free spectral abscissa."""
    v, G, lam_sel = prob.abscissa_pieces(q, 0.1 * max(abs(q.alpha), 1e-3))
    return lam_sel, v, G


def minimax_abscissa(prob: _Problem, pt: _Point, deadline: float, max_iter: int, stats: _RunStats) -> _Point:
    """Tangent-QP / BFGS descent on the free spectral abscissa; stops as soon as ``pt`` is feasible (``stabilised``).

    The BFGS update follows each active eigenvalue to the nearest free eigenvalue at the new point.
    """
    opts = prob.opts
    line = _Line(lambda q: q.alpha, lambda th, bound: prob.spectrum(th),
                 lambda q, ft, target: q.cl is not None and ft <= target, opts.armijo)
    theta, f = pt.theta, pt.alpha
    sel, vals, G = _abscissa_pieces(prob, pt)
    qp = _TangentQP(G, theta)
    for _it in range(max_iter):
        if prob.feasible(pt):
            stats.status = "stabilised"
            return pt
        if time.perf_counter() > deadline:
            stats.status = "max_time"
            break
        st = _step(qp, line, theta, f, vals, G, 0.1 * opts.rtol * max(abs(f), 1e-6))
        if st.status == _RETRY:
            qp.reset(G, theta)
            continue
        if st.status:
            stats.status = st.status
            break
        qp.after_step(st.t)
        q = st.q
        sel_new, vals_new, G_new = _abscissa_pieces(prob, q)
        act = np.where(st.lam > 1e-12)[0]
        _, Gs, _ = prob.abscissa_pieces(q, 0.0, targets=sel[act])
        qp.update(q.theta - theta, (Gs - G[act]).T @ st.lam[act], G_new, q.theta)
        pt, theta, f = q, q.theta, q.alpha
        stats.iterations += 1
        stats.history.append(f)
        sel, vals, G = sel_new, vals_new, G_new
    else:
        stats.status = "max_iter"
    if prob.feasible(pt):
        stats.status = "stabilised"
    return pt
