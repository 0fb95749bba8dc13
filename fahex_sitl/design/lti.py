"""Light continuous-time state-space systems for the H∞ design toolkit.

A :class:`StateSpace` is an immutable quadruple ``(A, B, C, D)`` of float arrays describing

.. math::

    \\dot x = A x + B u, \\qquad y = C x + D u, \\qquad G(s) = C (sI - A)^{-1} B + D .

It is deliberately much lighter than :class:`control.StateSpace` (no signal names, no timebase,
no operator overloading): the structured H∞ solver builds thousands of closed loops per design and
only needs matrices, frequency responses and poles.  Interoperability with python-control is by
:func:`to_control` / :func:`from_control` (python-control is imported lazily, never at module level).

The lower linear fractional transformation :func:`lft_lower` closes the last ``ny`` outputs and the
last ``nu`` inputs of a generalized plant ``P`` with a controller ``K`` (paper Eq. (11)–(12),
:math:`T_{w\\to z} = \\mathcal F_l(P, K)`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "StateSpace", "lft_lower", "static_lft", "partition", "augment", "freqresp", "response", "ss_from_tf", "ss_gain",
    "to_control", "from_control",
]

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]


def _as_matrix(x: ArrayLike, rows: int | None, cols: int | None, name: str) -> FloatArray:
    a = np.array(x, dtype=float, copy=True)
    if a.ndim == 0:
        a = a.reshape(1, 1)
    if a.ndim == 1:
        # a 1-D vector is read as a row if cols is known to match, else as a column
        if cols is not None and a.size == cols and rows in (None, 1):
            a = a.reshape(1, cols)
        else:
            a = a.reshape(-1, 1)
    if a.ndim != 2:
        raise ValueError(f"{name} must be a 2-D array, got shape {a.shape}")
    if a.size == 0:
        a = a.reshape(rows if rows is not None else a.shape[0], cols if cols is not None else a.shape[1])
    if rows is not None and a.shape[0] != rows:
        raise ValueError(f"{name} has {a.shape[0]} rows, expected {rows}")
    if cols is not None and a.shape[1] != cols:
        raise ValueError(f"{name} has {a.shape[1]} columns, expected {cols}")
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class StateSpace:
    """Continuous-time LTI system :math:`G(s) = C (sI - A)^{-1} B + D`.

    Parameters
    ----------
    A : array_like, shape (nx, nx)
    B : array_like, shape (nx, nu)
    C : array_like, shape (ny, nx)
    D : array_like, shape (ny, nu)

    Notes
    -----
    Arrays are copied and made read-only.  A static gain has ``nx = 0`` (use :func:`ss_gain`).
    """

    A: FloatArray
    B: FloatArray
    C: FloatArray
    D: FloatArray
    _cache: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        D = np.atleast_2d(np.asarray(self.D, dtype=float))
        A = np.atleast_2d(np.asarray(self.A, dtype=float))
        nx = 0 if A.size == 0 else A.shape[0]
        ny, nu = D.shape
        object.__setattr__(self, "A", _as_matrix(self.A, nx, nx, "A"))
        object.__setattr__(self, "B", _as_matrix(self.B, nx, nu, "B"))
        object.__setattr__(self, "C", _as_matrix(self.C, ny, nx, "C"))
        object.__setattr__(self, "D", _as_matrix(D, ny, nu, "D"))

    # ------------------------------------------------------------------ sizes
    @property
    def nx(self) -> int:
        """Number of states."""
        return self.A.shape[0]

    @property
    def nu(self) -> int:
        """Number of inputs."""
        return self.D.shape[1]

    @property
    def ny(self) -> int:
        """Number of outputs."""
        return self.D.shape[0]

    def __repr__(self) -> str:
        return f"StateSpace(nx={self.nx}, nu={self.nu}, ny={self.ny})"

    # --------------------------------------------------------------- analysis
    def poles(self) -> ComplexArray:
        """Eigenvalues of ``A``, shape (nx,), complex (cached)."""
        if "poles" not in self._cache:
            self._cache["poles"] = np.linalg.eigvals(self.A) if self.nx else np.zeros(0, complex)
        return self._cache["poles"]

    def spectral_abscissa(self) -> float:
        """:math:`\\max_i \\operatorname{Re}\\lambda_i(A)` (``-inf`` for a static gain)."""
        p = self.poles()
        return float(np.max(p.real)) if p.size else -np.inf

    def is_stable(self, margin: float = 0.0) -> bool:
        """True if every pole has real part ``< -margin``."""
        return self.spectral_abscissa() < -margin

    def freqresp(self, w: ArrayLike) -> ComplexArray:
        """Frequency response :math:`G(j\\omega)`.

        Parameters
        ----------
        w : array_like, shape (nw,)
            Angular frequencies in rad/s (``np.inf`` allowed: gives ``D``).

        Returns
        -------
        ndarray, shape (nw, ny, nu), complex
        """
        return freqresp(self.A, self.B, self.C, self.D, w)

    def dcgain(self) -> FloatArray:
        """:math:`G(0) = D - C A^{-1} B`, shape (ny, nu)."""
        return self.freqresp([0.0])[0].real

    # ------------------------------------------------------------- structure
    def subsystem(self, inputs: Sequence[int] | slice, outputs: Sequence[int] | slice) -> "StateSpace":
        """The system from the selected inputs to the selected outputs (same states)."""
        i = np.arange(self.nu)[inputs] if isinstance(inputs, slice) else np.asarray(inputs, dtype=int)
        o = np.arange(self.ny)[outputs] if isinstance(outputs, slice) else np.asarray(outputs, dtype=int)
        return StateSpace(self.A, self.B[:, i], self.C[o, :], self.D[np.ix_(o, i)])


def response(A: FloatArray, B: FloatArray, C: FloatArray, D: FloatArray, s: Any) -> ComplexArray:
    """Vectorised :math:`C (sI - A)^{-1} B + D` at complex points ``s`` (a non-finite point gives ``D``),
    shape (ns, ny, nu)."""
    s = np.atleast_1d(np.asarray(list(s) if not isinstance(s, np.ndarray) else s, dtype=complex))
    ny, nu = D.shape
    out = np.empty((s.size, ny, nu), dtype=complex)
    out[:] = D
    n = A.shape[0]
    fin = np.isfinite(s)
    if n == 0 or not np.any(fin):
        return out
    sf = s[fin]
    M = sf[:, None, None] * np.eye(n) - A
    X = np.linalg.solve(M, np.broadcast_to(B.astype(complex), (sf.size, n, nu)))
    out[fin] += C @ X
    return out


def freqresp(A: FloatArray, B: FloatArray, C: FloatArray, D: FloatArray, w: ArrayLike) -> ComplexArray:
    """Vectorised :math:`C (j\\omega I - A)^{-1} B + D` for raw matrices, shape (nw, ny, nu) (``w = inf`` gives D)."""
    with np.errstate(invalid="ignore"):  # j·inf is not finite either way: it gives D
        s = 1j * np.atleast_1d(np.asarray(w, dtype=float))
    return response(A, B, C, D, s)


def ss_gain(D: ArrayLike) -> StateSpace:
    """Static gain as a zero-state :class:`StateSpace`."""
    D = np.atleast_2d(np.asarray(D, dtype=float))
    return StateSpace(np.zeros((0, 0)), np.zeros((0, D.shape[1])), np.zeros((D.shape[0], 0)), D)


def static_lft(
    A: FloatArray,
    B1: FloatArray,
    B2: FloatArray,
    C1: FloatArray,
    C2: FloatArray,
    D11: FloatArray,
    D12: FloatArray,
    D21: FloatArray,
    D22: FloatArray,
    K: FloatArray,
    check: bool = True,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Close a partitioned plant with a *static* gain ``u = K y``.

    With :math:`Q = K (I - D_{22} K)^{-1}`:

    .. math::

        A_{cl} = A + B_2 Q C_2,\\; B_{cl} = B_1 + B_2 Q D_{21},\\;
        C_{cl} = C_1 + D_{12} Q C_2,\\; D_{cl} = D_{11} + D_{12} Q D_{21}.

    Raises
    ------
    ValueError
        If :math:`I - D_{22} K` is singular (ill-posed interconnection) and ``check`` is true.
    """
    ny = D22.shape[0]
    if np.any(D22):
        M = np.eye(ny) - D22 @ K
        if check:
            c = np.linalg.cond(M)
            if not np.isfinite(c) or c > 1e12:
                raise ValueError(f"ill-posed LFT: I - D22 Dk is singular (cond = {c:.3g})")
        Q = np.linalg.solve(M.T, K.T).T
    else:
        Q = K
    B2Q = B2 @ Q
    D12Q = D12 @ Q
    return A + B2Q @ C2, B1 + B2Q @ D21, C1 + D12Q @ C2, D11 + D12Q @ D21


def lft_lower(P: StateSpace, K: StateSpace, ny: int | None = None, nu: int | None = None) -> StateSpace:
    """Lower LFT :math:`\\mathcal F_l(P, K)`: close P's last ``ny`` outputs and last ``nu`` inputs with K.

    The plant is partitioned as

    .. math::

        \\begin{bmatrix} z \\\\ y \\end{bmatrix} =
        \\begin{bmatrix} P_{11} & P_{12} \\\\ P_{21} & P_{22} \\end{bmatrix}
        \\begin{bmatrix} w \\\\ u \\end{bmatrix}, \\qquad u = K y ,

    and the result maps ``w`` (P's first ``P.nu - nu`` inputs) to ``z`` (P's first ``P.ny - ny``
    outputs); its state is ``[x_P; x_K]``.

    Parameters
    ----------
    P : StateSpace
        Generalized plant, inputs ``[w; u]``, outputs ``[z; y]``.
    K : StateSpace
        Controller, ``ny`` inputs and ``nu`` outputs.
    ny, nu : int, optional
        Number of measured outputs / control inputs; default ``K.nu`` / ``K.ny``.

    Raises
    ------
    ValueError
        On size mismatch, or if :math:`I - D_{22} D_K` is singular (ill-posed loop).
    """
    ny = K.nu if ny is None else ny
    nu = K.ny if nu is None else nu
    if K.nu != ny or K.ny != nu:
        raise ValueError(f"K must have {ny} inputs and {nu} outputs, has {K.nu} and {K.ny}")
    if ny > P.ny or nu > P.nu:
        raise ValueError("ny/nu exceed the plant's outputs/inputs")
    parts = partition(P, ny, nu)
    aug = augment(parts, K.nx)
    Kt = np.block([[K.A, K.B], [K.C, K.D]])
    return StateSpace(*static_lft(*aug, Kt))


def partition(P: StateSpace, ny: int, nu: int) -> tuple[FloatArray, ...]:
    """Split P into ``(A, B1, B2, C1, C2, D11, D12, D21, D22)`` with ``ny`` measurements, ``nu`` controls."""
    nw = P.nu - nu
    nz = P.ny - ny
    B, C, D = P.B, P.C, P.D
    return (P.A, B[:, :nw], B[:, nw:], C[:nz], C[nz:], D[:nz, :nw], D[:nz, nw:], D[nz:, :nw], D[nz:, nw:])


def augment(parts: tuple[FloatArray, ...], nk: int) -> tuple[FloatArray, ...]:
    """Augment a partitioned plant so that an order-``nk`` controller becomes a static gain.

    The controller :math:`\\dot x_K = A_K x_K + B_K y,\\; u = C_K x_K + D_K y` is the static map
    :math:`[\\dot x_K; u] = \\tilde K [x_K; y]` with :math:`\\tilde K = [[A_K, B_K], [C_K, D_K]]` on the
    plant with state ``[x; x_K]``:

    .. math::

        \\tilde A = \\operatorname{diag}(A, 0),\\; \\tilde B_2 = \\begin{bmatrix}0 & B_2\\\\ I & 0\\end{bmatrix},\\;
        \\tilde C_2 = \\begin{bmatrix}0 & I\\\\ C_2 & 0\\end{bmatrix},\\;
        \\tilde D_{12} = [0\\; D_{12}],\\; \\tilde D_{21} = \\begin{bmatrix}0\\\\ D_{21}\\end{bmatrix},\\;
        \\tilde D_{22} = \\operatorname{diag}(0, D_{22}).

    Returns
    -------
    tuple
        ``(A, B1, B2, C1, C2, D11, D12, D21, D22)`` of the augmented plant.
    """
    A, B1, B2, C1, C2, D11, D12, D21, D22 = parts
    if nk == 0:
        return parts
    n = A.shape[0]
    nw, nu, nz, ny = B1.shape[1], B2.shape[1], C1.shape[0], C2.shape[0]
    Aa = np.zeros((n + nk, n + nk))
    Aa[:n, :n] = A
    B1a = np.vstack([B1, np.zeros((nk, nw))])
    B2a = np.zeros((n + nk, nk + nu))
    B2a[:n, nk:] = B2
    B2a[n:, :nk] = np.eye(nk)
    C1a = np.hstack([C1, np.zeros((nz, nk))])
    C2a = np.zeros((nk + ny, n + nk))
    C2a[:nk, n:] = np.eye(nk)
    C2a[nk:, :n] = C2
    D12a = np.hstack([np.zeros((nz, nk)), D12])
    D21a = np.vstack([np.zeros((nk, nw)), D21])
    D22a = np.zeros((nk + ny, nk + nu))
    D22a[nk:, nk:] = D22
    return Aa, B1a, B2a, C1a, C2a, D11, D12a, D21a, D22a


def ss_from_tf(num: ArrayLike, den: ArrayLike) -> StateSpace:
    """SISO transfer function ``num(s)/den(s)`` to a controllable-canonical :class:`StateSpace`.

    Parameters
    ----------
    num, den : array_like
        Polynomial coefficients, highest power first (``numpy.polyval`` order); ``deg num <= deg den``.

    Examples
    --------
    The paper's thrust tracking template :math:`W_e(s) = (s/1.7 + 0.3\\pi)/(s + 0.00015\\pi)`:

    >>> We = ss_from_tf([1 / 1.7, 0.3 * np.pi], [1, 0.00015 * np.pi])
    """
    num = np.trim_zeros(np.atleast_1d(np.asarray(num, dtype=float)), "f")
    den = np.trim_zeros(np.atleast_1d(np.asarray(den, dtype=float)), "f")
    if den.size == 0:
        raise ValueError("denominator is zero")
    if num.size == 0:
        num = np.zeros(1)
    n = den.size - 1
    if num.size - 1 > n:
        raise ValueError("improper transfer function (deg num > deg den)")
    num = np.concatenate([np.zeros(n + 1 - num.size), num]) / den[0]
    den = den / den[0]
    d = num[0]
    if n == 0:
        return ss_gain([[d]])
    # remainder numerator after removing the feedthrough: num - d*den, degree n-1
    r = num[1:] - d * den[1:]  # coefficients of s^{n-1} .. s^0
    A = np.zeros((n, n))
    A[0, :] = -den[1:]
    A[1:, :-1] = np.eye(n - 1)
    B = np.zeros((n, 1))
    B[0, 0] = 1.0
    C = r.reshape(1, n)
    return StateSpace(A, B, C, [[d]])


def to_control(sys: StateSpace, **kwargs: Any) -> Any:
    """Convert to :class:`control.StateSpace` (keyword arguments such as ``inputs=`` are passed on)."""
    import control  # lazy: python-control is only needed for interop

    if sys.nx == 0:
        return control.ss([], [], [], sys.D, **kwargs)
    return control.ss(sys.A, sys.B, sys.C, sys.D, **kwargs)


def from_control(sys: Any) -> StateSpace:
    """Convert a continuous python-control LTI system (state-space or transfer function)."""
    import control

    if getattr(sys, "dt", 0) not in (0, None):
        raise ValueError("only continuous-time systems are supported")
    s = control.ss(sys)
    return StateSpace(np.asarray(s.A), np.asarray(s.B), np.asarray(s.C), np.asarray(s.D))
