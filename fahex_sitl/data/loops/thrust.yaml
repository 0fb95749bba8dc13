# Thrust loop (paper Sect. 3.2, Eq. 13; Table 2 row 1). Vertical axis, NED (z down): F_z is the body-z force change
# from hover (negative = more lift). Controller: [z_ref - z, v_z] -> F_z.
name: thrust
description: altitude and climb rate -> vertical body force (Eq. 13)
states: [z, vz]
inputs: [Fz]
outputs: [z]
rates: [vz]
We:                                 # (s/1.7 + 0.3 pi) / (s + 0.00015 pi)
  - {Ms: 1.7, wb: 0.9424777960769379, eps: 0.0005}
Wu: [0.08]                          # 2/25
Wd: [1.0]
Wn: 0.5
Wn_rate: 1.0                        # rate-measurement noise (not in Eq. 11): bounds the rate gain, see design/loops.py
controller: {order: 1}
synthesis: {starts: 4, seed: 1}   # besides the reduced full-order start: 2 perturbations of it, 2 random points
limits: {low: [-6.5], high: [5.5]}  # N: up to about 2 g of lift, down to 0.16 m g
# Sect. 4.3: nominal poles (with the 20 ms rotor lag too) at Re <= -0.65 and damping >= 0.7, hard constraints; and
# every vertex and 4 samples of the +-20 % box on m, I and the rotor time constants (multi-model) kept at Re <= -0.6
# and damping >= 0.68. The loop models lag all six rotors alike; unequal lags cost the cascade up to 0.08 of
# damping (measured at the worst vertex: 0.62 -> 0.54), so 0.68 here keeps the cascade in the paper's sector
# Re < -0.6, damping > 0.55 over the whole box, which `fahex-sitl analyze` certifies (docs/design.md)
poles: {min_decay: 0.65, min_damping: 0.7}
robust: {box: 0.2, samples: 4, seed: 0, poles: {min_decay: 0.6, min_damping: 0.68}}
