"""The bounded WLS allocation QP solved by OSQP: the cross-check backend of the active-set core (docs/vehicle.md §4).

Same problem, weights, bounds, rotor health and :class:`~fahex_sitl.allocation.wls.AllocationResult` as
:class:`~fahex_sitl.allocation.wls.WlsAllocator`; see :mod:`fahex_sitl.allocation.wls` for the formulation. Here the
stacked least-squares objective ``‖A f − b‖²`` is handed to OSQP (≥ 1.0) in its standard form, over ``x = [f; z]``::

    minimise ½ xᵀ P x + qᵀ x   subject to   [lb; 0] ≤ x ≤ [ub; 0],
    P = diag(2 AᵀA / s, 1),   q = [−2 Aᵀ b / s; 0],   s = max diag(AᵀA)

Scaling the objective by ``1/s`` changes nothing but OSQP's numerics. ``z`` is a dummy variable pinned at 0: it
keeps one constraint active at every optimum, because OSQP skips its polishing step when no bound is active (and
prints "Polishing not needed" from C, ignoring ``verbose``), which would leave an attainable demand at ADMM
accuracy: about ``cond(P) · eps ≈ 6e5 · 1e-12 ≈ 6e-7`` N with the default weights. With polishing on every solve
(reduced KKT system on the detected active set, 30 steps of iterative refinement) the thrusts agree with the
active-set core to ~1e-10 N. At OSQP's default tolerance (1e-3) the answer is off by up to ~1 N (docs/vehicle.md §6),
hence ``eps_abs = eps_rel = 1e-12``; warm starting is on. It is much slower than the numba core (~100 µs, hundreds
of ADMM iterations when rotors saturate) and allocates: it is for tests and offline checks, not the tick. Its
accuracy rests on ``cond(AᵀA)``, i.e. on the spread of ``W_v``: with priority steps 10× steeper than the defaults
(spread 1.5e4) polishing picks wrong active sets and answers drift by up to 0.25 N.
``osqp`` and ``scipy.sparse`` are imported only here.
"""

from __future__ import annotations

import numpy as np
import osqp
import scipy.sparse as sp

from .wls import DEFAULT_GAMMA, SATURATION_TOL, AllocationResult, WlsAllocator, wls_saturation

__all__ = ["OsqpAllocator", "OSQP_SETTINGS"]

#: Settings passed to ``osqp.OSQP.setup`` (OSQP 1.x names: ``polishing``, ``warm_starting``).
OSQP_SETTINGS: dict = dict(
    eps_abs=1e-12, eps_rel=1e-12, eps_prim_inf=1e-15, eps_dual_inf=1e-15, polishing=True, polish_refine_iter=30,
    warm_starting=True, max_iter=50000, verbose=False,
)


class OsqpAllocator(WlsAllocator):
    """Bounded WLS allocation by OSQP, with the interface of :class:`~fahex_sitl.allocation.wls.WlsAllocator`.

    Parameters are those of :class:`~fahex_sitl.allocation.wls.WlsAllocator` (``max_iter`` is unused here) plus
    ``settings``, a mapping that overrides :data:`OSQP_SETTINGS`.
    """

    def __init__(self, effectiveness: np.ndarray, f_min: float | np.ndarray, f_max: float | np.ndarray, *,
                 wv: np.ndarray, wu: float | np.ndarray = 1.0, gamma: float = DEFAULT_GAMMA,
                 f_preferred: np.ndarray | str | None = None, f_init: np.ndarray | None = None,
                 max_iter: int = 100, settings: dict | None = None):
        self._settings = {**OSQP_SETTINGS, **(settings or {})}
        self._solver: osqp.OSQP | None = None
        super().__init__(effectiveness, f_min, f_max, wv=wv, wu=wu, gamma=gamma, f_preferred=f_preferred,
                         f_init=f_init, max_iter=max_iter)

    # The solver depends on M (through P) and the bounds: rebuild it when they change (rare: rotor failures).
    def set_rotor_health(self, scale: np.ndarray | None = None, failed: np.ndarray | None = None) -> None:
        super().set_rotor_health(scale, failed)
        self._solver = None

    def reset(self) -> None:
        super().reset()
        self._solver = None

    def _stacked(self, v: np.ndarray, f_d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        sg = np.sqrt(self.gamma)
        a = np.vstack([sg * self.wv[:, None] * self.effectiveness, np.diag(self.wu)])
        b = np.concatenate([sg * self.wv * v, self.wu * f_d])
        return a, b

    def _setup(self, a: np.ndarray) -> None:
        ata = a.T @ a
        self._scale = float(np.max(np.diag(ata)))
        p_full = np.zeros((7, 7))
        p_full[:6, :6] = (2.0 / self._scale) * ata
        p_full[6, 6] = 1.0  # the pinned dummy z (see module docstring)
        rows, cols = np.triu_indices(7)  # dense upper triangle, every entry kept explicitly
        p = sp.csc_matrix((p_full[rows, cols], (rows, cols)), shape=(7, 7))
        self._solver = osqp.OSQP()
        self._solver.setup(P=p, q=np.zeros(7), A=sp.identity(7, format="csc"), l=np.append(self.lb, 0.0),
                           u=np.append(self.ub, 0.0), **self._settings)
        self._solver.warm_start(x=np.append(np.clip(self.f, self.lb, self.ub), 0.0), y=np.zeros(7))

    def allocate(self, v: np.ndarray) -> AllocationResult:
        """Rotor thrusts for the demanded body wrench ``v`` (6,) ``[F_x, F_y, F_z, τ_x, τ_y, τ_z]`` (N, N m, FRD)."""
        v = np.asarray(v, dtype=float)
        if v.shape != (6,):
            raise ValueError(f"v: expected a (6,) wrench, got shape {v.shape}")
        if not np.all(np.isfinite(v)):  # refused, as by the active-set core: keep the previous thrusts
            f_out = self.f.copy()
            return AllocationResult(f=f_out, achieved_wrench=self.effectiveness @ f_out,
                                    saturated_low=f_out <= self.lb + SATURATION_TOL,
                                    saturated_high=f_out >= self.ub - SATURATION_TOL, iterations=0, exact=False)
        f_d = self.f.copy() if self._prefer_previous else self.f_preferred
        a, b = self._stacked(v, f_d)
        if self._solver is None:
            self._setup(a)
        self._solver.update(q=np.append((-2.0 / self._scale) * (a.T @ b), 0.0))
        res = self._solver.solve(raise_error=False)
        f = np.clip(np.array(res.x[:6], dtype=float), self.lb, self.ub)
        y = np.array(res.y[:6], dtype=float)
        exact = res.info.status_val == osqp.SolverStatus.OSQP_SOLVED and res.info.status_polish == 1
        if np.all(np.isfinite(f)):
            self.f[:] = f
        # OSQP's dual: y > 0 on an active upper bound, y < 0 on an active lower bound
        self.working_set[:] = np.where(y > 0.0, 1, np.where(y < 0.0, -1, 0))
        f_out = self.f.copy()
        low = np.empty(6, dtype=bool)
        high = np.empty(6, dtype=bool)
        wls_saturation(f_out, self.lb, self.ub, self.working_set, low, high)
        return AllocationResult(f=f_out, achieved_wrench=self.effectiveness @ f_out, saturated_low=low,
                                saturated_high=high, iterations=int(res.info.iter), exact=bool(exact))

    def kernel_args(self) -> tuple:  # pragma: no cover - the OSQP backend has no compiled kernel
        raise TypeError("OsqpAllocator has no numba kernel; use WlsAllocator on the tick path")
