# The driving preset with the three changes of synthetic_recommended (centring penalty,
# target standardisation, tanh). NOT yet measured on driving recordings: the evidence is
# the synthetic basis task and the discrete-action check (README, "## GRID"). Compare it
# with `driving` on the recordings before relying on it.
defaults:
  - driving
  - _self_

centring_weight: 1.0
normalise_targets: true
activation: tanh
