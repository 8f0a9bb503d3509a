# Paper ablation (b): emphasis loss back, R_s still as large as R_g.
# Expected: cos x is split between R_g and the R_s.
defaults:
  - synthetic
  - _self_

specific: {hidden: 1024, depth: 4}
emphasis_weight: 0.05
