"""Moved to :mod:`fahex_sitl.sitl.autopilot.flight_tasks`."""

from .autopilot.flight_tasks import *  # noqa: F401,F403
