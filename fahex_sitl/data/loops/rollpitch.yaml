# Roll/pitch stabilisation (paper Sect. 3.3, Eq. 15; Table 2 row 3).
# Controller: [phi_ref - phi, theta_ref - theta, p, q] -> [tau_phi, tau_theta].
name: rollpitch
description: roll and pitch angles and rates -> roll and pitch torques (Eq. 15)
states: [phi, theta, p, q]
inputs: [tau_phi, tau_theta]
outputs: [phi, theta]
rates: [p, q]
We:                                 # (s/2 + 0.6 pi) / (s + 0.006 pi), each axis
  - {Ms: 2.0, wb: 1.8849555921538759, eps: 0.01}
  - {Ms: 2.0, wb: 1.8849555921538759, eps: 0.01}
Wu: [1.0, 1.0]
Wd: [0.1, 0.1]
Wn: 0.1
Wn_rate: 1.0                        # rate-measurement noise (not in Eq. 11): bounds the rate gain, see design/loops.py
controller: {order: 2, decoupled: true}   # one first-order controller per axis (roll, pitch): see design/loops.py split_axes
synthesis: {starts: 4, seed: 1}   # besides the reduced full-order start: 2 perturbations of it, 2 random points
limits: {low: [-0.42, -0.36], high: [0.42, 0.36]}  # N m, inside the hover torque limits (docs/vehicle.md §2)
# Sect. 4.3: nominal poles (with the 20 ms rotor lag too) at Re <= -0.65 and damping >= 0.7, hard constraints; and
# every vertex and 4 samples of the +-20 % box on m, I and the rotor time constants (multi-model) kept at Re <= -0.6
# and damping >= 0.68. The loop models lag all six rotors alike; unequal lags cost the cascade up to 0.08 of
# damping (measured at the worst vertex: 0.62 -> 0.54), so 0.68 here keeps the cascade in the paper's sector
# Re < -0.6, damping > 0.55 over the whole box, which `fahex-sitl analyze` certifies (docs/design.md)
poles: {min_decay: 0.65, min_damping: 0.7}
robust: {box: 0.2, samples: 4, seed: 0, poles: {min_decay: 0.6, min_damping: 0.68}}
