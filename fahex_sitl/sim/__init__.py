"""The closed loop, apart from any SITL: the compiled tick (sensors → cascade → allocation → motors → physics)
and :class:`ClosedLoop`, which owns its arrays. Scenarios, Monte Carlo, campaigns, the μ cross-checks, the bench
and the SITL daemon all fly it.

``options``  :class:`EngineOptions`, and the home of the cascade's defaults (no compiled code)
``layout``   named layouts of the flat arrays (statistics, faults, settings, work buffer, log columns)
``ports``    the kernel's argument groups, named
``kernel``   :func:`run_ticks`, the compiled loop
``closed_loop``  :class:`ClosedLoop`

The names below are imported on first use, so that reading the options does not load numba.
"""

from __future__ import annotations

from typing import Any

__all__ = ["ClosedLoop", "EngineOptions", "run_ticks", "garbage_value", "LOG_COLUMNS", "DIST_FORCE", "DIST_TORQUE"]

_HOMES = {"ClosedLoop": "closed_loop", "EngineOptions": "options", "run_ticks": "kernel", "garbage_value": "kernel",
          "LOG_COLUMNS": "layout", "DIST_FORCE": "layout", "DIST_TORQUE": "layout"}


def __getattr__(name: str) -> Any:
    if name in _HOMES:
        import importlib

        return getattr(importlib.import_module(f".{_HOMES[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
