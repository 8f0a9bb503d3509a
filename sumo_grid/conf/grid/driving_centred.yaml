# The paper's driving settings plus the centring penalty and target standardisation,
# ReLU kept (the driving counterpart of synthetic_centred). Chosen over
# driving_recommended by measurement on a default 4lane SUMO recording
# (docs/notes/grid-driving.md): tanh there kept R_g + R_s from fitting the lane
# preference at all (held-out reconstruction 0.49 against 0.78 with ReLU at lane
# coefficient 1.0), and the 64-unit R_s has no dead-unit problem for tanh to solve.
defaults:
  - driving
  - _self_

centring_weight: 1.0
normalise_targets: true
