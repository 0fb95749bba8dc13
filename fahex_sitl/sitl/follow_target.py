"""Moved to :mod:`fahex_sitl.sitl.autopilot.follow_target`."""

from .autopilot.follow_target import *  # noqa: F401,F403
