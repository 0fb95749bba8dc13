"""Where a command may send the vehicle: the altitude envelope of its targets (docs/mavlink.md, "Commands").

Every altitude a command gives the vehicle (NAV_TAKEOFF, DO_REPOSITION, DO_ORBIT, DO_SET_HOME) must lie between
the ground and :data:`ALT_CEILING_M` above it, else the command is refused with the reason. The ground is flat at
the local origin's altitude (the ``--home`` altitude at start-up, :mod:`fahex_sitl.sitl.geo`), so the envelope does
not move when home does. The ceiling, 500 m, is the largest height the vehicle's own altitude parameters take
(``MIS_TAKEOFF_ALT`` and ``RTL_RETURN_ALT`` ≤ 500 m): no command reaches a height no parameter could. PX4 has no
such ceiling (only ``GF_MAX_VER_DIST``, 0 = off by default). Offboard position setpoints outside the envelope are
dropped (:meth:`~.facade.Autopilot.position_target`), and the point Follow target flies to is kept inside it.
"""

from __future__ import annotations

import math

__all__ = ["ALT_CEILING_M", "altitude_refusal", "outside", "clamp_z"]

#: Highest altitude target, m above the ground (module docstring).
ALT_CEILING_M = 500.0


def altitude_refusal(what: str, alt_amsl_m: float, ground_amsl_m: float) -> str | None:
    """Why an altitude target (AMSL, m) is outside the envelope, or None. ``what`` starts the reason (a STATUSTEXT:
    kept within its 50 characters)."""
    h = float(alt_amsl_m) - float(ground_amsl_m)
    if not math.isfinite(h):
        return f"{what}: altitude {alt_amsl_m} m invalid"
    if h > ALT_CEILING_M:
        return f"{what}: {h:.4g} m above ground > {ALT_CEILING_M:.0f} m ceiling"
    if h < 0.0:
        return f"{what}: {alt_amsl_m:.4g} m AMSL is below the ground"
    return None


def outside(z_ned_m: float) -> bool:
    """Whether a NED z (m, positive down from the ground at the origin) is below the ground or above the
    ceiling."""
    return not -ALT_CEILING_M <= float(z_ned_m) <= 0.0


def clamp_z(z_ned_m: float) -> float:
    """A NED z brought inside the envelope."""
    return min(max(float(z_ned_m), -ALT_CEILING_M), 0.0)
