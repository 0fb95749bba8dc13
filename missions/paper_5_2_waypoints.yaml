# Paper Sect. 5.2 (Figs. 14-15): fly through waypoints while changing altitude, with force and torque disturbances on
# several axes and measurement noise on every measured state.
name: paper_5_2_waypoints
description: waypoints with altitude changes, force and torque disturbances, measurement noise
duration: 90.0
seed: 2
initial: {pos: [0.0, 0.0, -5.0], yaw_deg: 0.0, hover: true}
noise: {pos: 0.02, vel: 0.02, att: 0.002, rate: 0.005}
cascade: {max_speed_h: 2.0, max_speed_up: 1.0, max_speed_down: 0.8, max_accel: 1.0}
waypoints:
  - {pos: [10.0, 0.0, -8.0], hold: 3.0, acceptance: 0.3}
  - {pos: [10.0, 10.0, -6.0], yaw_deg: 90.0, hold: 3.0, acceptance: 0.3}
  - {pos: [0.0, 10.0, -10.0], yaw_deg: 180.0, hold: 3.0, acceptance: 0.3}
  - {pos: [0.0, 0.0, -5.0], yaw_deg: 0.0, hold: 10.0, acceptance: 0.3}
disturbances:
  - {kind: force, axis: y, value: 0.8, t_start: 8.0, duration: 3.0}
  - {kind: torque, axis: z, value: 0.2, t_start: 20.0, duration: 2.0}
  - {kind: force, axis: z, value: 2.0, t_start: 30.0, duration: 3.0}
  - {kind: torque, axis: x, value: 0.05, t_start: 42.0, duration: 1.0}
  - {kind: force, axis: x, value: -1.6, t_start: 55.0, duration: 3.0}
recovery_band: 0.15
metrics_after: 0.0
# pass thresholds, with margin above what the shipped controllers fly here and over a 200-draw Monte Carlo at
# +-20 % (docs/campaigns.md has the current figures)
pass:
  end: [completed]
  max_pos_error: 0.8
  rms_pos_error: 0.1
  max_tilt_deg: 30.0
  max_recovery_time: 6.0
