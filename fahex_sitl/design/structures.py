"""Controller parametrisations θ ↦ K̃(θ) = [[A_K, B_K], [C_K, D_K]] for the structured H∞ synthesis.

Each structure gives K̃(θ) and its Jacobian ∂K̃/∂θ (constant for the affine ones), as MATLAB's ``tunableSS``,
``tunableGain``, ``tunablePID`` and ``tunableTF`` blocks do for ``hinfstruct`` (see :mod:`structured`).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .lti import StateSpace

__all__ = ["Structure", "AffineStructure", "TunableSS", "TunableGain", "TunablePID", "TunableTF", "BlockDiagonal"]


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
