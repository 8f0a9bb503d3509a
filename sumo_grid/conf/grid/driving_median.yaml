# Recommended for driving recordings: the paper's driving settings plus target
# standardisation and a centring penalty on the MEDIAN of the agents' specific rewards
# (centring: median), ReLU kept. The mean-centred variant (driving_centred) moves the
# agents' average preference into R_g: a bonus in every lane someone prefers and none in
# the lane nobody does, which is the lane fine-tuning targets. The median is 0 wherever
# fewer than half of the agents prefer the state, so the bonus stays in R_s.
# Evidence: docs/notes/grid-driving.md.
defaults:
  - driving
  - _self_

centring_weight: 1.0
centring: median
normalise_targets: true
