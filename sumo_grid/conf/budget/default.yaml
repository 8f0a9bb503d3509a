# @package _global_
# Small enough that `python -m sumo_grid.run scenario=4lane` finishes in minutes on 2 cores.
rollout:
  episodes: 3
# IPPO for a few minutes on 2 cores (60 updates x 256 steps x n_envs). Departures from
# FACTS.md, all for the budget (measured on 4lane, seed 0; see the README):
# - n_steps 256 (not 2048): more updates from the same samples;
# - learning rate 1e-3 (not 3e-4) and ent_coef 0.01 (not 0.05): at 3e-4 the agents
#   preferring the middle lanes had not settled after 60 updates;
# - a TRAINING-only reward (train_reward): lane preference 1.0, high speed 0.3, collision
#   -1.0 instead of the scenario's 0.1 / 1.0 / -0.5. With the scenario's weights the
#   learners settle on "full speed, crash sooner or later" and the middle-lane agents drift
#   to the outer lanes; with a speed weight of 0.4 or more the same happens to agent_1.
#   Evaluation and recordings use the scenario's own reward, so the recorded rewards stay
#   GRID's ground truth; only the demonstrators' behaviour is shaped.
#   To train on the scenario's reward, set its weights back, e.g.
#   ippo.train_reward.lane_preference=0.1 ippo.train_reward.high_speed=1.0
#   ippo.train_reward.collision=-0.5 (budget=paper has no train_reward).
ippo:
  updates: 60
  n_steps: 256
  ent_coef: 0.01
  learning_rate: 1.0e-3
  checkpoints: [0, 1, 3, 10, 30, 60]
  train_reward:
    lane_preference: 1.0
    high_speed: 0.3
    collision: -1.0
  eval_episodes: 20
record:
  episodes: 10
  episodes_per_shard: 5
