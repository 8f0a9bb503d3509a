# Recommended configuration for the synthetic basis task: the paper's settings and
# losses (synthetic.yaml) plus three changes, each measured (README, "## GRID"):
# - centring_weight 1.0: the agents' specific rewards at the same state are pushed to
#   average 0. This removes the freedom to move any f(s) (a slope, a residual, a
#   constant offset) between R_g and every R_s, which the paper's losses leave open.
# - normalise_targets: R_p standardised for training (the targets span about +-13).
# - activation tanh: the 4-unit ReLU R_s sometimes lost its units for good (an agent's
#   R_s stuck flat, reconstruction near 0.67); tanh units cannot die.
defaults:
  - synthetic
  - _self_

centring_weight: 1.0
normalise_targets: true
activation: tanh
