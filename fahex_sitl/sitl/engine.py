"""Moved to :mod:`fahex_sitl.sim`; these names stay importable from here until the callers have moved."""

from ..sim.closed_loop import ClosedLoop  # noqa: F401
from ..sim.kernel import garbage_value, run_ticks  # noqa: F401
from ..sim.layout import DIST_FORCE, DIST_TORQUE, LOG_COLUMNS, N_LOG  # noqa: F401
from ..sim.options import EngineOptions  # noqa: F401
