"""Control allocation: body wrench demand → rotor thrusts (paper Sect. 3.4, docs/vehicle.md §4).

Bounded weighted least squares with axis priorities, solved exactly by an active-set method in numba
(:mod:`.wls`, the tick path), with an OSQP backend for the same QP (:mod:`.osqp_backend`, the cross-check).
:func:`make_allocator` builds either for a vehicle. ``osqp`` is imported only when the OSQP backend is asked for.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from .defaults import DEFAULT_GAMMA, DEFAULT_MAX_ITER, DEFAULT_PRIORITY, SATURATION_TOL

#: Names of :mod:`.wls` exported here.
_WLS_NAMES = ("AllocationResult", "WlsAllocator", "WlsWorkspace", "make_workspace", "priority_weights", "wls_achieved",
              "wls_active_set")


if TYPE_CHECKING:  # pragma: no cover
    from .osqp_backend import OsqpAllocator
    from .wls import WlsAllocator
    from ..model.vehicle import VehicleConfig

__all__ = [
    "AllocationResult", "WlsAllocator", "OsqpAllocator", "WlsWorkspace", "make_allocator", "make_workspace",
    "wls_active_set", "wls_achieved", "priority_weights", "BACKENDS", "DEFAULT_PRIORITY", "DEFAULT_GAMMA",
    "DEFAULT_MAX_ITER", "SATURATION_TOL",
]

#: Names accepted by :func:`make_allocator`.
BACKENDS: tuple[str, ...] = ("active_set", "osqp")


def make_allocator(vehicle: "VehicleConfig", backend: str = "active_set", **weights: Any) -> WlsAllocator:
    """An allocator for ``vehicle`` (its effectiveness matrix, thrust bounds, mass/inertia scaling, hover start).

    Parameters
    ----------
    vehicle : VehicleConfig
    backend : {"active_set", "osqp"}
        ``"active_set"``: :class:`WlsAllocator` (exact, numba, the tick path); ``"osqp"``:
        :class:`~fahex_sitl.allocation.osqp_backend.OsqpAllocator` (the cross-check).
    **weights
        ``priority`` (6,) or ``wv`` (6,), ``wu``, ``gamma``, ``f_preferred`` ((6,) N or ``"previous"``), ``f_init``,
        ``max_iter``; for OSQP also ``settings`` (a mapping of OSQP settings). See :class:`WlsAllocator`.
    """
    if backend == "active_set":
        from .wls import WlsAllocator

        return WlsAllocator.from_vehicle(vehicle, **weights)
    if backend == "osqp":
        from .osqp_backend import OsqpAllocator

        return OsqpAllocator.from_vehicle(vehicle, **weights)
    raise ValueError(f"backend: expected one of {BACKENDS}, got {backend!r}")


def __getattr__(name: str) -> Any:
    if name in _WLS_NAMES:  # imported on first use, so that the defaults load no numba
        from . import wls

        return getattr(wls, name)
    if name == "OsqpAllocator":  # imported on first use, so the tick path never loads osqp
        from .osqp_backend import OsqpAllocator

        return OsqpAllocator
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
