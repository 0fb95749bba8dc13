"""Moved to :mod:`fahex_sitl.sitl.autopilot.manual`."""

from .autopilot.manual import *  # noqa: F401,F403
