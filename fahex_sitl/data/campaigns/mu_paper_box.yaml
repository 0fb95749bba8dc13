# Monte Carlo against mu (docs/design.md, "Monte Carlo against mu"): the paper's +-20 % box on m, I_xx, I_yy, I_zz
# and the six motor time constants (Eq. 17), 10,000 draws, and the box scaled to +-50 % (2.5 x, past the modal
# margin of about 1.03) with 1,000 draws. Each row: a 4 s nonlinear flight of hover_pulse.yaml with the drawn plant,
# and the linearised sector check (poles of the mu-analysis model for the same draw against Re s < -0.6, zeta > 0.55).
# Run: fahex-sitl campaign fahex_sitl/data/campaigns/mu_paper_box.yaml
name: mu_paper_box
description: the +-20 % box against the mu margins, and a box past the modal margin
draws: 10000
scenarios: [hover_pulse.yaml]
boxes:
  - {name: paper_20pct, spread: 0.2}
  - {name: past_margin_50pct, spread: 0.5, draws: 1000}
seeds: [0]
linear_check: true
mu_margins: true
sector: {sigma: 0.6, zeta_min: 0.55}
