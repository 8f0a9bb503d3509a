# Paper ablation (a): R_s as large as R_g and no emphasis loss. Expected: R_g collapses.
defaults:
  - synthetic
  - _self_

# As large as R_g, whatever R_g is set to (relative interpolation: works as a Hydra
# group option too).
specific:
  hidden: ${..general.hidden}
  depth: ${..general.depth}
emphasis_weight: 0.0
