"""The allocation's default settings, in a module without numba so that option tables (``fahex_sitl.sim.options``)
can read them without loading the compiled code."""

from __future__ import annotations

__all__ = ["DEFAULT_PRIORITY", "DEFAULT_GAMMA", "DEFAULT_MAX_ITER", "SATURATION_TOL"]

#: Default axis priorities for ``[F_x, F_y, F_z, τ_x, τ_y, τ_z]`` (dimensionless, see :mod:`.wls`).
DEFAULT_PRIORITY: tuple[float, ...] = (100.0, 100.0, 300.0, 1000.0, 1000.0, 1.0)
#: Default weight ``γ`` of the wrench error against the preferred-thrust term.
DEFAULT_GAMMA: float = 1e9
#: Default cap on active-set iterations (least-squares solves) per call; 6 rotors need far fewer in practice.
DEFAULT_MAX_ITER: int = 100
#: A rotor thrust within this distance (N) of a bound is reported as saturated there.
SATURATION_TOL: float = 1e-9
