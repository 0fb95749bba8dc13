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
synthesis: {starts: 6, seed: 1}
limits: {low: [-6.5], high: [5.5]}  # N: up to about 2 g of lift, down to 0.16 m g
