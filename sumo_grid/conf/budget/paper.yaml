# @package _global_
# The paper's study size (FACTS.md): 50 evaluation seeds.
rollout:
  episodes: 50
# IPPO at FACTS.md's settings (n_steps 2048, batch 256, 10 epochs, ...), long enough for
# expert drivers; recordings from early exploratory to final checkpoints.
ippo:
  updates: 300
  checkpoints: [0, 1, 3, 10, 30, 100, 200, 300]
  eval_episodes: 50
record:
  episodes: 100
  episodes_per_shard: 10
# GRID at the paper's sizes (R_g 1024x4, the presets' own), 3 seeds, with the paper's
# `driving` preset fitted beside the chosen one for comparison.
grid:
  seeds: [0, 1, 2]
  compare: [driving]
