"""Named index layout of the cascade's flat arrays: commands in, memory, and per-tick outputs."""

from __future__ import annotations

# ---- command vector (what the mission/offboard layer asks for) ----------------------------------------------------
C_POS = 0            # 0..2 target position NED (m)
C_YAW = 3            # target heading (rad)
C_VEL = 4            # 4..6 velocity command NED (m/s), used by axes in velocity mode
C_MODE_XY = 7        # 0 position, 1 velocity
C_MODE_Z = 8         # 0 position, 1 velocity
C_ATT_OVR = 9        # 1: roll/pitch held at C_ROLL/C_PITCH independently of the position loop
C_ROLL = 10          # rad
C_PITCH = 11         # rad
C_VMAX_H = 12        # m/s, horizontal speed limit of the reference
C_VMAX_UP = 13       # m/s
C_VMAX_DN = 14       # m/s
C_AMAX = 15          # m/s^2, acceleration limit of the reference
C_YAWRATE_MAX = 16   # rad/s
C_ARMED = 17         # 0: motors stopped, controllers reset
C_LATERAL = 18       # 0 force-first (level while the lateral force suffices), 1 paper (raw controller outputs)
C_FLAT_LIMIT = 19    # N, lateral force the force-first split may use (inside the attainable set)
C_MAX_TILT = 20      # rad
C_MODE_YAW = 21      # 0 heading, 1 yaw rate
C_YAWRATE = 22       # rad/s, used in yaw-rate mode
C_RESET_REF = 23     # 1: snap the reference to the measured state on the next tick (then cleared)
C_TILT_TC = 24       # s, time constant of the tilt the force-first split commands (0: none)
C_FLAT_SHARE = 25    # share of C_FLAT_LIMIT the force keeps in steady banking (the rest is transient headroom)
C_DIRECT = 26        # bit 1: body F_x, F_y from C_FORCE (roll/pitch from C_ROLL/C_PITCH with C_ATT_OVR); bit 2: F_z
C_FORCE = 27         # 27..29 body force FRD (N) of the direct axes (attitude offboard, manual Stabilized/Altitude)
N_CMD = 30

# ---- cascade memory --------------------------------------------------------------------------------------------------
S_REF_POS = 0        # 0..2 reference position NED (m)
S_REF_VEL = 3        # 3..5 reference velocity NED (m/s)
S_REF_YAW = 6
S_X = 8              # controller states: loop k at S_X + k * MAX_ORDER
MAX_ORDER = 10
N_LOOPS = 4
S_F = S_X + N_LOOPS * MAX_ORDER   # previous rotor thrusts (warm start), 6
S_TILT = S_F + 6     # 2: low-passed roll, pitch of the force-first split
N_CSTATE = S_TILT + 2

LOOP_THRUST, LOOP_GUIDANCE, LOOP_ROLLPITCH, LOOP_YAW = 0, 1, 2, 3

# ---- per-tick outputs ---------------------------------------------------------------------------------------------------
O_OMEGA = 0          # 0..5 rotor speed commands (rad/s)
O_F = 6              # 6..11 rotor thrusts (N)
O_WRENCH = 12        # 12..17 demanded body wrench
O_ACHIEVED = 18      # 18..23 achieved body wrench
O_ATT_REF = 24       # 24..25 roll, pitch actually commanded to the inner loop (rad)
O_REF_POS = 26       # 26..28
O_REF_YAW = 29
O_N_SAT = 30         # working rotors at a bound (a failed rotor is not counted)
O_ITER = 31          # allocation iterations
O_GUID = 32          # 32..35 raw guidance outputs Fx, Fy, phi, theta
N_OUT = 36

# ---- the cascade's scratch array (per-tick work, nothing kept between ticks) -----------------------------------------
X_THR_E = 0          # 0..1 thrust loop inputs (2 used of 4)
X_THR_U = 4          # thrust loop output
X_THR_US = 8         # thrust output as applied (anti-windup)
X_TMP = 12           # 12..23 controller state update
X_WRENCH = 24        # 24..29 demanded body wrench
X_ACH = 30           # 30..35 achieved body wrench
X_GUI_E = 36         # 36..39 guidance inputs (heading frame)
X_GUI_U = 40         # 40..43 raw guidance outputs
X_GUI_US = 44        # 44..47 guidance outputs as applied
X_RP_E = 48          # 48..51 roll/pitch loop inputs
X_RP_U = 52          # 52..53 roll/pitch torques (raw)
X_YAW_E = 54         # 54..55 yaw loop inputs
X_YAW_U = 56         # yaw torque (raw)
X_RP_US = 58         # 58..59 roll/pitch torques as applied
X_YAW_US = 60        # yaw torque as applied
N_SCRATCH = 64
