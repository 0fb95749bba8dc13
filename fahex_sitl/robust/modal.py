"""Robust stability and modal performance margins by μ along a boundary (paper Sect. 4.3; its ref. [27], Fig. 2).

Robust stability: the poles of ``F_u(N, Δ)`` are continuous in δ, so a perturbation that moves one out of the open
left half-plane puts it on the imaginary axis first; with N nominally stable that happens iff
``det(I − N₁₁(jω) Δ) = 0`` for some ω, and the largest scaling α of the unit box for which no δ ∈ α·[−1, 1]ⁿ does so is
``1 / max_ω μ_𝚫(N₁₁(jω))`` (Doyle; Packard & Doyle 1993).

Modal performance (Ferreres & Biannic; Roos et al., the paper's [27]): replace the imaginary axis by the boundary of the
region 𝒟 = {Re s < −σ, ζ > ζ_min}. Its upper half is the segment ``s = −σ + j y``, ``0 ≤ y ≤ σ tan θ``, and the ray
``s = r e^{j(π − θ)}``, ``r ≥ σ / cos θ``, with ``θ = arccos ζ_min`` (real models: poles come in conjugate pairs). If
every nominal pole lies in 𝒟, every pole of the perturbed model stays in 𝒟 while α < 1 / max_{s ∈ ∂𝒟} μ(N₁₁(s)) —
the margin the paper reports as 1.04 (μ upper bound 0.96 for σ = 0.6, ζ_min = 0.55). The point at infinity is
covered by μ(N₁₁(∞)) = μ(D₁₁).

Each lower-bound point carries a Δ making ``I − N₁₁(s) Δ`` singular: with it ``F_u(N, Δ)`` has a pole exactly at s,
which :func:`check_boundary_pole` confirms.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..design.analysis import damping
from .lft import UncertainSystem
from .mu import MuSweep, mu_sweep_points, mu_upper

__all__ = ["sector_boundary", "BoundaryMargin", "boundary_margin", "stability_margin", "modal_margin",
           "check_boundary_pole", "in_sector"]


def sector_boundary(sigma: float, zeta_min: float, r_max: float, n_seg: int = 15, n_ray: int = 70):
    """The upper half of ∂𝒟, 𝒟 = {Re s < −σ, ζ > ζ_min}, as a curve ``s(t)`` and a grid of ``t``.

    ``t ∈ [0, 1]``: the vertical segment ``s = −σ + j t σ tan θ``; ``t > 1``: the damping ray
    ``s = r e^{j(π − θ)}`` with ``log r = log r₀ + (t − 1)``, ``r₀ = σ / cos θ``.
    """
    theta = np.arccos(zeta_min)
    r0 = sigma / np.cos(theta)

    def curve(t):
        t = np.asarray(t, float)
        seg = -sigma + 1j * np.minimum(t, 1.0) * sigma * np.tan(theta)
        ray = r0 * np.exp(np.maximum(t - 1.0, 0.0)) * np.exp(1j * (np.pi - theta))
        return np.where(t <= 1.0, seg, ray)

    t = np.r_[np.linspace(0.0, 1.0, n_seg), 1.0 + np.linspace(0.0, np.log(max(r_max / r0, 10.0)), n_ray)[1:]]
    return curve, t


def in_sector(poles: np.ndarray, sigma: float, zeta_min: float, tol: float = 0.0) -> bool:
    """True if every pole has Re < −σ and damping > ζ_min (with a tolerance)."""
    p = np.asarray(poles)
    return bool(np.all(p.real < -sigma + tol) and np.all(damping(p) > zeta_min - tol))


@dataclass(frozen=True)
class BoundaryMargin:
    """μ along a boundary and what follows from it."""

    sweep: MuSweep
    mu_inf: float                  # μ(N₁₁(∞)) = μ(D₁₁)
    margin: float                  # certified: 1 / max(μ_upper)
    margin_upper: float            # achieved: 1 / max(μ_lower) (a δ this large reaches the boundary)
    s_peak: complex                # boundary point of the largest upper bound
    s_worst: complex               # boundary point of the largest lower bound
    worst_delta: np.ndarray | None  # per-parameter δ (∞-norm = margin_upper) putting a pole at s_worst
    nominal_inside: bool

    @property
    def mu_upper(self) -> float:
        return max(self.sweep.peak_upper, self.mu_inf)

    @property
    def mu_lower(self) -> float:
        return self.sweep.peak_lower

    @property
    def gap(self) -> float:
        """Relative gap (upper − lower) / upper of the peak."""
        return float((self.mu_upper - self.mu_lower) / self.mu_upper) if self.mu_upper > 0 else 0.0


def boundary_margin(unc: UncertainSystem, curve, t: np.ndarray, nominal_inside: bool, *, starts: int = 3,
                    zoom: int = 5, peaks: int = 3) -> BoundaryMargin:
    """μ sweep of N₁₁ along the curve ``s(t)`` on the grid ``t``, zoomed in around the largest upper bounds.

    Real-parameter μ peaks are sharp: a coarse grid can step over them. Around each of the ``peaks`` largest
    coarse values the grid is refined ``zoom`` times (7 points between the neighbours of the current maximum),
    then the lower bound is computed on the finest points. The margins hold on the evaluated points.
    """
    n11 = unc.N11
    blocks = unc.blocks
    t = np.asarray(t, float)

    def sweep(tt, lower, maxiter=60, polish=True):
        return mu_sweep_points(n11.A, n11.B, n11.C, n11.D, blocks, curve(tt), lower=lower, starts=starts,
                               maxiter=maxiter, polish=polish)

    coarse = sweep(t, False)
    all_t, all_up = list(t), list(coarse.upper)
    fine_t: list[float] = []
    for i in np.argsort(coarse.upper)[::-1][:peaks]:
        lo, hi = t[max(i - 1, 0)], t[min(i + 1, t.size - 1)]
        for _ in range(zoom):
            tt = np.linspace(lo, hi, 7)[1:-1]
            sw = sweep(tt, False, polish=False)
            all_t += list(tt)
            all_up += list(sw.upper)
            j = int(np.argmax(sw.upper))
            step = tt[1] - tt[0]
            lo, hi = tt[j] - step, tt[j] + step
        fine_t += list(np.linspace(lo, hi, 5))
    fine = sweep(np.asarray(fine_t), True, maxiter=120)
    tt = np.r_[all_t, fine_t]
    order = np.argsort(tt, kind="stable")
    up = np.r_[all_up, fine.upper][order]
    lo_ = np.r_[np.zeros(len(all_t)), fine.lower][order]
    dl = ([None] * len(all_t) + fine.deltas)
    sw = MuSweep(curve(tt[order]), up, lo_, [dl[i] for i in order])
    mu_inf = mu_upper(n11.D.astype(complex), blocks).value
    peak = max(sw.peak_upper, mu_inf)
    wd = sw.worst_delta
    return BoundaryMargin(sw, mu_inf, float(np.inf if peak == 0 else 1 / peak), sw.margin_upper,
                          complex(sw.s[sw.i_upper]), complex(sw.s[sw.i_lower]),
                          None if wd is None else unc.delta_from_matrix(wd), nominal_inside)


def stability_margin(unc: UncertainSystem, w: np.ndarray | None = None, **kw) -> BoundaryMargin:
    """Robust stability margin: μ of N₁₁ on s = jω."""
    w = np.r_[0.0, np.logspace(-2, 3, 60)] if w is None else np.asarray(w, float)
    p = unc.N.poles()
    return boundary_margin(unc, lambda t: 1j * np.asarray(t, float), w, bool(np.all(p.real < 0)), **kw)


def modal_margin(unc: UncertainSystem, sigma: float = 0.6, zeta_min: float = 0.55, **kw) -> BoundaryMargin:
    """Modal performance margin on 𝒟 = {Re s < −σ, ζ > ζ_min} (paper: σ = 0.6, ζ_min = 0.55)."""
    p = unc.N.poles()
    r_max = 20.0 * float(np.max(np.abs(p)))
    curve, t = sector_boundary(sigma, zeta_min, r_max)
    res = boundary_margin(unc, curve, t, in_sector(p, sigma, zeta_min), **kw)
    if not res.nominal_inside:  # the nominal model already violates the specification: no margin
        return BoundaryMargin(res.sweep, res.mu_inf, 0.0, 0.0, res.s_peak, res.s_worst, res.worst_delta, False)
    return res


def check_boundary_pole(unc: UncertainSystem, delta: np.ndarray, s: complex) -> float:
    """Distance from ``s`` to the nearest pole of ``F_u(N, Δ(δ))`` (≈ 0 for the worst-case δ of a margin)."""
    p = unc.close(delta).poles()
    return float(np.min(np.abs(p - s)))
