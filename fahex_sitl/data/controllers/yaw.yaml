# yaw controller written by 'fahex-sitl design'; do not edit by hand
format: fahex-sitl-controller
version: 1
loop: yaw
vehicle: {name: fahex-default, hash: 782368778a00c57a}
signals:
  inputs: [e_psi, r]
  outputs: [tau_psi]
limits:
  low: [-0.9]
  high: [0.9]
continuous:
  A:
  - [-0.0003773445549742295]
  B:
  - [-1.5645737026589799, 1.8214630607803923]
  C:
  - [-2.7450214094870344]
  D:
  - [0.9093013874368834, -1.0204055730880437]
discrete:
  dt: 0.002
  method: tustin
  A:
  - [0.9999992453111749]
  B:
  - [-0.0031291462245516704, 0.0036429247469229676]
  C:
  - [-2.7450203736685435]
  D:
  - [0.9135961741267883, -1.0254055262997706]
  antiwindup:
  - [-0.325660405080942]
design:
  order: 1
  full_order: 3
  gamma: 0.5850619049943621
  gamma_full: 0.6617121374694035
  gamma_joint_full: 0.7397964426051712
  criterion: max of the Eq. (12) channel H-infinity norms on P(s) of Eq. (11)
  channel_norms: {r->z1: 0.5850619049943621, d->z1: 0.05850588221133997, n->z1: 0.0585061904994362, r->z2: 0.4546506937184417,
    nv->z2: 0.5102027865440218}
  channel_norms_full: {r->z1: 0.6617121374694035, d->z1: 0.16145232036549245, n->z1: 0.06617121374694034, r->z2: 0.3898750032237801,
    nv->z2: 0.43046770457132283}
  peak_frequencies_rad_s: {r->z1: 9.824436201318811, d->z1: 0.02738404929884573, n->z1: 9.824436201318811, r->z2: .inf, nv->z2: .inf}
  closed_loop_poles:
  - [-8.095964947975649, -4.41070439586674]
  - [-8.095964947975649, 4.41070439586674]
  - [-0.843598919188717, 0.0]
  min_damping: 0.8781360546516154
  slowest_pole_real: -0.843598919188717
  margins:
  - {input: tau_psi, gain_margin_db: -27.40312435813687, phase_margin_deg: 71.65873103610943, crossover_rad_s: 2.0511104576012134}
  bandwidth_rad_s: 0.8718546497927907
  bandwidth_definition: '|S| rises through -3 dB (Fig. 9 top left)'
  bandwidth_full_rad_s: 1.0452370196164873
  bandwidth_t_rad_s: 0.8632695501049801
  seconds: 19.014846813000077
  starts: 5
  seed: 1
  decoupled: false
  axes:
    yaw:
      starts: 5
      gamma_best: 0.5836547648419477
      gamma_spread: 1.1595309933361897e-05
      starts_at_best: 5
      gamma_starts: [0.5836547648419477, 0.5836547648423782, 0.5836615324998401, 0.5836547648425339, 0.5836547745098407]
      seconds_starts: [1.185, 1.503, 8.727, 1.486, 2.343]
      iterations_starts: [30, 64, 136, 41, 145]
      seconds: 18.98465070600014
  refined_channels: [d->z1 x10]
  templates:
    We:
    - {Ms: 1.8, wb: 0.5026548245743669, eps: 0.001}
    Wu: [0.5]
    Wd: [0.5]
    Wn: 0.1
  antiwindup: observer form, discrete Riccati gain
