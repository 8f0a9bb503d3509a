# @package _global_
# The paper's study size (Chang et al. 2026, arXiv:2606.18537): 50 evaluation seeds.
rollout:
  episodes: 50
# IPPO at the paper's settings (n_steps 2048, batch 256, 10 epochs, ...), long enough for
# expert drivers; recordings from early exploratory to final checkpoints.
ippo:
  updates: 300
  checkpoints: [0, 1, 3, 10, 30, 100, 200, 300]
  eval_episodes: 50
record:
  episodes: 100
  episodes_per_shard: 10
