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
  - [-0.0011121598483983487]
  B:
  - [6.344367265497117, -4.544624181844635]
  C:
  - [8.520994009383667]
  D:
  - [8.271067831956003, -8.4379118259706]
discrete:
  dt: 0.002
  method: tustin
  A:
  - [0.9999977756827769]
  B:
  - [0.012688720419108854, -0.009089238255003431]
  C:
  - [8.5209845326868]
  D:
  - [8.325128087294988, -8.476636498330972]
  antiwindup:
  - [0.11578378717805522]
design:
  order: 1
  full_order: 3
  gamma: 0.6751040732632999
  gamma_full: 0.8197187260703104
  gamma_joint_full: 1.0078305850032732
  criterion: max of the Eq. (12) channel H-infinity norms on P(s) of Eq. (11)
  channel_norms: {r->z1: 0.6751040624968797, d->z1: 0.041138148348525805, n->z1: 0.33755203124843985, r->z2: 0.6751040732632999,
    nv->z2: 0.6751040721510698}
  channel_norms_full: {r->z1: 0.8197187260703104, d->z1: 0.45251286544464336, n->z1: 0.4098593630351552, r->z2: 0.46534211049053575,
    nv->z2: 0.19045196496124486}
  peak_frequencies_rad_s: {r->z1: 5.785879397742452, d->z1: 0.0, n->z1: 5.785879397742452, r->z2: 16.581824077660176, nv->z2: 61.09096968971023}
  closed_loop_poles:
  - [-5.583344139132473, -4.7505499947255325]
  - [-5.583344139132473, 4.7505499947255325]
  - [-1.5115750592464805, 0.0]
  min_damping: 0.7616223477958133
  slowest_pole_real: -1.5115750592464805
  margins:
  - {input: Fz, gain_margin_db: -20.85269817819178, phase_margin_deg: 66.5490403452178, crossover_rad_s: 2.5301641124531056}
  bandwidth_rad_s: 1.2903009980837423
  bandwidth_definition: '|S| rises through -3 dB (Fig. 9 top left)'
  bandwidth_full_rad_s: 1.1502067735478212
  bandwidth_t_rad_s: 1.5712687288118454
  seconds: 4.720834847999868
  starts: 6
  seed: 1
  refined_channels: [d->z1 x10]
  templates:
    We:
    - {Ms: 1.7, wb: 0.9424777960769379, eps: 0.0005}
    Wu: [0.08]
    Wd: [1.0]
    Wn: 0.5
  antiwindup: observer form, discrete Riccati gain
