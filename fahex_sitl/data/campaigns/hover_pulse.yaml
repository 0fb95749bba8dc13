# A short flight for campaigns: 4 s hovering at 5 m, a 0.1 s torque pulse of 0.05 N m about every axis at 0.5 s.
# Short on purpose: the Monte Carlo against mu (mu_paper_box.yaml) flies it 11,000 times.
name: hover_pulse
duration: 4.0
seed: 1
initial: {pos: [0, 0, -5]}
setpoints:
  - {t: 0.0, pos: [0, 0, -5]}
disturbances:
  - {kind: torque, axis: x, value: 0.05, t_start: 0.5, duration: 0.1}
  - {kind: torque, axis: y, value: 0.05, t_start: 0.5, duration: 0.1}
  - {kind: torque, axis: z, value: 0.05, t_start: 0.5, duration: 0.1}
recovery_band: 0.02
pass: {end: [completed], max_pos_error: 0.1}
