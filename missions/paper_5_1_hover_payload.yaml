# Paper Sect. 5.1 (Figs. 12-13): hover while a cable-suspended payload (0.05 kg) pays out from 0.1 to 3 m, with step
# disturbances on the lateral dynamics and on the load angle. The first disturbances come while the cable is at its
# shortest (the highest pendulum frequency, the paper's worst case), the last ones at full length.
name: paper_5_1_hover_payload
description: hover with a cable payload paying out 0.1 -> 3 m; lateral force steps and load-angle kicks
duration: 80.0
seed: 1
# lateral force up to 1.15 N before banking: 97 % of the 1.19 N attainable in every direction at hover
cascade: {flat_limit: 1.15}
initial: {pos: [0.0, 0.0, -5.0], yaw_deg: 0.0, hover: true}
payload:
  attached: true
  winch: {length_start: 0.1, length_end: 3.0, t_start: 25.0, duration: 30.0}
setpoints:
  - {t: 0.0, pos: [0.0, 0.0, -5.0], yaw_deg: 0.0}
disturbances:
  # within the attainable lateral force (1.19 N in any direction at hover): rejected level
  - {kind: force, axis: y, value: 0.6, t_start: 5.0, duration: 4.0}
  - {kind: payload_kick, axis: x, value: 4.0, t_start: 11.0}
  # beyond it: the vehicle has to bank (Sect. 5.1, Fig. 13)
  - {kind: force, axis: x, value: -1.8, t_start: 15.0, duration: 4.0}
  - {kind: payload_kick, axis: y, value: 2.0, t_start: 40.0}
  - {kind: force, axis: y, value: -1.5, t_start: 57.0}
  - {kind: payload_kick, axis: x, value: 0.8, t_start: 70.0}
# pass thresholds, with margin above what the shipped controllers fly here (docs/campaigns.md has the current
# figures); the 3 m pendulum keeps swinging after a kick (nothing damps it but the drone), hence the 0.15 m band
recovery_band: 0.15
pass:
  end: [completed]
  max_pos_error: 0.8
  max_tilt_deg: 25.0
  min_tilt_deg: 3.0
  max_recovery_time: 10.0
