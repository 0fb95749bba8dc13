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
  - [-0.0006022270482206484]
  B:
  - [-0.3617214744091404, 0.41850076776303535]
  C:
  - [-20.55849158859365]
  D:
  - [1.052588278357154, -1.1628834829289165]
discrete:
  dt: 0.002
  method: tustin
  A:
  - [0.9999987955466288]
  B:
  - [-0.0007234425131416315, 0.0008370010314614102]
  C:
  - [-20.5584792077214]
  D:
  - [1.0600247217677807, -1.1714872222613884]
  antiwindup:
  - [-0.04852712599310563]
design:
  order: 1
  full_order: 3
  gamma: 0.5814420030814925
  gamma_full: 0.6612216736292009
  gamma_joint_full: 0.7390614498323366
  criterion: max of the Eq. (12) channel H-infinity norms on P(s) of Eq. (11)
  channel_norms: {r->z1: 0.5814420030814925, d->z1: 0.0404881286463355, n->z1: 0.05814420030814925, r->z2: 0.526294139178577,
    nv->z2: 0.5814419919345762}
  channel_norms_full: {r->z1: 0.6612216736292009, d->z1: 0.1605940173371777, n->z1: 0.06612216736291981, r->z2: 0.30427267525273205,
    nv->z2: 0.30527314033851366}
  peak_frequencies_rad_s: {r->z1: 12.701246308738172, d->z1: 0.0, n->z1: 12.701246308738426, r->z2: .inf, nv->z2: 396.49571028194185}
  closed_loop_poles:
  - [-9.2801234338962, -7.697155148088615]
  - [-9.2801234338962, 7.697155148088615]
  - [-0.8541029874514141, 0.0]
  min_damping: 0.7696991477324711
  slowest_pole_real: -0.8541029874514141
  margins:
  - {input: tau_psi, gain_margin_db: -28.037805793165283, phase_margin_deg: 67.7972365193479, crossover_rad_s: 2.527919873921922}
  bandwidth_rad_s: 0.8737065217453212
  bandwidth_definition: '|S| rises through -3 dB (Fig. 9 top left)'
  bandwidth_full_rad_s: 1.0461276032220372
  bandwidth_t_rad_s: 0.8651673329178663
  seconds: 3.117585767000037
  starts: 6
  seed: 1
  refined_channels: [d->z1 x10]
  templates:
    We:
    - {Ms: 1.8, wb: 0.5026548245743669, eps: 0.001}
    Wu: [0.5]
    Wd: [0.5]
    Wn: 0.1
  antiwindup: observer form, discrete Riccati gain
