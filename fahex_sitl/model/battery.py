"""The flight battery: what the autopilot's battery telemetry and failsafe read.

Rotor power from momentum theory, ``P = f^{3/2} / (FM · √(2 ρ A))`` per rotor (ideal induced power over a figure of
merit), plus a constant avionics load. The open-circuit voltage falls linearly with the charge used, from
:data:`CELL_FULL_V` to :data:`CELL_EMPTY_V` per cell, and an internal resistance sags it under load. Good enough for
telemetry that moves and for the failsafe thresholds; not an electrochemical model.
"""

from __future__ import annotations

import math

__all__ = ["Battery", "CELL_FULL_V", "CELL_EMPTY_V", "CELL_CUTOFF_V", "AIR_DENSITY"]

CELL_FULL_V = 4.2      # V per cell, full charge (LiPo)
CELL_EMPTY_V = 3.5     # V per cell, open circuit at 0 % state of charge
CELL_CUTOFF_V = 3.0    # V per cell, the lowest voltage the current draw is computed at (deep discharge)
AIR_DENSITY = 1.225    # kg/m³, ISA sea level


class Battery:
    """A LiPo pack feeding six rotors and the avionics.

    Parameters
    ----------
    cells, capacity_mah, r_internal_ohm : pack
    rotor_radius_m, figure_of_merit, avionics_w : power model
    """

    def __init__(self, cells: int = 4, capacity_mah: float = 5000.0, r_internal_ohm: float = 0.03,
                 rotor_radius_m: float = 0.0635, figure_of_merit: float = 0.6, avionics_w: float = 4.0):
        self.cells = int(cells)
        self.capacity_mah = float(capacity_mah)
        self.r_internal = float(r_internal_ohm)
        self._k = 1.0 / (figure_of_merit * math.sqrt(2.0 * AIR_DENSITY * math.pi * rotor_radius_m ** 2))
        self.avionics_w = float(avionics_w)
        self.reset()

    def reset(self) -> None:
        self.consumed_mah = 0.0
        self.energy_j = 0.0
        self.current_a = self.avionics_w / (CELL_FULL_V * self.cells)

    @property
    def remaining(self) -> float:
        """State of charge, 0…1."""
        return max(0.0, 1.0 - self.consumed_mah / self.capacity_mah)

    def _open_circuit_v(self) -> float:
        return self.cells * (CELL_EMPTY_V + (CELL_FULL_V - CELL_EMPTY_V) * self.remaining)

    @property
    def voltage(self) -> float:
        """Terminal voltage (V) under the present load."""
        return max(0.0, self._open_circuit_v() - self.r_internal * self.current_a)

    def update(self, dt: float, rotor_thrust) -> None:
        """Draw for ``dt`` seconds (simulated) at the given rotor thrusts (N; a list is fastest: this runs at every
        autopilot update, where numpy costs more than the sum of six numbers)."""
        power = sum(f ** 1.5 for f in rotor_thrust if f > 0.0) * self._k + self.avionics_w
        v = max(self.cells * CELL_CUTOFF_V, self._open_circuit_v())
        self.current_a = power / v
        self.consumed_mah += self.current_a * dt / 3.6
        self.energy_j += power * dt
