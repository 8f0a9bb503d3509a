# The paper's synthetic basis-function settings, exactly (Chang et al. 2026,
# arXiv:2606.18537): d = 2, lr 1e-3, 100 epochs, batch 128, R_g 1024x4, R_s 4x2,
# q 128x2, lambda_1 = 0.05, lambda_2 = 0.1. Trains on every row for all 100 epochs
# (no held-out split), as the paper does. Measured figures: README, "## GRID".
defaults:
  - base_grid
  - _self_

embedding_dim: 2
general: {hidden: 1024, depth: 4}
specific: {hidden: 4, depth: 2}
embedding_net: {hidden: 128, depth: 2}
emphasis_weight: 0.05
embedding_weight: 0.1
centring_weight: 0.0
normalise_targets: false
lr: 1.0e-3
epochs: 100
batch_size: 128
val_fraction: 0.0
patience: null
