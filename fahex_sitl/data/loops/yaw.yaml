# Yaw stabilisation (paper Sect. 3.3, Eq. 15; Table 2 row 4). Designed apart from roll/pitch, as in the paper.
# Controller: [psi_ref - psi, r] -> tau_psi.
name: yaw
description: heading and yaw rate -> yaw torque (Eq. 15)
states: [psi, r]
inputs: [tau_psi]
outputs: [psi]
rates: [r]
We:                                 # (s/1.8 + 0.16 pi) / (s + 0.00016 pi)
  - {Ms: 1.8, wb: 0.5026548245743669, eps: 0.001}
Wu: [0.5]                           # 0.1/0.2
Wd: [0.5]
Wn: 0.1
Wn_rate: 1.0                        # rate-measurement noise (not in Eq. 11): bounds the rate gain, see design/loops.py
controller: {order: 1}
synthesis: {starts: 4, seed: 1}   # besides the reduced full-order start: 2 perturbations of it, 2 random points
limits: {low: [-0.9], high: [0.9]}  # N m, inside the hover yaw limit 1.01 N m
# Sect. 4.3: nominal poles (with the 20 ms rotor lag too) at Re <= -0.65 and damping >= 0.7, hard constraints; and
# every vertex and 4 samples of the +-20 % box on m, I and the rotor time constants (multi-model) kept at Re <= -0.6
# and damping >= 0.68. The loop models lag all six rotors alike; unequal lags cost the cascade up to 0.08 of
# damping (measured at the worst vertex: 0.62 -> 0.54), so 0.68 here keeps the cascade in the paper's sector
# Re < -0.6, damping > 0.55 over the whole box, which `fahex-sitl analyze` certifies (docs/design.md)
poles: {min_decay: 0.65, min_damping: 0.7}
robust: {box: 0.2, samples: 4, seed: 0, poles: {min_decay: 0.6, min_damping: 0.68}}
