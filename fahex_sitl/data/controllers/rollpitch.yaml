# rollpitch controller written by 'fahex-sitl design'; do not edit by hand
format: fahex-sitl-controller
version: 1
loop: rollpitch
vehicle: {name: fahex-default, hash: 782368778a00c57a}
signals:
  inputs: [e_phi, e_theta, p, q]
  outputs: [tau_phi, tau_theta]
limits:
  low: [-0.42, -0.36]
  high: [0.42, 0.36]
continuous:
  A:
  - [-0.04144813276673879, 0.0]
  - [0.0, -0.043614842846603115]
  B:
  - [2.2566109230367073, 0.0, -0.9029627639524729, 0.0]
  - [0.0, 6.404037932467794, 0.0, -2.647468241680577]
  C:
  - [2.39715487098681, 0.0]
  - [0.0, 0.8555867324667841]
  D:
  - [0.7317486784462445, 0.0, -0.5340870818143686, 0.0]
  - [0.0, 0.753563918043242, 0.0, -0.5908371810378155]
discrete:
  dt: 0.002
  method: tustin
  A:
  - [0.9999171071702196, 0.0]
  - [0.0, 0.9999127741186498]
  B:
  - [0.004513034789208292, 0.0, -0.0018058506787662556, 0.0]
  - [0.0, 0.012807517267082728, 0.0, -0.005294705555610427]
  C:
  - [2.397055517511471, 0.0]
  - [0.0, 0.8555494178133786]
  D:
  - [0.7371579001101862, 0.0, -0.5362515336898083, 0.0]
  - [0.0, 0.7590428889680195, 0.0, -0.5931022209506647]
  antiwindup:
  - [0.3623603600147405, 0.0]
  - [0.0, 0.6597947910979733]
design:
  order: 2
  full_order: 6
  gamma: 0.7912727105837395
  gamma_full: 0.9590088467867259
  gamma_joint_full: 1.082833080517438
  criterion: max of the Eq. (12) channel H-infinity norms on P(s) of Eq. (11)
  channel_norms: {r->z1: 0.7912667041714325, d->z1: 0.07912597576330772, n->z1: 0.07912667041714326, r->z2: 0.7912727105837395,
    nv->z2: 0.5908371810378155}
  channel_norms_full: {r->z1: 0.9590088467867259, d->z1: 0.442819666266221, n->z1: 0.09590088467867258, r->z2: 0.9154893360550443,
    nv->z2: 0.298019509948181}
  peak_frequencies_rad_s: {r->z1: 2.6012752175486096, d->z1: 0.0, n->z1: 2.601275217548542, r->z2: 11.09870398604158, nv->z2: .inf}
  closed_loop_poles:
  - [-4.748444051464319, -3.85319973637]
  - [-4.748444051464319, 3.85319973637]
  - [-4.397303809279011, -3.5511164998273315]
  - [-4.397303809279011, 3.5511164998273315]
  - [-3.6096177062512327, 0.0]
  - [-3.539379538703519, 0.0]
  min_damping: 0.7765068952234647
  slowest_pole_real: -3.539379538703519
  margins:
  - {input: tau_phi, gain_margin_db: -17.062089255350116, phase_margin_deg: 66.72244256280345, crossover_rad_s: 3.1557405345908283}
  - {input: tau_theta, gain_margin_db: -16.89653491979904, phase_margin_deg: 66.86250461329388, crossover_rad_s: 3.017370659675078}
  bandwidth_rad_s: 1.9788483706013547
  bandwidth_definition: '|S| rises through -3 dB (Fig. 9 top left)'
  bandwidth_full_rad_s: 1.61500761151659
  bandwidth_t_rad_s: 3.483588147580281
  seconds: 28.71376106199932
  starts: 10
  seed: 1
  decoupled: true
  axes:
    rollpitch[phi]:
      starts: 5
      gamma_best: 0.7616835679842409
      gamma_spread: 6.326964746980237e-12
      starts_at_best: 5
      gamma_starts: [0.7616835679860311, 0.7616835679859488, 0.7616835679842409, 0.76168356798906, 0.761683567984679]
      seconds_starts: [1.881, 2.348, 1.525, 1.528, 1.297]
      iterations_starts: [47, 44, 46, 51, 46]
      seconds: 15.087040481999793
    rollpitch[theta]:
      starts: 5
      gamma_best: 0.7909887640903555
      gamma_spread: 6.052412782057774e-07
      starts_at_best: 5
      gamma_starts: [0.7909892428294061, 0.7909887641459042, 0.7909887641393536, 0.7909887640903555, 0.7909887641443267]
      seconds_starts: [1.472, 1.373, 1.267, 3.057, 1.47]
      iterations_starts: [47, 41, 35, 82, 40]
      seconds: 13.56456978299957
  refined_channels: [d->z1 x10, d->z1 x10]
  templates:
    We:
    - {Ms: 2.0, wb: 1.8849555921538759, eps: 0.01}
    - {Ms: 2.0, wb: 1.8849555921538759, eps: 0.01}
    Wu: [1.0, 1.0]
    Wd: [0.1, 0.1]
    Wn: 0.1
  antiwindup: observer form, discrete Riccati gain
