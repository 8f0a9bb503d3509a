# synthetic_recommended with a 10x faster learning rate for the small R_s (1e-2; R_g,
# q and the embeddings keep 1e-3). At the paper's full width it lifted the two weakest
# seeds' r2_general from 0.971 / 0.979 to 0.992 / 0.993 (README, "## GRID").
defaults:
  - synthetic_recommended
  - _self_

lr_specific: 1.0e-2
