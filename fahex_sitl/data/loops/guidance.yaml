# Guidance loop (paper Sect. 3.2, Eq. 14; Table 2 row 2). Lateral axes in the heading frame: lateral body forces and
# the roll/pitch references, the two ways a fully actuated vehicle accelerates sideways.
# Controller: [x_ref - x, y_ref - y, v_x, v_y] -> [F_x, F_y, phi_ref, theta_ref].
name: guidance
description: lateral position and velocity -> lateral forces and attitude references (Eq. 14)
states: [x, y, vx, vy]
inputs: [Fx, Fy, phi, theta]
outputs: [x, y]
rates: [vx, vy]
We:                                 # (s/1.8 + 0.2 pi) / (s + 0.0002 pi), each axis
  - {Ms: 1.8, wb: 0.6283185307179586, eps: 0.001}
  - {Ms: 1.8, wb: 0.6283185307179586, eps: 0.001}
Wu: [0.16666666666666666, 0.16666666666666666, 3.3333333333333335, 3.3333333333333335]  # 2/12 (F), 1/0.3 (angles)
Wd: [5.0, 5.0, 0.1, 0.1]
Wn: 0.6
Wn_rate: 0.5                        # rate-measurement noise (not in Eq. 11): bounds the rate gain, see design/loops.py
controller: {order: 2, decoupled: true}   # one first-order controller per axis (x, y): see design/loops.py split_axes
synthesis: {starts: 4, seed: 1}   # besides the reduced full-order start: 2 perturbations of it, 2 random points
limits: {low: [-1.1, -1.1, -0.5236, -0.5236], high: [1.1, 1.1, 0.5236, 0.5236]}  # N (inside the 1.19 N hover set), rad
# Sect. 4.3: nominal poles (with the 20 ms rotor lag too) at Re <= -0.65 and damping >= 0.7, hard constraints; and
# every vertex and 4 samples of the +-20 % box on m, I and the rotor time constants (multi-model) kept at Re <= -0.6
# and damping >= 0.68. The loop models lag all six rotors alike; unequal lags cost the cascade up to 0.08 of
# damping (measured at the worst vertex: 0.62 -> 0.54), so 0.68 here keeps the cascade in the paper's sector
# Re < -0.6, damping > 0.55 over the whole box, which `fahex-sitl analyze` certifies (docs/design.md)
poles: {min_decay: 0.65, min_damping: 0.7}
robust: {box: 0.2, samples: 4, seed: 0, poles: {min_decay: 0.6, min_damping: 0.68}}
