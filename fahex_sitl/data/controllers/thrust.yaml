# thrust controller written by 'fahex-sitl design'; do not edit by hand
format: fahex-sitl-controller
version: 1
loop: thrust
vehicle: {name: fahex-default, hash: 782368778a00c57a}
signals:
  inputs: [e_z, vz]
  outputs: [Fz]
limits:
  low: [-6.5]
  high: [5.5]
continuous:
  A:
  - [-0.0017945003527784127]
  B:
  - [6.828065290803992, -4.891034678690044]
  C:
  - [7.783419467849212]
  D:
  - [8.314351768343858, -8.439062611151622]
discrete:
  dt: 0.002
  method: tustin
  A:
  - [0.9999964110057349]
  B:
  - [0.013656106075720814, -0.009782051803484676]
  C:
  - [7.783405500525296]
  D:
  - [8.367497369286248, -8.477131517372998]
  antiwindup:
  - [0.12642450608208275]
design:
  order: 1
  full_order: 3
  gamma: 0.6751244716873992
  gamma_full: 0.8205494500697232
  gamma_joint_full: 1.0087415091673662
  criterion: max of the Eq. (12) channel H-infinity norms on P(s) of Eq. (11)
  channel_norms: {r->z1: 0.6751244705743755, d->z1: 0.06751239822432104, n->z1: 0.33756223528718776, r->z2: 0.6751244716873992,
    nv->z2: 0.6751250088921298}
  channel_norms_full: {r->z1: 0.8205494500697232, d->z1: 0.4534411467189206, n->z1: 0.4102747250348616, r->z2: 0.6568911270245817,
    nv->z2: 0.26912813069315245}
  peak_frequencies_rad_s: {r->z1: 5.720877892628112, d->z1: 0.0, n->z1: 5.720877892628112, r->z2: 17.692718212315338, nv->z2: .inf}
  closed_loop_poles:
  - [-5.58431713842576, -4.651582154930153]
  - [-5.58431713842576, 4.651582154930153]
  - [-1.5120403452459188, 0.0]
  min_damping: 0.7683576447870825
  slowest_pole_real: -1.5120403452459188
  margins:
  - {input: Fz, gain_margin_db: -20.893505802924864, phase_margin_deg: 66.8103519880039, crossover_rad_s: 2.5078844873733575}
  bandwidth_rad_s: 1.2896539301682102
  bandwidth_definition: '|S| rises through -3 dB (Fig. 9 top left)'
  bandwidth_full_rad_s: 1.149241314716527
  bandwidth_t_rad_s: 1.5722053437965828
  seconds: 35.07361053300065
  starts: 5
  seed: 1
  decoupled: false
  axes:
    thrust:
      starts: 5
      gamma_best: 0.6750940939176227
      gamma_spread: 8.4307071257722e-10
      starts_at_best: 4
      gamma_starts: [0.6750940939177003, 0.6750940944867747, 0.6750940944864278, .inf, 0.6750940939176227]
      seconds_starts: [1.386, 4.118, 2.422, 7.377, 1.912]
      iterations_starts: [37, 69, 51, 109, 65]
      seconds: 33.24983415099996
  refined_channels: [d->z1 x10]
  templates:
    We:
    - {Ms: 1.7, wb: 0.9424777960769379, eps: 0.0005}
    Wu: [0.08]
    Wd: [1.0]
    Wn: 0.5
  antiwindup: observer form, discrete Riccati gain
