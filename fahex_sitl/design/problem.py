"""One plant of the structured H∞ problem: closed loop of the augmented plant, channel norms and subgradients.

:class:`_Problem` closes ``P`` with the static gain K̃(θ) of a :class:`~structures.Structure` (the closed loop as a
static problem, see :mod:`structured`), evaluates the max of the channel H∞ norms (:mod:`hinfnorm`), and gives the
pieces of the tangent model: the Clarke subgradients of σ̄ at the local peaks and the gradients of the free
closed-loop eigenvalues. Both local solvers (:mod:`nonsmooth`, :mod:`epigraph`) work on it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
from numpy.typing import NDArray

from .hinfnorm import Channel, _FreqEval, _level_set, _local_peaks
from .lti import StateSpace, augment, partition
from .structures import Structure

__all__ = ["SolverOptions", "fixed_modes", "free_mask"]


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


def free_mask(lam: NDArray, fixed: NDArray, match_tol: float | None = None) -> NDArray:
    """The closed-loop eigenvalues ``lam`` that are not fixed modes.

    Each fixed mode claims its nearest unclaimed eigenvalue; with ``match_tol`` only one within
    ``match_tol · (1 + |mode|)`` of it (an eigenvalue that moved away is then still free).
    """
    free = np.ones(lam.size, bool)
    for fm in fixed:
        d = np.abs(lam - fm)
        d[~free] = np.inf
        j = int(np.argmin(d))
        if match_tol is None or d[j] <= match_tol * (1.0 + abs(fm)):
            free[j] = False
    return free



@dataclass(frozen=True)
class SolverOptions:
    """Options of :func:`~.structured.hinfstruct` (and of the problem it solves).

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
        free = free_mask(lam, self.fixed, match_tol=1e-6)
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
