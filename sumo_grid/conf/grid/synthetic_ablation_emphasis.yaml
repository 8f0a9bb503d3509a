# Paper ablation (b): emphasis loss back, R_s still as large as R_g.
# Expected: cos x is split between R_g and the R_s.
defaults:
  - synthetic
  - _self_

# As large as R_g, whatever R_g is set to (relative interpolation: works as a Hydra
# group option too).
specific:
  hidden: ${..general.hidden}
  depth: ${..general.depth}
emphasis_weight: 0.05
