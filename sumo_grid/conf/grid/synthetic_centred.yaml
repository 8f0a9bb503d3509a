# The smallest change that fixes the split on most seeds: the paper's synthetic settings
# plus the centring penalty and target normalisation, ReLU kept. Reported beside the
# recommended configuration (which also switches to tanh) in the README.
defaults:
  - synthetic
  - _self_

centring_weight: 1.0
normalise_targets: true
