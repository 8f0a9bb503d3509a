# Paper ablation (a): R_s as large as R_g and no emphasis loss. Expected: R_g collapses.
defaults:
  - synthetic
  - _self_

specific: {hidden: 1024, depth: 4}
emphasis_weight: 0.0
