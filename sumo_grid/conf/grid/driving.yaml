# The paper's driving settings (Chang et al. 2026, arXiv:2606.18537): d = 1, lr 1e-4, 100 epochs, batch 256,
# R_g 1024x4, R_s 64x4, q 128x2, lambda_1 = 0.05, lambda_2 = 0.1.
# Early stopping on a 10% held-out split (patience 10) guards real recordings.
defaults:
  - base_grid
  - _self_

embedding_dim: 1
general: {hidden: 1024, depth: 4}
specific: {hidden: 64, depth: 4}
embedding_net: {hidden: 128, depth: 2}
emphasis_weight: 0.05
embedding_weight: 0.1
centring_weight: 0.0
normalise_targets: false
lr: 1.0e-4
epochs: 100
batch_size: 256
val_fraction: 0.1
patience: 10
