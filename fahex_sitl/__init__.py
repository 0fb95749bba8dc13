"""fahex_sitl: a MAVLink SITL autopilot for a fully actuated hexacopter with reduced-order structured H∞ control.

Method: Hachem, Roos & Miquel, "Application of Reduced-Order Robust Control to Multi-Rotor Stabilization and
Guidance". Conventions: NED world frame, FRD body frame, scalar-first quaternions rotating body to NED.
"""

__version__ = "0.1.0"
