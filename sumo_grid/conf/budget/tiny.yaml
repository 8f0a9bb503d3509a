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
  train_reward:
    lane_preference: 1.0
  eval_episodes: 2
record:
  episodes: 2
  episodes_per_shard: 1
  duration: 5
evaluate:
  episodes: 1
  highway_episodes: 1
  duration: 3
  n_envs: 1
