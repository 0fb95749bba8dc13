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
synthesis: {starts: 6, seed: 1}
limits: {low: [-0.9], high: [0.9]}  # N m, inside the hover yaw limit 1.01 N m
