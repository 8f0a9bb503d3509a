# @package _global_
# Smoke tests: the least that exercises every stage.
rollout:
  episodes: 1
  duration: 5
ippo:
  updates: 2
  n_steps: 16
  n_envs: 2
  batch_size: 16
  n_epochs: 1
  duration: 5
  checkpoints: [0, 1]
  eval_episodes: 2
record:
  episodes: 2
  episodes_per_shard: 1
  duration: 5
  expert_episodes: 2
evaluate:
  episodes: 1
  duration: 3
  n_envs: 1
# GRID: seconds. Two seeds of a small network for a few epochs, half the episodes held out.
grid:
  seeds: [0, 1]
  held_out: 0.5
  references: true
  overrides:
    epochs: 3
    patience: null
    val_fraction: 0.0
    general: {hidden: 32, depth: 2}
    specific: {hidden: 8, depth: 2}
    embedding_net: {hidden: 16, depth: 1}
# The study stages: a couple of updates each, a small BC/AIRL, one curve point per update.
generalist:
  ppo: {updates: 2}
  duration: 5
baselines:
  bc: {epochs: 3, batch_size: 64, patience: 2}
  airl: {ppo: {updates: 2}, hidden: [32, 32], disc_steps: 2, batch_size: 32}
  duration: 5
finetune:
  ppo: {updates: 2}
  wrong_updates: 1
  curve_every: 1
  curve_episodes: 1
