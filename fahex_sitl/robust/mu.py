"""Structured singular value μ: bounds for mixed real/complex block structures (paper Sect. 4.3).

For a complex matrix ``M`` (n × n) and a block structure 𝚫 = {diag(δ₁ I_{r₁}, …, Δ_F, …)} the structured singular
value is ``μ_𝚫(M) = 1 / min{σ̄(Δ) : Δ ∈ 𝚫, det(I − M Δ) = 0}`` (Doyle 1982). Blocks here are

* ``real``     — a repeated real scalar ``δ I_r`` (parametric uncertainty, Y = (1 + K δ) Y⁰),
* ``complex``  — a repeated complex scalar ``δ I_r``,
* ``full``     — a square complex full block ``Δ ∈ ℂ^{p×p}`` (e.g. the fictitious performance block).

Upper bound — the D–G scaling bound of Fan, Tits & Doyle (IEEE TAC 36, 1991) in its LMI form (Young, Newlin & Doyle,
CDC 1991; Packard & Doyle, Automatica 29, 1993, Thm. 9.5)::

    μ_𝚫(M) ≤ β   if  ∃ D ∈ 𝐃 (D = D* > 0, commuting with 𝚫), G ∈ 𝐆 (G = G*, nonzero on real blocks only):
                      M* D M + j (G M − M* G) − β² D ⪯ 0 .

For fixed (D, G) the smallest such β² is the largest generalized eigenvalue λ_max of the Hermitian-definite pencil
``(M* D M + j(G M − M* G), D)``; the bound is the infimum over (D, G), a generalized eigenvalue problem (quasi-convex).
We minimise λ_max with BFGS, with the exact first-order derivative of a simple eigenvalue
``dλ = v*(dH − λ dD) v`` (v the D-normalised eigenvector) through the parameterisations
``D_b = L_b L_b*`` (L_b lower triangular with positive diagonal) and ``G_b`` Hermitian, block by block. *Any* (D, G)
gives a valid bound, so the value returned is a certified upper bound whatever the optimiser's convergence; only its
tightness depends on it. λ_max ≤ 0 certifies μ = 0 (e.g. a real scalar block facing a non-real M).

Lower bound — Young & Doyle's characterisation ``μ_𝚫(M) = max_{Q ∈ 𝐐} ρ_R(Q M)`` (𝐐: real blocks in [−1, 1],
complex scalars on the unit circle, full blocks with σ̄ ≤ 1; ρ_R the largest |real eigenvalue|), Young & Doyle,
"A lower bound for the mixed μ problem", IEEE TAC 42, 1997. Instead of their power iteration (which is known to
converge poorly on purely real problems, our case) we maximise Re λ(Q M) subject to Im λ(Q M) = 0 with SLSQP from
several starts (a worst-case-perturbation search, as recommended for real problems by MathWorks' ``muwcglb``
description). Every value returned is checked: with ``Δ = Q / λ``, ``I − M Δ`` is singular to rounding, so the
lower bound is achieved by an explicit perturbation of size ``1/λ``.
"""

from __future__ import annotations

import functools
import warnings
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from scipy.linalg import eigh
from scipy.optimize import minimize

from ..design.lti import response

__all__ = ["Block", "BlockStructure", "MuUpper", "MuLower", "MuSweep", "mu_upper", "mu_lower", "mu_bounds",
           "mu_sweep", "mu_sweep_points", "block_diag_delta"]


@dataclass(frozen=True)
class Block:
    """One uncertainty block: ``kind`` ∈ {'real', 'complex', 'full'}, ``size`` = repetition r (scalars) or p (full)."""

    kind: str
    size: int = 1
    name: str = ""

    def __post_init__(self) -> None:
        if self.kind not in ("real", "complex", "full"):
            raise ValueError(f"block kind must be 'real', 'complex' or 'full', got {self.kind!r}")
        if self.size < 1:
            raise ValueError("block size must be >= 1")


BlockStructure = Sequence[Block]


def _offsets(blocks: BlockStructure) -> list[tuple[int, int]]:
    out, k = [], 0
    for b in blocks:
        out.append((k, k + b.size))
        k += b.size
    return out


def block_diag_delta(blocks: BlockStructure, values: Sequence) -> np.ndarray:
    """Δ = diag(δ₁ I_{r₁}, …, Δ_F, …) from one value per block (scalar for scalar blocks, p×p for full)."""
    n = sum(b.size for b in blocks)
    d = np.zeros((n, n), complex)
    for (i0, i1), b, v in zip(_offsets(blocks), blocks, values):
        d[i0:i1, i0:i1] = np.asarray(v) if b.kind == "full" else v * np.eye(b.size)
    return d


# ---------------------------------------------------------------------------------------------- upper bound
@dataclass(frozen=True)
class MuUpper:
    """Upper bound ``value`` with the certifying scalings ``D`` (n×n, > 0) and ``G`` (n×n Hermitian)."""

    value: float
    D: np.ndarray
    G: np.ndarray
    x: np.ndarray  # optimiser parameters (warm start for the next frequency)


class _Scalings:
    """The D–G scalings' parameters laid out as index arrays, built once per block structure.

    Per scalar block of size r: r logarithms of the diagonal of L (D = L Lᴴ, lower triangular), then r(r−1)/2
    complex entries below it; for a real block also r real diagonal entries of G, then r(r−1)/2 complex entries
    above it (G Hermitian). A full block has one parameter, log of its D = e^x I. :meth:`unpack` and :meth:`grad`
    then cost a few array operations whatever the number of blocks (the analysis evaluates them ~10⁵ times).
    """

    def __init__(self, blocks: BlockStructure):
        self.n = sum(b.size for b in blocks)
        cols: dict[str, list] = {name: [] for name in ("ld_pos", "ld_par", "ld_half", "lo_i", "lo_j", "lo_re",
                                                       "gd_pos", "gd_par", "gu_i", "gu_j", "gu_re")}

        def add(**kw) -> None:
            for name, value in kw.items():
                cols[name].append(value)

        k = 0
        for (i0, _), b in zip(_offsets(blocks), blocks):
            r = b.size
            if b.kind == "full":       # D = e^x I: L = e^(x/2) I
                for i in range(r):
                    add(ld_pos=i0 + i, ld_par=k, ld_half=0.5)
                k += 1
                continue
            for i in range(r):
                add(ld_pos=i0 + i, ld_par=k + i, ld_half=1.0)
            k += r
            for i in range(r):
                for j in range(i):
                    add(lo_i=i0 + i, lo_j=i0 + j, lo_re=k)     # imaginary part at k + 1
                    k += 2
            if b.kind == "real":
                for i in range(r):
                    add(gd_pos=i0 + i, gd_par=k + i)
                k += r
                for i in range(r):
                    for j in range(i + 1, r):
                        add(gu_i=i0 + i, gu_j=i0 + j, gu_re=k)
                        k += 2
        self.npar = k
        for name, values in cols.items():
            setattr(self, name, np.array(values, float if name == "ld_half" else int))
        self.log_mask = np.zeros(k, bool)       # the logarithms of D's diagonal
        self.log_mask[self.ld_par] = True

    def unpack(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(D, G, L) of the parameters ``x``."""
        n = self.n
        L = np.zeros((n, n), complex)
        L[self.ld_pos, self.ld_pos] = np.exp(self.ld_half * x[self.ld_par])
        L[self.lo_i, self.lo_j] = x[self.lo_re] + 1j * x[self.lo_re + 1]
        G = np.zeros((n, n), complex)
        G[self.gd_pos, self.gd_pos] = x[self.gd_par]
        upper = x[self.gu_re] + 1j * x[self.gu_re + 1]
        G[self.gu_i, self.gu_j] = upper
        G[self.gu_j, self.gu_i] = upper.conj()
        return L @ L.conj().T, G, L

    def grad(self, L: np.ndarray, XD: np.ndarray, XG: np.ndarray) -> np.ndarray:
        """Chain rule from dλ = tr(XD dD) + tr(XG dG) to the parameters (dλ = 2 Re Σ_ij P_ji dL_ij, P = Lᴴ XD)."""
        P = L.conj().T @ XD
        g = np.zeros(self.npar)
        d = self.ld_pos
        np.add.at(g, self.ld_par, 2.0 * self.ld_half * np.real(P[d, d] * L[d, d]))
        p_ji = P[self.lo_j, self.lo_i]
        g[self.lo_re] = 2.0 * p_ji.real
        g[self.lo_re + 1] = -2.0 * p_ji.imag
        g[self.gd_par] = np.real(XG[self.gd_pos, self.gd_pos])
        xg = XG[self.gu_i, self.gu_j]
        g[self.gu_re] = 2.0 * xg.real
        g[self.gu_re + 1] = 2.0 * xg.imag
        return g


@functools.lru_cache(maxsize=64)
def _scalings(blocks: tuple) -> _Scalings:
    return _Scalings(blocks)


class _Certified(Exception):
    pass


#: smallest eigenvalue ratio of the D scaling accepted in a certificate (cond(D) <= 1e10)
_D_COND = 1e-10


def mu_upper(M: np.ndarray, blocks: BlockStructure, x0: np.ndarray | None = None, maxiter: int = 200) -> MuUpper:
    """D–G upper bound on ``μ_𝚫(M)`` (Fan–Tits–Doyle, LMI/GEVP form; see the module docstring).

    Parameters
    ----------
    M : (n, n) complex matrix
    blocks : block structure, ``sum(size) == n``
    x0 : warm-start parameters (from a previous :class:`MuUpper`)
    maxiter : BFGS iterations

    Returns
    -------
    MuUpper
        ``value`` ≥ μ_𝚫(M), certified by the returned ``D``, ``G``.
    """
    M = np.asarray(M, dtype=complex)
    n = M.shape[0]
    if sum(b.size for b in blocks) != n or M.shape != (n, n):
        raise ValueError("block structure does not match M")
    scale = float(np.linalg.norm(M, 2))
    lay = _scalings(tuple(blocks))
    npar = lay.npar
    if scale == 0.0:
        return MuUpper(0.0, np.eye(n, dtype=complex), np.zeros((n, n), complex), np.zeros(npar))
    Mn = M / scale
    Mh = Mn.conj().T
    best = {"lam": np.inf, "x": np.zeros(npar)}

    # D's log-diagonal is kept within ±8 (BFGS cannot run off to a singular D; certificates need cond(D) <= 1e10),
    # the other parameters within ±60
    lim = np.where(lay.log_mask, 8.0, 60.0)

    def fun(x: np.ndarray):
        if not np.all(np.abs(x) < lim):
            return 1e6, -np.sign(x) * (np.abs(x) >= lim)
        D, G, L = lay.unpack(x)
        H = Mh @ D @ Mn + 1j * (G @ Mn - Mh @ G)
        H = 0.5 * (H + H.conj().T)
        try:
            lam, vec = eigh(H, D, subset_by_index=[n - 1, n - 1])
        except (np.linalg.LinAlgError, ValueError):
            return 1e6, np.zeros_like(x)
        if lam.size == 0 or not np.isfinite(lam[0]):
            return 1e6, np.zeros_like(x)
        lam = float(lam[0])
        v = vec[:, 0]
        # a certificate is only as good as the generalized eigenproblem that computes it: with D close to singular
        # (cond > 1e10) eigh(H, D) loses its digits and may "certify" any value (seen: bounds below a value that a
        # vertex of the box attains). BFGS may pass through such points, but they never become the bound.
        if lam < best["lam"] or lam <= -1e-9:
            ev = np.linalg.eigvalsh(D)
            if ev[0] > _D_COND * ev[-1]:
                if lam < best["lam"]:
                    best["lam"], best["x"] = lam, x.copy()
                if lam <= -1e-9:
                    raise _Certified
        a = Mn @ v
        XD = np.outer(a, a.conj()) - lam * np.outer(v, v.conj())
        XG = 1j * (np.outer(a, v.conj()) - np.outer(v, a.conj()))
        return lam, lay.grad(L, XD, XG)

    starts = [np.zeros(npar)] if x0 is None else [np.asarray(x0, float)]
    for xs in starts:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                minimize(fun, xs, jac=True, method="BFGS", options={"maxiter": maxiter, "gtol": 1e-9})
        except _Certified:
            break
    D, G, _ = lay.unpack(best["x"])
    lam = best["lam"]
    val = 0.0 if lam <= 0 else float(np.sqrt(lam)) * scale
    return MuUpper(val, D, G, best["x"])


# ---------------------------------------------------------------------------------------------- lower bound
@dataclass(frozen=True)
class MuLower:
    """Lower bound ``value`` with a perturbation ``Delta`` ∈ 𝚫, σ̄-size ``1/value``, making ``I − M Δ`` singular.

    ``q`` holds the per-block values of Q = value·Δ (real numbers in [−1, 1] for real blocks, unit complex numbers
    for complex scalars, p×p matrices with σ̄ ≤ 1 for full blocks).
    """

    value: float
    Delta: np.ndarray
    q: list


def _q_from(y: np.ndarray, blocks: BlockStructure) -> tuple[list, np.ndarray]:
    vals, k = [], 0
    for b in blocks:
        if b.kind == "real":
            vals.append(float(np.clip(y[k], -1.0, 1.0)))
            k += 1
        elif b.kind == "complex":
            vals.append(np.exp(1j * y[k]))
            k += 1
        else:
            p = b.size
            a = y[k:k + p] + 1j * y[k + p:k + 2 * p]
            c = y[k + 2 * p:k + 3 * p] + 1j * y[k + 3 * p:k + 4 * p]
            na, nc = np.linalg.norm(a), np.linalg.norm(c)
            vals.append(np.outer(a, c.conj()) / (na * nc) if na > 0 and nc > 0 else np.zeros((p, p)))
            k += 4 * p
    return vals, block_diag_delta(blocks, vals)


def _lower_dim(blocks: BlockStructure) -> int:
    return sum(4 * b.size if b.kind == "full" else 1 for b in blocks)


def _pick(lams: np.ndarray, weight: float = 4.0) -> complex:
    return lams[np.argmax(lams.real - weight * np.abs(lams.imag))]


def _start_from_vectors(M: np.ndarray, blocks: BlockStructure, rng: np.random.Generator) -> np.ndarray:
    """A start that aligns each block with the dominant singular pair of M (exact for one full block)."""
    u, s, vh = np.linalg.svd(M)
    uu, vv = u[:, 0], vh[0].conj()
    y = []
    for (i0, i1), b in zip(_offsets(blocks), blocks):
        if b.kind == "real":
            z = np.vdot(uu[i0:i1], vv[i0:i1])  # Q ≈ v u* block-wise
            y.append(np.sign(z.real) if z.real != 0 else 1.0)
        elif b.kind == "complex":
            z = np.vdot(uu[i0:i1], vv[i0:i1])
            y.append(np.angle(z) if z != 0 else 0.0)
        else:
            a, c = vv[i0:i1], uu[i0:i1]
            y += list(a.real) + list(a.imag) + list(c.real) + list(c.imag)
    return np.asarray(y, float)


def _rank_one_real(M: np.ndarray, blocks: BlockStructure) -> MuLower | None:
    """Exact μ of a rank-one ``M = a bᴴ`` against real scalar blocks (None when that is not the case).

    ``I − M Δ`` is singular iff ``Σ δᵢ zᵢ = 1`` with ``z = a ⊙ conj(b)``: the smallest ``max |δᵢ|`` solving the two
    real equations is a linear programme, and μ is its inverse (Young 1993; Chen, Fan & Nett 1994, rank-one real μ).
    """
    if not all(b.kind == "real" and b.size == 1 for b in blocks) or M.shape[0] != len(blocks):
        return None
    u, sv, vh = np.linalg.svd(M)
    if sv[0] == 0.0 or (sv.size > 1 and sv[1] > 1e-10 * sv[0]):
        return None
    from scipy.optimize import linprog

    a, b = u[:, 0] * sv[0], vh[0].conj()
    z = a * b.conj()
    n = z.size
    # variables [delta (n), t]; minimise t, -t <= delta_i <= t, sum delta Re z = 1, sum delta Im z = 0
    c = np.r_[np.zeros(n), 1.0]
    a_ub = np.block([[np.eye(n), -np.ones((n, 1))], [-np.eye(n), -np.ones((n, 1))]])
    a_eq = np.vstack([np.r_[z.real, 0.0], np.r_[z.imag, 0.0]])
    res = linprog(c, A_ub=a_ub, b_ub=np.zeros(2 * n), A_eq=a_eq, b_eq=[1.0, 0.0],
                  bounds=[(None, None)] * n + [(0, None)], method="highs")
    if not res.success or res.x[-1] <= 0.0:
        return MuLower(0.0, np.zeros((n, n), complex), [0.0] * n)
    delta = res.x[:n]
    mu = 1.0 / res.x[-1]
    return MuLower(float(mu), np.diag(delta).astype(complex), list(delta * mu))


def mu_lower(M: np.ndarray, blocks: BlockStructure, starts: int = 4, rng: np.random.Generator | None = None,
             q0: np.ndarray | None = None) -> tuple[MuLower, np.ndarray]:
    """Lower bound on ``μ_𝚫(M)`` from ``max_Q ρ_R(Q M)`` (Young–Doyle 1997), searched with SLSQP.

    Returns the bound (with its singularising Δ) and the search vector (warm start for a neighbouring frequency).
    """
    M = np.asarray(M, dtype=complex)
    n = M.shape[0]
    rng = np.random.default_rng(0) if rng is None else rng
    dim = _lower_dim(blocks)
    exact = _rank_one_real(M, blocks)
    if exact is not None:
        return exact, np.clip(np.asarray(exact.q, float), -1.0, 1.0)
    bounds = []
    for b in blocks:
        bounds += [(-1.0, 1.0)] if b.kind == "real" else [(None, None)] * (1 if b.kind == "complex" else 4 * b.size)
    scale = float(np.linalg.norm(M, 2))
    if scale == 0.0:
        return MuLower(0.0, np.zeros((n, n), complex), [0.0] * len(blocks)), np.zeros(dim)
    Mn = M / scale

    def lam_of(y):
        _, Q = _q_from(y, blocks)
        return _pick(np.linalg.eigvals(Q @ Mn))

    cands = [_start_from_vectors(Mn, blocks, rng), np.array([1.0 if b.kind == "real" else 0.0 for b in blocks
                                                              for _ in range(1 if b.kind != "full" else 4 * b.size)])]
    if q0 is not None:
        cands.insert(0, np.asarray(q0, float))
    while len(cands) < starts:
        y = []
        for b in blocks:
            if b.kind == "real":
                y.append(rng.choice([-1.0, 1.0]) * rng.uniform(0.5, 1.0))
            elif b.kind == "complex":
                y.append(rng.uniform(-np.pi, np.pi))
            else:
                y += list(rng.standard_normal(4 * b.size))
        cands.append(np.asarray(y))
    best_val, best_y = 0.0, cands[0]
    for y0 in cands[:max(starts, 1 + (q0 is not None))]:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                res = minimize(lambda y: -lam_of(y).real, y0, method="SLSQP", bounds=bounds,
                               constraints=[{"type": "eq", "fun": lambda y: lam_of(y).imag}],
                               options={"maxiter": 100, "ftol": 1e-12})
                ys = [_polish(res.x, Mn, blocks), res.x, y0]
            except (ValueError, np.linalg.LinAlgError):
                ys = [y0]
        for y in ys:
            val = _validated(y, Mn, blocks)
            if val > best_val:
                best_val, best_y = val, np.asarray(y, float)
    if all(b.kind == "real" for b in blocks):
        # vertex search: all coordinates at ±1 except one, solved for Im λ = 0 (the LP optimum of rank-one cases)
        for base in (np.sign(best_y) + (best_y == 0), np.sign(cands[0]) + (cands[0] == 0)):
            for i in range(len(blocks)):
                for sgn in (1.0, -1.0):
                    for start in (-0.6, 0.0, 0.6):
                        y = sgn * base.astype(float)
                        y[i] = start
                        y = _polish(y, Mn, blocks, coord=i)
                        val = _validated(y, Mn, blocks)
                        if val > best_val:
                            best_val, best_y = val, y
    q, Q = _q_from(best_y, blocks)
    if best_val <= 0:
        return MuLower(0.0, np.zeros((n, n), complex), q), best_y
    return MuLower(best_val * scale, Q / (best_val * scale), q), best_y


def _polish(y: np.ndarray, Mn: np.ndarray, blocks: BlockStructure, coord: int | None = None) -> np.ndarray:
    """Drive Im λ(QM) to zero exactly by a secant search on one interior real (or phase) coordinate."""
    y = np.array(y, float)
    free = [i for i, b in enumerate(blocks) if b.kind != "full" and (b.kind == "complex" or abs(y[i]) < 1.0)]
    if not free or any(b.kind == "full" for b in blocks):
        return y
    i = free[0] if coord is None else coord

    def im(v):
        yy = y.copy()
        yy[i] = v
        _, Q = _q_from(yy, blocks)
        return _pick(np.linalg.eigvals(Q @ Mn)).imag

    x0, x1 = y[i], y[i] + 1e-4
    f0, f1 = im(x0), im(x1)
    for _ in range(30):
        if f1 == f0 or abs(f1) < 1e-14:
            break
        x0, x1, f0 = x1, x1 - f1 * (x1 - x0) / (f1 - f0), f1
        if blocks[i].kind == "real":
            x1 = float(np.clip(x1, -1.0, 1.0))
        f1 = im(x1)
    y[i] = x1
    return y


def _validated(y: np.ndarray, Mn: np.ndarray, blocks: BlockStructure) -> float:
    """ρ_R(Q M) for the eigenvalue that is real to rounding, else 0 (never an unachieved value)."""
    _, Q = _q_from(y, blocks)
    lams = np.linalg.eigvals(Q @ Mn)
    real = lams[np.abs(lams.imag) <= 1e-7 * max(1.0, np.abs(lams).max())]
    if real.size == 0:
        return 0.0
    lam = real[np.argmax(np.abs(real.real))].real
    if abs(lam) < 1e-14:
        return 0.0
    # a negative real eigenvalue of QM is a positive one of (−Q)M; −Q is in 𝐐 too
    n = Mn.shape[0]
    smin = np.linalg.svd(np.eye(n) - Mn @ (Q / lam), compute_uv=False)[-1]
    return abs(lam) if smin < 1e-6 else 0.0


def mu_bounds(M: np.ndarray, blocks: BlockStructure, starts: int = 4,
              rng: np.random.Generator | None = None) -> tuple[float, float, np.ndarray]:
    """(upper, lower, Δ_worst) of ``μ_𝚫(M)`` for one constant matrix."""
    up = mu_upper(M, blocks)
    lo, _ = mu_lower(M, blocks, starts=starts, rng=rng)
    return up.value, min(lo.value, up.value * (1 + 1e-9)) if up.value > 0 else lo.value, lo.Delta


# ---------------------------------------------------------------------------------------------- sweeps
@dataclass(frozen=True)
class MuSweep:
    """μ bounds along a set of points ``s`` of the complex plane (jω for stability, a sector boundary for modal)."""

    s: np.ndarray
    upper: np.ndarray
    lower: np.ndarray
    deltas: list  # per point: the singularising Δ of the lower bound (n × n) or None

    @property
    def peak_upper(self) -> float:
        return float(np.max(self.upper))

    @property
    def peak_lower(self) -> float:
        return float(np.max(self.lower))

    @property
    def i_upper(self) -> int:
        return int(np.argmax(self.upper))

    @property
    def i_lower(self) -> int:
        return int(np.argmax(self.lower))

    @property
    def margin(self) -> float:
        """Certified robustness margin 1 / max μ_upper (uncertainty box scaled by this stays inside)."""
        return float(np.inf if self.peak_upper == 0 else 1.0 / self.peak_upper)

    @property
    def margin_upper(self) -> float:
        """1 / max μ_lower: a perturbation this large (∞-norm) reaches the boundary."""
        return float(np.inf if self.peak_lower == 0 else 1.0 / self.peak_lower)

    @property
    def worst_delta(self) -> np.ndarray | None:
        return self.deltas[self.i_lower]


def mu_sweep_points(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, blocks: BlockStructure,
                    s: np.ndarray, lower: bool = True, starts: int = 3, lower_every: int = 1,
                    rng: np.random.Generator | None = None, maxiter: int = 60, polish: bool = True) -> MuSweep:
    """μ bounds of ``N(s) = C (sI − A)^{-1} B + D`` at each complex point of ``s`` (warm-started along s)."""
    s = np.asarray(s, dtype=complex)
    Ms = response(A, B, C, D, s)
    rng = np.random.default_rng(0) if rng is None else rng
    up = np.zeros(s.size)
    lo = np.zeros(s.size)
    deltas: list = [None] * s.size
    xs: list = [None] * s.size
    x = None
    q = None
    for k in range(s.size):
        u = mu_upper(Ms[k], blocks, x0=x, maxiter=maxiter)
        up[k], x = u.value, u.x
        xs[k] = x
    # polish: a warm-started short run may stall on the nonsmooth λ_max; re-optimise (from the warm start and from
    # D = I, G = 0) the largest values until the largest one is a polished value
    polished = np.zeros(s.size, bool)
    for _ in range(s.size if polish else 0):
        k = int(np.argmax(up))
        if polished[k]:
            break
        cands = [mu_upper(Ms[k], blocks, x0=xs[k], maxiter=250), mu_upper(Ms[k], blocks, maxiter=250)]
        if k > 0:
            cands.append(mu_upper(Ms[k], blocks, x0=xs[k - 1], maxiter=250))
        up[k] = min(up[k], *(c.value for c in cands))
        polished[k] = True
    for k in range(s.size):
        if lower and (k % lower_every == 0):
            l_, q = mu_lower(Ms[k], blocks, starts=starts, rng=rng, q0=q)
            lo[k] = min(l_.value, up[k]) if up[k] > 0 else 0.0
            deltas[k] = l_.Delta if l_.value > 0 else None
    return MuSweep(s, up, lo, deltas)


def mu_sweep(N, blocks: BlockStructure, w: np.ndarray, **kw) -> tuple[np.ndarray, np.ndarray, list]:
    """μ bounds of the Δ-channel system ``N`` (a :class:`~fahex_sitl.design.lti.StateSpace`) on ``s = jω``.

    Returns ``(upper, lower, worst_delta)``: arrays over ``w`` and, per frequency, the singularising Δ of the lower
    bound (``None`` where none was found).
    """
    sw = mu_sweep_points(N.A, N.B, N.C, N.D, blocks, 1j * np.asarray(w, float), **kw)
    return sw.upper, sw.lower, sw.deltas
