"""Moved to :mod:`fahex_sitl.sitl.autopilot.orbit`."""

from .autopilot.orbit import *  # noqa: F401,F403
