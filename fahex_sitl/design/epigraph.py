"""Local solver of the structured H∞ problem with hard pole constraints and several plants: sequential quadratic
programming on the epigraph, over frequency grids refined at the exact peaks.

The problem (paper Eq. (12), multi-model, with MATLAB's ``TuningGoal.Poles`` as hard constraints)::

    min_θ  max_{m ∈ objective models} max_i ‖T_{m,i}(θ)‖∞
    s.t.   every free closed-loop pole λ of every constrained model m lies in its region 𝒟_m:
           Re λ ≤ −α_m,   ζ(λ) ≥ ζ_m,   |λ| ≤ ω_m.

Epigraph form. With ``s = log t`` and, per channel, a finite set Ω of frequencies::

    min_{θ, s} s   s.t.   log σ̄(T_{m,i}(jω; θ)) ≤ s   (ω ∈ Ω_{m,i}),
                          Re λ + α ≤ 0,   Re λ · sin β + |Im λ| · cos β ≤ 0   (β = arccos ζ_min),
                          |λ|² ≤ ω_max²   (for every free pole).

Each constraint is smooth where σ̄ is simple (always so for the vector channels of a single-axis loop; clusters
are handled by the non-smooth method of :mod:`nonsmooth`), with gradients from the same factors as the
non-smooth method: ``dT = L dK̃ R`` and ``dλ = w^H dA_cl v`` (eigenvectors normalised ``w^H v = 1``). SciPy's SLSQP
(Kraft's sequential least squares) solves the grid problem; then the exact H∞ norms are computed by the
Hamiltonian level-set method (:mod:`hinfnorm`) and every local peak within ``peak_band`` of the largest norm is
added to its channel's grid. This repeats until the exact γ is within ``grid_rtol`` of the grid value ``t``:
the grid only ever under-estimates the norm, so the exact γ at the returned θ is the figure reported, and the
grid value is a lower bound on what that θ achieves in the continuum (discretised semi-infinite programming,
the "outer approximation" of Polak's methods).

The initial grid is log-spaced over the decades that hold every pole of the plant, weights and controller, plus
0 and the plant's own pole frequencies.

Fixed modes (poles of (A, B₂, C₂) no controller moves, such as the slow poles of W_e) are matched to the closed-loop
eigenvalues nearest to them and left out of the pole constraints (they are stable and cannot be moved).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
from numpy.typing import NDArray

from .hinfnorm import _local_peaks
from .problem import free_mask

__all__ = ["PoleRegion", "epigraph_descent", "EpigraphResult"]


@dataclass(frozen=True)
class PoleRegion:
    """The region 𝒟 of MATLAB's ``TuningGoal.Poles(MinDecay, MinDamping, MaxFrequency)``.

    ``min_decay`` (1/s): Re λ ≤ −min_decay; ``min_damping``: ζ = −Re λ / |λ| ≥ min_damping; ``max_frequency``
    (rad/s): |λ| ≤ max_frequency.
    """

    min_decay: float = 0.0
    min_damping: float = 0.0
    max_frequency: float = float("inf")

    def margin(self, poles: NDArray) -> float:
        """Largest constraint value over ``poles`` (≤ 0 inside 𝒟), in rad/s."""
        p = np.asarray(poles, complex).ravel()
        if p.size == 0:
            return -np.inf
        vals = [p.real + self.min_decay]
        if self.min_damping > 0:
            b = np.arccos(self.min_damping)
            vals.append(p.real * np.sin(b) + np.abs(p.imag) * np.cos(b))
        if np.isfinite(self.max_frequency):
            vals.append(np.abs(p) - self.max_frequency)
        return float(np.max(np.concatenate(vals)))

    def contains(self, poles: NDArray, tol: float = 1e-9) -> bool:
        return self.margin(poles) <= tol


@dataclass
class EpigraphResult:
    theta: NDArray
    gamma: float          # exact max channel norm at theta (objective models), inf if infeasible
    grid_gamma: float     # the grid value t (a lower bound of gamma)
    pole_margin: float    # largest pole-constraint value over the constrained models (<= 0: inside)
    iterations: int       # SLSQP iterations, summed over the grid refinements
    status: str


def _pole_rows(lam: NDArray, dlam: NDArray, alpha: NDArray, beta: NDArray, wmax: NDArray) -> tuple[NDArray, NDArray]:
    """Pole-constraint values (≤ 0 inside) and θ-gradients for free poles ``lam`` with ``dlam = dλ/dθ``:
    Re λ + α; Re λ sin β + |Im λ| cos β where β = acos ζ_min is finite; |λ|²/ω_max − ω_max where ω_max is finite."""
    gre, gim = dlam.real, dlam.imag
    pv, pg = [lam.real + alpha], [gre]
    keep = np.isfinite(beta)
    if keep.any():
        b = beta[keep]
        pv.append(lam.real[keep] * np.sin(b) + np.abs(lam.imag[keep]) * np.cos(b))
        pg.append(np.sin(b)[:, None] * gre[keep] + (np.cos(b) * np.sign(lam.imag[keep]))[:, None] * gim[keep])
    keep = np.isfinite(wmax)
    if keep.any():
        w = wmax[keep]
        pv.append((lam.real[keep] ** 2 + lam.imag[keep] ** 2) / w - w)
        pg.append(2.0 * (lam.real[keep, None] * gre[keep] + lam.imag[keep, None] * gim[keep]) / w[:, None])
    return np.concatenate(pv), np.vstack(pg)


class _Model:
    """One plant in the epigraph problem: its grids, and the values and gradients of its constraints."""

    def __init__(self, prob, objective: bool, region: PoleRegion | None, stab_margin: float):
        self.prob = prob
        self.objective = objective
        self.region = region if region is not None else PoleRegion()
        self.alpha = max(self.region.min_decay, stab_margin)
        A = prob.aug[0]
        lam = np.linalg.eigvals(A) if A.size else np.zeros(0)
        mags = np.abs(lam[np.abs(lam) > 1e-9])
        lo = np.floor(np.log10(mags.min())) - 1 if mags.size else -3
        hi = np.ceil(np.log10(mags.max())) + 1 if mags.size else 3
        lo, hi = max(min(lo, -2.0), -5.0), min(max(hi, 2.0), 6.0)
        base = np.r_[0.0, np.logspace(lo, hi, int(8 * (hi - lo)) + 1), mags, np.abs(lam.imag[lam.imag > 0])]
        self.grids = [np.unique(base) for _ in prob.channels] if objective else []

    def terms(self, theta: NDArray):
        """``(log σ̄ on the grids, their gradients, pole-constraint values, their gradients, free poles)``."""
        p = self.prob
        cl = p.closed_loop(theta)
        if cl is None:
            return None
        Acl, Bcl, Ccl, Dcl, S1, S2, _ = cl
        _, _, B2a, _, C2a, _, D12a, D21a, _ = p.aug
        try:
            lam, V = np.linalg.eig(Acl)
            Vi = np.linalg.inv(V)
        except np.linalg.LinAlgError:
            return None
        if not np.all(np.isfinite(Vi)) or np.abs(Vi).max() * np.abs(V).max() > 1e10:  # cheap cond(V) bound
            return None
        Jf = p.structure.jacobian(theta).reshape(p.structure.n_params, -1)
        vals, grads = [], []
        for k, (i, o) in enumerate(p.channels if self.objective else []):
            w = self.grids[k]
            if w.size == 0:
                continue
            r = 1.0 / (1j * w[:, None] - lam[None, :])
            VB = Vi @ np.hstack([Bcl[:, i], B2a])
            CV = np.vstack([Ccl[o], C2a]) @ V
            X = np.einsum("an,mn,nb->mab", CV, r, VB)
            no, ni = o.size, i.size
            T = X[:, :no, :ni] + Dcl[np.ix_(o, i)]
            L = X[:, :no, ni:] + D12a[o]
            R = X[:, no:, :ni] + D21a[:, i]
            if S1 is not None:
                L = L @ S1
                R = S2 @ R
            if min(no, ni) == 1:  # vector channel: σ̄² = ‖T‖², smooth
                s2 = np.sum(T.real ** 2 + T.imag ** 2, axis=(1, 2))
                G = 2.0 * np.real(np.einsum("mai,maj,mbj->mib", L, T.conj(), R))
            else:  # top singular pair: dσ̄ = Re(u^H dT v)
                U, sv, Vh = np.linalg.svd(T)
                u, v = U[:, :, 0], Vh[:, 0, :].conj()
                s2 = sv[:, 0] ** 2
                G = 2.0 * sv[:, 0, None, None] * np.real(np.einsum("ma,mai,mbj,mj->mib", u.conj(), L, R, v))
            s2 = np.maximum(s2, 1e-300)
            vals.append(0.5 * np.log(s2))
            grads.append((G.reshape(w.size, -1) @ Jf.T) / (2.0 * s2)[:, None])
        free = free_mask(lam, p.fixed)
        lf = lam[free]
        CV = C2a @ V[:, free]          # (nk+ny, nf)
        WB = Vi[free] @ B2a            # (nf, nk+nu)
        if S1 is not None:
            CV = S2 @ CV
            WB = WB @ S1
        # dλ_j / dK̃ = (WB[j]^T CV[:, j]^T), flattened like K̃, then through the structure's Jacobian
        dl = np.einsum("jb,aj->jba", WB, CV).reshape(lf.size, -1) @ Jf.T
        pv, pg = _pole_rows(lf, dl, np.full(lf.size, self.alpha),
                            np.full(lf.size, np.arccos(self.region.min_damping) if self.region.min_damping > 0
                                    else np.nan), np.full(lf.size, self.region.max_frequency))
        npar = theta.size
        return (np.concatenate(vals) if vals else np.zeros(0),
                np.vstack(grads) if grads else np.zeros((0, npar)), pv, pg, lf)

    def refine(self, pt, band: float, keep: float = 0.5) -> int:
        """Add the exact peaks (and local maxima within ``band`` of the top) of each channel to its grid, and drop
        the grid points below ``keep`` times the criterion (they bind nowhere near; the exact check after every
        round catches a channel that rises again)."""
        added = 0
        for k, ev in enumerate(pt.evals if self.objective and pt.evals else []):
            ws = [w for w, _ in _local_peaks(ev, (1.0 - band) * pt.f, pt.wpk[k], pt.norms[k])] + [pt.wpk[k]]
            ws = np.array([w for w in ws if np.isfinite(w)])
            ws = np.unique(np.r_[ws, np.outer(ws[ws > 0], (0.9, 0.97, 1.03, 1.1)).ravel()])  # the peaks' shoulders
            g = self.grids[k]
            g = g[ev.sigma(g) >= keep * pt.f] if g.size else g
            new = ws[~np.isin(np.round(ws, 12), np.round(g, 12))]
            added += new.size
            self.grids[k] = np.unique(np.r_[g, new])
        return added


class _PoleStack:
    """Constraint-only plants of equal size, evaluated together (one batched eigen-decomposition per θ)."""

    def __init__(self, probs: list, regions: list[PoleRegion | None], stab_margin: float):
        self.probs = probs
        self.structure = probs[0].structure
        self.A = np.stack([p.aug[0] for p in probs])
        self.B2 = np.stack([p.aug[2] for p in probs])
        self.C2 = np.stack([p.aug[4] for p in probs])
        self.regions = [r if r is not None else PoleRegion() for r in regions]
        self.alpha = np.array([max(r.min_decay, stab_margin) for r in self.regions])
        self.beta = np.array([np.arccos(r.min_damping) if r.min_damping > 0 else np.nan for r in self.regions])
        self.wmax = np.array([r.max_frequency for r in self.regions])
        self.fixed = [p.fixed for p in probs]

    @staticmethod
    def usable(probs: list) -> bool:
        return (len(probs) > 1 and len({p.aug[0].shape for p in probs}) == 1 and len({p.fixed.size for p in probs}) == 1
                and all(p.D22zero for p in probs))

    def terms(self, theta: NDArray):
        Kt = self.structure.ktilde(theta)
        Acl = self.A + self.B2 @ Kt @ self.C2
        try:
            lam, V = np.linalg.eig(Acl)
            Vi = np.linalg.inv(V)
        except np.linalg.LinAlgError:
            return None
        if not np.all(np.isfinite(Vi)) or np.abs(Vi).max() * np.abs(V).max() > 1e10:
            return None
        m, n = lam.shape
        free = np.stack([free_mask(lam[k], self.fixed[k]) for k in range(m)])
        Jf = self.structure.jacobian(theta).reshape(self.structure.n_params, -1)
        CV = self.C2 @ V           # (m, nk+ny, n)
        WB = Vi @ self.B2          # (m, n, nk+nu)
        dl = np.einsum("mjb,maj->mjba", WB, CV).reshape(m, n, -1) @ Jf.T  # (m, n, npar)
        lf, dlf = lam[free], dl[free]  # model by model, free poles only
        owner = np.nonzero(free)[0]
        pv, pg = _pole_rows(lf, dlf, self.alpha[owner], self.beta[owner], self.wmax[owner])
        return np.zeros(0), np.zeros((0, theta.size)), pv, pg, (lam, free)

    def margin(self, lam_free) -> float:
        lam, free = lam_free
        if np.max(lam.real) >= 0:
            return np.inf
        return max(max(r.margin(lam[k][free[k]]), float(np.max(lam[k][free[k]].real)) + a)
                   for k, (r, a) in enumerate(zip(self.regions, self.alpha)))


def _phase_one(terms, theta: NDArray, max_iter: int, depth: float = 1e-2) -> NDArray:
    """Drive θ into every model's pole region (SQP on ``min s, pole constraints ≤ s, s ≥ −depth``): the H∞ phase
    then starts feasible. Returns θ unchanged if it already is, or the best point reached."""
    from scipy.optimize import minimize  # lazy: design toolkit only

    tt = terms(theta)
    if tt is None or tt[2].size == 0 or float(np.max(tt[2])) <= 0.0:
        return theta
    npar = theta.size
    n_con = tt[2].size

    def con(z):
        t = terms(z[:-1])
        return np.full(n_con, -1e3) if t is None else z[-1] - t[2]

    def con_jac(z):
        t = terms(z[:-1])
        if t is None:
            return np.zeros((n_con, npar + 1))
        return np.hstack([-t[3], np.ones((n_con, 1))])

    x0 = np.r_[theta, float(np.max(tt[2])) + 1e-3]
    res = minimize(lambda z: z[-1], x0, jac=lambda z: np.r_[np.zeros(npar), 1.0], method="SLSQP",
                   bounds=[(None, None)] * npar + [(-depth, None)],
                   constraints=[{"type": "ineq", "fun": con, "jac": con_jac}], options={"maxiter": max_iter, "ftol": 1e-9})
    z = res.x
    t = terms(z[:-1]) if np.all(np.isfinite(z)) else None
    return z[:-1] if t is not None and float(np.max(t[2])) < float(np.max(tt[2])) else theta


def _top(z: NDArray) -> float:
    """SLSQP's objective on z = [θ, s]: s (the log of the epigraph's level t)."""
    return z[-1]


def _top_jac(z: NDArray) -> NDArray:
    g = np.zeros(z.size)
    g[-1] = 1.0
    return g


class _Epigraph:
    """The grid problem of one descent: its plants, their terms at the last θ asked for (one-point cache), the
    exact check, and SLSQP's constraint callbacks on ``z = [θ, s]``."""

    bad = 1e3  # a constraint value that tells SLSQP "far outside" where the loop is ill-posed

    def __init__(self, models: Sequence[tuple[object, bool, PoleRegion | None]], stab_margin: float) -> None:
        ms: list = [_Model(p, obj, reg, stab_margin) for p, obj, reg in models if obj]
        groups: dict = {}
        for p, obj, reg in models:
            if not obj:
                groups.setdefault((p.aug[0].shape, p.fixed.size, p.D22zero), []).append((p, reg))
        stacks = []
        for grp in groups.values():
            probs = [p for p, _ in grp]
            if _PoleStack.usable(probs):
                stacks.append(_PoleStack(probs, [r for _, r in grp], stab_margin))
            else:
                ms += [_Model(p, False, r, stab_margin) for p, r in grp]
        self.parts = ms + stacks
        self.cache: dict = {}
        self.n_con = 0

    def terms(self, th: NDArray):
        """Grid values, their gradients, pole-constraint values, their gradients, and each part's poles at θ."""
        key = th.tobytes()
        if key not in self.cache:
            self.cache.clear()
            parts = [m.terms(th) for m in self.parts]
            if any(t is None for t in parts):
                self.cache[key] = None
            else:
                self.cache[key] = (np.concatenate([t[0] for t in parts]), np.vstack([t[1] for t in parts]),
                                   np.concatenate([t[2] for t in parts]), np.vstack([t[3] for t in parts]),
                                   [t[4] for t in parts])
        return self.cache[key]

    def exact(self, th: NDArray):
        """Exact γ over the objective models and the pole margin over all (inf when unstable / ill-posed)."""
        tt = self.terms(th)
        if tt is None:
            return np.inf, np.inf, None
        g, pm, pts = -np.inf, -np.inf, []
        for m, lam in zip(self.parts, tt[4]):
            if isinstance(m, _PoleStack):
                pm = max(pm, m.margin(lam))
                continue
            lam_all = np.linalg.eigvals(m.prob.closed_loop(th)[0])
            if np.max(lam_all.real) >= 0:
                return np.inf, np.inf, None
            pm = max(pm, m.region.margin(lam), float(np.max(lam.real)) + m.alpha if lam.size else -np.inf)
            if m.objective:
                m.prob.wguess = [None] * len(m.prob.channels)
                pt = m.prob.evaluate(th)
                if not np.isfinite(pt.f):
                    return np.inf, np.inf, None
                g = max(g, pt.f)
                pts.append((m, pt))
        return g, pm, pts

    def con(self, z: NDArray) -> NDArray:
        tt = self.terms(z[:-1])
        if tt is None:
            return np.full(self.n_con, -self.bad)
        return np.r_[z[-1] - tt[0], -tt[2]]

    def con_jac(self, z: NDArray) -> NDArray:
        tt = self.terms(z[:-1])
        if tt is None:
            return np.zeros((self.n_con, z.size))
        return np.vstack([np.hstack([-tt[1], np.ones((tt[1].shape[0], 1))]),
                          np.hstack([-tt[3], np.zeros((tt[3].shape[0], 1))])])

    def solve(self, x: NDArray, max_iter: int, rtol: float):
        """One grid round of SLSQP from ``x``."""
        from scipy.optimize import minimize  # lazy: design toolkit only

        tt = self.terms(x[:-1])
        self.n_con = tt[0].size + tt[2].size
        return minimize(_top, x, jac=_top_jac, method="SLSQP",
                        constraints=[{"type": "ineq", "fun": self.con, "jac": self.con_jac}],
                        options={"maxiter": max_iter, "ftol": rtol})


def epigraph_descent(models: Sequence[tuple[object, bool, PoleRegion | None]], theta0: NDArray, *,
                     max_iter: int = 200, rtol: float = 1e-7, grid_rtol: float = 1e-5, rounds: int = 20,
                     peak_band: float = 0.2, stab_margin: float = 1e-6, budget: int = 600) -> EpigraphResult:
    """SQP descent from ``theta0``.

    Parameters
    ----------
    models : sequence of (problem, objective, region)
        ``problem``: a :class:`problem._Problem` (plant, structure and channels); ``objective``: whether its
        channel norms enter the criterion; ``region``: its pole constraints (or None: stability only).
    theta0 : starting parameters (need not be feasible).
    max_iter : SLSQP iterations per grid round.
    rtol : SLSQP's tolerance on the objective (log γ), i.e. a relative tolerance on γ.
    grid_rtol : stop refining when the exact γ exceeds the grid value by less than this (relative).
    budget : SLSQP iterations allowed over all rounds (a start that needs more is stopped at its best point).
    """
    ep = _Epigraph(models, stab_margin)
    theta0 = _phase_one(ep.terms, np.asarray(theta0, float), max_iter)
    x = np.r_[np.asarray(theta0, float), 0.0]
    t0 = ep.terms(x[:-1])
    if t0 is None:
        return EpigraphResult(np.asarray(theta0, float), np.inf, np.inf, np.inf, 0, "ill_posed")
    x[-1] = float(np.max(t0[0])) + 1e-3 if t0[0].size else 0.0
    best = None  # (gamma, pole_margin, theta, t)
    iters = 0
    status = "max_rounds"
    for _round in range(rounds):
        if iters >= budget:
            status = "budget"
            break
        res = ep.solve(x, min(max_iter, budget - iters), rtol)
        iters += int(res.nit)
        z = res.x if np.all(np.isfinite(res.x)) else x
        g, pm, pts = ep.exact(z[:-1])
        feasible = np.isfinite(g) and pm <= 1e-7 * (1.0 + abs(g))  # SLSQP's constraint tolerance
        if feasible and (best is None or g < best[0]):
            best = (g, pm, z[:-1].copy(), float(np.exp(z[-1])))
        if not feasible:
            if best is None and np.isfinite(g) and pts is not None:  # go on from an infeasible but finite point
                x = np.r_[_phase_one(ep.terms, z[:-1], max_iter), z[-1]]
                for m, pt in pts:
                    m.refine(pt, peak_band, keep=0.0)
                ep.cache.clear()
                continue
            status = "infeasible" if best is None else "left_region"  # the best feasible point is kept
            break
        if g <= np.exp(z[-1]) * (1.0 + grid_rtol):
            status = "converged"
            break
        added = sum(m.refine(pt, peak_band, keep=0.5 if _round >= 1 else 0.0) for m, pt in pts)
        ep.cache.clear()
        x = np.r_[z[:-1], np.log(g)]  # restart from the exact value: the grid constraints then hold
        if added == 0:
            status = "grid_stalled"
            break
    if best is None:
        return EpigraphResult(np.asarray(theta0, float), np.inf, np.inf, np.inf, iters, status)
    return EpigraphResult(best[2], float(best[0]), best[3], float(best[1]), iters, status)
