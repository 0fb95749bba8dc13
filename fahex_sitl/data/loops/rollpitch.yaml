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
controller: {order: 2}
synthesis: {starts: 6, seed: 1}
limits: {low: [-0.42, -0.36], high: [0.42, 0.36]}  # N m, inside the hover torque limits (DESIGN.md §2)
