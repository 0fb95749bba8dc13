"""Old home of the autopilot: the names others import from here, re-exported (:mod:`fahex_sitl.sitl.autopilot`)."""

from .autopilot import (  # noqa: F401
    FORCE_ARM_MAGIC, FORCE_ARM_QGC, LAND_DETECT_S, MANUAL_MODES, MODE_CODES, TAKEOFF_DETECT_M, ArmedChanged, Autopilot,
    CurrentItem, Event, FlightMode, HomeChanged, ItemReached, LandedChanged, ModeChanged, StatusText, Verdict,
    VehicleState, base_mode_flags, mode_from_custom_mode, mode_from_px4, px4_custom_mode,
)
