"""Full-order H∞ synthesis (the reference of paper Sect. 3.1) via python-control ``hinfsyn`` / SLICOT SB10AD.

The Riccati solution (Glover & Doyle 1988, as implemented in SLICOT SB10AD) needs

- (A1) :math:`(A, B_2)` stabilisable and :math:`(C_2, A)` detectable,
- (A2) :math:`D_{12}` full column rank and :math:`D_{21}` full row rank,
- (A3)/(A4) no invariant zeros of :math:`P_{12}` / :math:`P_{21}` on the imaginary axis.

The paper's plants violate (A2): the velocity measurement :math:`\\dot y` of Eq. (11) carries no
noise, so a row of :math:`D_{21}` is zero.  When SB10AD refuses the plant, a minimal regularisation is
applied, in this order, each step keeping the previous ones:

1. ``"D"``: tiny exogenous inputs on every measurement, :math:`D_{21} \\to [D_{21},\\; \\epsilon_{21} I]`
   (extra columns of :math:`B_1, D_{11}` zero), and tiny exogenous outputs on every control,
   :math:`D_{12} \\to [D_{12};\\; \\epsilon_{12} I]` (extra rows of :math:`C_1, D_{11}` zero);
2. ``"D+x"``: in addition tiny process noise and state penalties,
   :math:`B_1 \\to [B_1,\\; \\epsilon_x I]`, :math:`C_1 \\to [C_1;\\; \\epsilon_x I]`, which removes
   imaginary-axis zeros (A3)/(A4).

Each ε is ``eps_rel`` times the largest singular value of the block it regularises (or 1 if that
block is zero).  The added channels can only increase the closed-loop norm, so the γ of the
regularised problem bounds that of the original from above; the controller is then evaluated on
the **unregularised** P, which is what :class:`FullOrderResult` reports.  The optimal γ is bracketed by bisection on γ with ``job=4`` (the central controller at a given γ;
deterministic, with a stated bracket width, unlike SB10AD's own γ iteration, ``job=3``, whose end point and run
time vary with the machine), and the reference controller is the central one 0.1 % above the bracket.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
from numpy.typing import NDArray

from .hinfnorm import Channel, channel_norms, hinf_norm
from .lti import StateSpace, lft_lower, partition

__all__ = ["FullOrderResult", "hinfsyn_full", "regularise"]


@dataclass(frozen=True)
class FullOrderResult:
    """Result of :func:`hinfsyn_full`.

    Attributes
    ----------
    K : StateSpace
        Full-order controller (order = P.nx), inputs y, outputs u.
    gamma : float
        :math:`\\|\\mathcal F_l(P, K)\\|_\\infty` over all of w → z, for the unregularised P.
    gamma_synthesis : float
        γ reported by SB10AD for the (possibly regularised) problem.
    channel_norms : ndarray or None, shape (n_channels,)
        Per-channel norms on the unregularised P, if ``channels`` were given.
    max_channel : float or None
        :math:`\\max_i \\|T_i\\|_\\infty` (paper Eq. (12)), the figure to compare structured designs with.
    regularisation : str
        ``"none"``, ``"D"`` or ``"D+x"`` (see module docstring).
    eps : tuple of float
        ``(eps21, eps12, eps_x)`` used (zeros when not applied).
    method : str
        ``"bisection"`` (SB10AD job 4).
    messages : tuple of str
        Why earlier attempts were refused.
    """

    K: StateSpace
    gamma: float
    gamma_synthesis: float
    channel_norms: NDArray | None
    max_channel: float | None
    regularisation: str
    eps: tuple[float, float, float]
    method: str
    messages: tuple[str, ...]


def _smax(M: NDArray) -> float:
    return float(np.linalg.norm(M, 2)) if M.size and np.any(M) else 0.0


def regularise(P: StateSpace, ny: int, nu: int, eps_rel: float = 1e-4, states: bool = False) -> tuple[StateSpace, tuple[float, float, float]]:
    """Append tiny exogenous inputs/outputs that make :math:`D_{21}`, :math:`D_{12}` full rank.

    Parameters
    ----------
    P : StateSpace
        Generalized plant, inputs ``[w; u]``, outputs ``[z; y]``.
    ny, nu : int
        Number of measurements / controls.
    eps_rel : float
        Relative size of the added terms.
    states : bool
        Also add :math:`\\epsilon_x I` process-noise inputs and state outputs.

    Returns
    -------
    P_reg : StateSpace
        Inputs ``[w; w_eps; u]``, outputs ``[z; z_eps; y]``; the original channels are unchanged.
    eps : (eps21, eps12, eps_x)
    """
    A, B1, B2, C1, C2, D11, D12, D21, D22 = partition(P, ny, nu)
    n = A.shape[0]
    e21 = eps_rel * (_smax(D21) or 1.0)
    e12 = eps_rel * (_smax(D12) or 1.0)
    ex = eps_rel * max(_smax(B1), _smax(C1), 1e-300) if states else 0.0
    if states and ex <= 1e-300:
        ex = eps_rel
    nw, nz = B1.shape[1], C1.shape[0]
    # extra inputs: [measurement noise (ny); process noise (n if states)]
    nwx = ny + (n if states else 0)
    nzx = nu + (n if states else 0)
    B1x = np.hstack([np.zeros((n, ny))] + ([ex * np.eye(n)] if states else []))
    D21x = np.hstack([e21 * np.eye(ny)] + ([np.zeros((ny, n))] if states else []))
    C1x = np.vstack([np.zeros((nu, n))] + ([ex * np.eye(n)] if states else []))
    D12x = np.vstack([e12 * np.eye(nu)] + ([np.zeros((n, nu))] if states else []))
    Bn = np.hstack([B1, B1x, B2])
    Cn = np.vstack([C1, C1x, C2])
    Dn = np.block(
        [
            [D11, np.zeros((nz, nwx)), D12],
            [np.zeros((nzx, nw)), np.zeros((nzx, nwx)), D12x],
            [D21, D21x, D22],
        ]
    )
    return StateSpace(A, Bn, Cn, Dn), (e21, e12, ex)


def _sb10ad(P: StateSpace, ny: int, nu: int, gamma: float, job: int) -> tuple[float, StateSpace]:
    from slycot import sb10ad  # lazy

    out = sb10ad(P.nx, P.nu, P.ny, nu, ny, gamma, P.A, P.B, P.C, P.D, job=job)
    return float(out[0]), StateSpace(out[1], out[2], out[3], out[4])


def _feasible(P: StateSpace, ny: int, nu: int, gamma: float) -> StateSpace | None:
    """The central controller at ``gamma`` (SB10AD job 4) if it exists and stabilises, else None."""
    try:
        _, K = _sb10ad(P, ny, nu, gamma, 4)
    except Exception as exc:  # noqa: BLE001 - slycot reports "no solution at this γ" as several error types
        if getattr(exc, "info", None) in (1, 2, 3, 4):  # rank conditions: no γ helps, the plant needs regularising
            raise
        return None
    return K if lft_lower(P, K, ny, nu).is_stable() else None


def _bisection(P: StateSpace, ny: int, nu: int, rtol: float = 1e-6) -> tuple[float, float]:
    """Bracket of the optimal γ by bisection with SB10AD job 4: ``(lo, hi)``, ``hi − lo ≤ rtol · hi``, where
    ``hi`` admits a stabilising central controller and ``lo`` does not."""
    hi = None
    g = 1.0
    for _ in range(40):  # find a feasible upper bound
        if _feasible(P, ny, nu, g) is not None:
            hi = g
            break
        g *= 10.0
    if hi is None:
        raise RuntimeError("no gamma up to 1e40 admits a full-order controller")
    lo = 0.0
    g = hi
    while lo == 0.0 and g > 1e-12:  # a lower bound, by decades
        g /= 10.0
        if _feasible(P, ny, nu, g) is None:
            lo = g
        else:
            hi = g
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        if _feasible(P, ny, nu, mid) is not None:
            hi = mid
        else:
            lo = mid
    return lo, hi


def hinfsyn_full(
    P: StateSpace,
    ny: int,
    nu: int,
    *,
    channels: Sequence[Channel] | None = None,
    eps_rel: float = 1e-4,
    tol: float = 1e-10,
    bisect_rtol: float = 1e-6,
    backoff: float = 1e-3,
) -> FullOrderResult:
    """Full-order H∞ controller for P, with the minimal regularisation SB10AD needs.

    Parameters
    ----------
    P : StateSpace
        Generalized plant, inputs ``[w; u]``, outputs ``[z; y]`` (paper Eq. (11)).
    ny, nu : int
        Number of measurements (controller inputs) / controls (controller outputs).
    channels : sequence of (inputs, outputs), optional
        Channels of Eq. (12) to report on the unregularised closed loop.
    eps_rel : float
        Relative size of the regularising terms (see :func:`regularise`).
    tol : float
        Relative accuracy of the reported norms.
    bisect_rtol : float
        Relative width of the final bracket of the optimal γ (bisection with SB10AD job 4).
    backoff : float
        The reference controller is the central one at ``(1 + backoff)`` times the bracket's upper end: near the
        optimum the central controller degenerates (poles run off to −∞, its coefficients to ±∞), so the
        criterion of the controller *at* the optimum is ill-conditioned and machine dependent; 0.1 % above it,
        it is a smooth function of γ, and the reported figures move by far less than 0.1 % between machines.

    Returns
    -------
    FullOrderResult

    Raises
    ------
    RuntimeError
        If no regularisation level gives a stabilising controller.
    """
    messages: list[str] = []
    nz = P.ny - ny
    nw = P.nu - nu
    for reg in ("none", "D", "D+x"):
        if reg == "none":
            Pr, eps = P, (0.0, 0.0, 0.0)
        else:
            Pr, eps = regularise(P, ny, nu, eps_rel, states=(reg == "D+x"))
        K = None
        method = "bisection"
        try:
            lo, gam = _bisection(Pr, ny, nu, bisect_rtol)
            K = _feasible(Pr, ny, nu, gam * (1.0 + backoff))
        except Exception as exc:  # noqa: BLE001 - rank conditions (A2)-(A4): regularise (further)
            info = getattr(exc, "info", None)
            messages.append(f"{reg}: SB10AD {type(exc).__name__} info={info}: {' '.join(str(exc).split())}")
            K = None
        if K is None:
            continue
        T = lft_lower(P, K, ny, nu)
        if not T.is_stable():
            messages.append(f"{reg}: controller does not stabilise the unregularised plant")
            continue
        g_all, _ = hinf_norm(T, tol)
        cn = mc = None
        if channels is not None:
            cn, _ = channel_norms(T, channels, tol)
            mc = float(np.max(cn))
        assert T.nu == nw and T.ny == nz
        return FullOrderResult(K, float(g_all), gam, cn, mc, reg, eps, method, tuple(messages))
    raise RuntimeError("full-order H-infinity synthesis failed: " + "; ".join(messages))
