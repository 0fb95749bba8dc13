"""Named index layout of the flat arrays used in the hot path (state, parameters, disturbances, diagnostics).

The integrator works on flat ``float64`` arrays so that the compiled step needs no Python objects; the slices are
named here, once, and used everywhere.
"""

from __future__ import annotations

# ---- state y (NED world, FRD body) -----------------------------------------------------------------------------
POS = slice(0, 3)        # pos_ned_m
VEL = slice(3, 6)        # vel_ned_m_s
QUAT = slice(6, 10)      # q_nb, scalar first, body -> NED
OMEGA = slice(10, 13)    # omega_b_rad_s (p, q, r)
ROTOR = slice(13, 19)    # rotor speeds (rad/s)
CABLE_Q = slice(19, 22)  # unit vector drone -> payload (NED)
CABLE_W = slice(22, 25)  # cable angular velocity omega_c = q x q_dot (NED, rad/s)
N_STATE = 25
N_VEHICLE_STATE = 19     # without the payload

# ---- disturbance vector d (held constant over one step) --------------------------------------------------------
D_FORCE = slice(0, 3)    # external force, NED (N)
D_TORQUE = slice(3, 6)   # external torque, body (N m)
D_WIND = slice(6, 9)     # wind velocity, NED (m/s)
N_DIST = 9

# ---- parameter vector p -----------------------------------------------------------------------------------------
P_MASS = 0
P_G = 1
P_IXX = 2
P_IYY = 3
P_IZZ = 4
P_KT = 5
P_WMIN = 6
P_WMAX = 7
P_TAU = 8                # 6 motor time constants: 8..13
P_EFF = 14               # 36 entries, M row-major (wrench per rotor thrust): 14..49
P_DRAG1 = 50
P_DRAG2 = 51
P_PAY_ON = 52
P_PAY_M = 53
P_L0 = 54                # winch: length at start (m)
P_L1 = 55                # winch: length at end (m)
P_LT0 = 56               # winch: start time (s)
P_LDUR = 57              # winch: duration (s); <= 0 means L = L1 throughout
P_ROTOR_MUL = 58         # 6 thrust multipliers (1 healthy, 0 failed): 58..63
P_GROUND_ON = 64
P_GROUND_Z = 65          # ground height in NED z (m), usually 0
N_PARAM = 66

# ---- diagnostics written by the step ------------------------------------------------------------------------------
DG_TENSION = 0           # cable tension at the start of the step (N); negative = slack
DG_IMPACT = 1            # downward speed at ground contact during this step (m/s), else 0
DG_ON_GROUND = 2         # 1 if resting on the ground after the step
N_DIAG = 3

# ---- input modes ---------------------------------------------------------------------------------------------------
MODE_ROTORS = 0          # u = six rotor speed commands (rad/s)
MODE_WRENCH = 1          # u = body wrench [F; tau] applied directly (rotors frozen), for linearisation / Sect. 4.1

# ---- measurement vector (the state estimate the cascade sees) -------------------------------------------------------
M_POS = 0                # pos_ned (3), m
M_VEL = 3                # vel_ned (3), m/s
M_EULER = 6              # roll, pitch, yaw (3), rad
M_OMEGA = 9              # omega_b (3), rad/s
N_MEAS = 12
#: Noise groups of the measurement (``SensorConfig``: one standard deviation each), in the order of the sensor model's
#: ``sigma`` and of the cascade's measurement groups (``fahex_sitl.sim.layout.SENSOR_GROUPS``).
SG_POS, SG_VEL, SG_ATT, SG_RATE = 0, 1, 2, 3
