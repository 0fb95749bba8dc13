"""Named layouts of the closed loop's flat arrays: the run statistics, the sensor-fault states, the settings vector,
the kernel's work buffer and the per-tick log. One module, so the kernel and the Python side read the same indices.

The cascade's own arrays (commands, memory, outputs) are laid out in :mod:`fahex_sitl.control.layout`; the plant's
state and parameters in :mod:`fahex_sitl.model.layout`.
"""

from __future__ import annotations

from ..control import layout as CL
from ..model import layout as L
from ..model.layout import N_MEAS

# ---- run statistics (``ClosedLoop.stats``), accumulated over every call -------------------------------------------
ST_SAT_TICKS = 0     # control ticks with a working rotor at a bound
ST_MAX_TILT = 1      # largest tilt of the body z axis from the vertical (rad)
ST_SLACK_STEPS = 2   # physics steps with a slack cable (payload attached)
ST_TOUCHDOWN = 3     # fastest touchdown (m/s)
ST_ON_GROUND = 4     # 1 if the last physics step ended on the ground
ST_DIVERGED = 5      # 1 once the state went non-finite or ran away (the kernel then stops)
N_STATS = 6

# ---- sensor faults (``ClosedLoop.faults``): one entry per measurement group, 3 components each ---------------------
SENSOR_GROUPS = ("position", "velocity", "attitude", "rates")
FAULT_OK = 0.0        # healthy
FAULT_STUCK = 1.0     # frozen at the last healthy value
FAULT_GARBAGE = 2.0   # uniform nonsense on [-10, 10) (:func:`fahex_sitl.sim.kernel.garbage_value`)
FAULT_STUCK_XY = 3.0  # x and y frozen, z healthy (a lost GPS: the altitude still comes from the barometer)
FAULT_MODES = {"ok": FAULT_OK, "stuck": FAULT_STUCK, "garbage": FAULT_GARBAGE, "stuck_xy": FAULT_STUCK_XY}
N_FAULTS = len(SENSOR_GROUPS)

# ---- settings vector: the scalars of a run, fixed between configuration changes -----------------------------------
K_H = 0              # physics step (s)
K_STEPS = 1          # physics steps per control tick
K_MASS = 2           # mass the cascade assumes (kg)
K_G = 3              # gravity (m/s^2)
K_GAMMA = 4          # allocation: weight of the wrench error against the rotor-thrust regularisation
K_MAX_ITER = 5       # allocation: cap on active-set iterations
K_TURB_SIGMA = 6     # turbulence standard deviation (m/s; 0: none)
K_TURB_TC = 7        # turbulence correlation time (s)
N_SETTINGS = 8

# ---- work buffer: the kernel's per-tick arrays, as slices of one float array ---------------------------------------
W_MEAS = 0                   # measurement seen by the cascade (after the faults)
W_HELD = W_MEAS + N_MEAS     # last healthy measurement (what a stuck group repeats)
W_OUT = W_HELD + N_MEAS      # cascade outputs (``control.layout.O_*``)
W_DIST = W_OUT + CL.N_OUT    # disturbance + wind vector of the physics step (``model.layout.N_DIST``)
W_GUST = W_DIST + L.N_DIST   # gust velocity of the tick (NED, m/s)
W_CASCADE = W_GUST + 3       # the cascade's scratch (``control.layout.X_*``)
N_CASCADE_SCRATCH = CL.N_SCRATCH
N_WORK = W_CASCADE + N_CASCADE_SCRATCH

# ---- per-tick log (one row per control tick) -----------------------------------------------------------------------
LOG_COLUMNS = (
    ("t", 1), ("pos", 3), ("vel", 3), ("euler", 3), ("omega_b", 3), ("ref_pos", 3), ("ref_yaw", 1),
    ("att_ref", 2), ("wrench_cmd", 6), ("wrench", 6), ("rotor_speed", 6), ("n_sat", 1), ("tension", 1),
    ("dist_force", 3), ("dist_torque", 3), ("wind", 3), ("cable_q", 3), ("meas", N_MEAS), ("guidance_raw", 4),
)


def _log_index() -> tuple[dict[str, slice], int]:
    index, o = {}, 0
    for name, width in LOG_COLUMNS:
        index[name] = slice(o, o + width)
        o += width
    return index, o


LOG_INDEX, N_LOG = _log_index()

#: Kinds of a scheduled disturbance (``ClosedLoop.add_disturbance``): a force (NED, N) or a torque (body, N m).
DIST_FORCE, DIST_TORQUE = 0, 1
