"""Worst-case H∞ gain of a channel over the uncertainty box (paper Sect. 4.3, thrust loop d → z₁: 0.0189 vs 0.0180).

Upper bound — the main loop theorem (Packard & Doyle 1993, Thm. 4.3): at a frequency ω,
``sup_{δ ∈ [−1,1]ⁿ} σ̄(F_u(N(jω), Δ)) ≤ γ`` if ``μ_{diag(𝚫, Δ_P)}(diag(I, I/γ) N(jω)) ≤ 1`` with Δ_P a complex full
block of the channel's size. μ's D–G upper bound (:func:`~fahex_sitl.robust.mu.mu_upper`) is decreasing in γ, so the
smallest certified γ is found by bisection, frequency by frequency; the worst-case gain bound is its maximum over the
grid (together with the gain at ω = 0 and ω = ∞).

Lower bound — the largest H∞ norm found over explicit parameter combinations: nominal, every vertex of the box and
a bounded local search from the best vertex (L-BFGS-B on −‖F_u(N, Δ(δ))‖∞).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from ..design.hinfnorm import hinf_norm
from ..design.lti import response
from .lft import UncertainSystem
from .mu import Block, mu_upper

__all__ = ["WorstCaseGain", "worst_case_gain"]


@dataclass(frozen=True)
class WorstCaseGain:
    nominal: float
    nominal_w: float
    upper: float
    upper_w: float
    lower: float
    lower_delta: np.ndarray
    w: np.ndarray
    upper_curve: np.ndarray
    nominal_curve: np.ndarray

    @property
    def gap(self) -> float:
        return float((self.upper - self.lower) / self.upper) if self.upper > 0 else 0.0


def _gamma_at(M: np.ndarray, blocks: list[Block], nd: int, g_lo: float, g_hi: float, iters: int = 16) -> float:
    """Smallest γ in [g_lo, g_hi] with μ upper bound of diag(I, I/γ) M ≤ 1 (bisection)."""
    x = None

    def ok(g):
        nonlocal x
        Mg = M.copy()
        Mg[nd:] /= g
        r = mu_upper(Mg, blocks, x0=x, maxiter=80)
        if 1.0 < r.value < 1.2 and x is not None:  # a warm start can trap BFGS on a kink: once more from D = I, G = 0
            r2 = mu_upper(Mg, blocks, x0=None, maxiter=200)
            r = r2 if r2.value < r.value else r
        x = r.x
        return r.value <= 1.0
    if not ok(g_hi):
        return np.inf
    for _ in range(iters):
        mid = np.sqrt(g_lo * g_hi)
        if ok(mid):
            g_hi = mid
        else:
            g_lo = mid
    return g_hi


def worst_case_gain(unc: UncertainSystem, w: np.ndarray | None = None, vertices: bool = True,
                    local: bool = True) -> WorstCaseGain:
    """Bounds on ``max_δ ‖F_u(N, Δ(δ))‖∞`` over the unit box, for the exogenous channel of ``unc``."""
    nd = unc.n_delta
    nom = unc.close(np.zeros(len(unc.params)))
    g_nom, w_nom = hinf_norm(nom)
    w = np.r_[0.0, np.logspace(-2, 2.5, 25)] if w is None else np.asarray(w, float)  # the gains peak at 1-10 rad/s
    N = unc.N
    Ms = response(N.A, N.B, N.C, N.D, 1j * w)
    nz, nw = N.ny - nd, N.nu - nd
    if nz != nw:
        raise ValueError("worst_case_gain needs a square exogenous channel (pad it)")
    blocks = unc.blocks + [Block("full", nz, "perf")]
    nom_curve = np.linalg.norm(response(nom.A, nom.B, nom.C, nom.D, 1j * w), 2, axis=(1, 2))
    up = np.array([_gamma_at(M, blocks, nd, max(nc, 1e-12), 20.0 * max(g_nom, 1e-9)) for M, nc in zip(Ms, nom_curve)])
    # lower bound: explicit δ
    best, best_d = g_nom, np.zeros(len(unc.params))
    if vertices:
        for v in itertools.product((-1.0, 1.0), repeat=len(unc.params)):
            g = hinf_norm(unc.close(np.asarray(v)))[0]
            if g > best:
                best, best_d = g, np.asarray(v)
    if local:
        res = minimize(lambda d: -hinf_norm(unc.close(d), tol=1e-7)[0], best_d, method="L-BFGS-B",
                       bounds=[(-1.0, 1.0)] * len(unc.params), options={"maxiter": 30})
        if -res.fun > best:
            best, best_d = float(-res.fun), res.x
    k = int(np.argmax(up))
    upper = max(float(up[k]), best)
    return WorstCaseGain(float(g_nom), float(w_nom), upper, float(w[k]), float(best), best_d, w, up, nom_curve)
