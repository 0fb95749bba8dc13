"""The SITL's autopilot: the vehicle's behaviour, one module per role (:mod:`.facade` composes them into
:class:`Autopilot`).

Roles: :mod:`.commander` (modes, arming), :mod:`.setpoints` (the one writer of the closed loop's command vector),
:mod:`.land_detector`, :mod:`.nav_tasks`, :mod:`.mission` (the executor, flying the plan of the mission store),
:mod:`.offboard` (typed setpoints and attitude targets, and their flight math), :mod:`.failsafe`, :mod:`.guided`,
the task modes (:mod:`.flight_tasks`), and the local frame (:mod:`.geo`) and geofence (:mod:`.geofence`) they fly
in. Commands are typed method calls returning a verdict; what happened comes back as events.

Imports neither :mod:`fahex_sitl.sitl.vehicle` nor :mod:`fahex_sitl.sitl.process`: only what lies below the SITL
(the closed loop, the model, the control layouts, the mission store, PX4's mode numbers).
"""

from ...mavlink.px4_modes import (  # noqa: F401
    MANUAL_MODES, MODE_CODES, FlightMode, base_mode_flags, mode_from_custom_mode, mode_from_px4, px4_custom_mode,
)
from .commander import FORCE_ARM_MAGIC, FORCE_ARM_QGC  # noqa: F401
from .events import (  # noqa: F401
    ArmedChanged, CurrentItem, Event, HomeChanged, ItemReached, LandedChanged, ModeChanged, StatusText, Verdict,
    VehicleState,
)
from .facade import Autopilot  # noqa: F401
from .land_detector import LAND_DETECT_S, TAKEOFF_DETECT_M  # noqa: F401
from .offboard import PositionSetpoint  # noqa: F401

__all__ = [
    "FlightMode", "MODE_CODES", "MANUAL_MODES", "px4_custom_mode", "mode_from_px4", "mode_from_custom_mode",
    "base_mode_flags", "Verdict", "StatusText", "ItemReached", "CurrentItem", "ModeChanged", "ArmedChanged",
    "HomeChanged", "LandedChanged", "Event", "VehicleState", "Autopilot", "PositionSetpoint",
    "TAKEOFF_DETECT_M", "LAND_DETECT_S", "FORCE_ARM_MAGIC", "FORCE_ARM_QGC",
]
