# Rotor 3 fails while hovering at 8 m; the scenario runner keeps the cascade flying (no landing logic here,
# that is the SITL's job): the vehicle must stay upright and near its hover point on five rotors.
name: rotor_failure_hover
description: one of six rotors off in hover (the allocation gives up yaw first)
duration: 30.0
seed: 3
initial: {pos: [0.0, 0.0, -8.0], hover: true}
setpoints:
  - {t: 0.0, pos: [0.0, 0.0, -8.0]}
failures:
  - {t: 5.0, unit: motor, instance: 3, mode: "off"}
pass:
  end: [completed]
  max_tilt_deg: 10.0
  max_pos_error: 1.0
