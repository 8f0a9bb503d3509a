# @package _global_
# The default run's sizes (`make run`): about 38 minutes on 2 quiet cores, the generalist
# stage most of it (docs/results/benchmark.md).
rollout:
  episodes: 3
# IPPO for a few minutes on 2 cores (80 updates x 512 steps x n_envs). Departures from
# the paper's IPPO settings, all for the budget (measured on 4lane; docs/notes/ippo_training.md):
# - n_steps 512 (not 2048): more updates from the same samples;
# - learning rate 1e-3 (not 3e-4): at 3e-4 the agents preferring the middle lanes had not
#   settled after 60 updates;
# - ent_coef 0.03 (not 0.05): at 0.01 one middle-lane agent of every training seed tried
#   (0 and 1) settled on driving fast and crashing (crash rate 0.80-0.96 over 100 episodes);
#   at 0.03 every agent of seeds 0, 1 and 2 keeps its lane (0.90-0.96) and crashes in at
#   most 0.20 of its episodes;
# - obs_scale [1, 5, 4, 10, 10]: the policy multiplies the observation's columns
#   (presence, x, y, vx, vy) by these before its networks, so that a leader 30 m ahead
#   closing at 3 m/s reads 0.75 / -0.4 instead of 0.15 / -0.04. The environment's
#   observation, checkpoints and recordings stay raw. Unscaled, no training reward tried
#   (13 runs) gave agents that are both fast and safe in their own lane;
# - no reward of its own: the stage trains on the scenario's <reward>, the one the
#   recordings carry and every table judges (4lane's: lane preference 1.0, high speed 1.0,
#   collision -7, headway -3 below 1.5 s; docs/notes/one_reward.md). For another reward,
#   edit or copy the scenario (e.g. scenario=4lane_paper, the paper's coefficients, or
#   scenario=path/to/mine.xml).
ippo:
  updates: 80
  n_steps: 512
  ent_coef: 0.03
  learning_rate: 1.0e-3
  checkpoints: [0, 1, 3, 10, 40, 80]
  obs_scale: [1.0, 5.0, 4.0, 10.0, 10.0]
  eval_episodes: 20
record:
  episodes: 10
  episodes_per_shard: 5
  expert_episodes: 20
# The study stages: 160 generalist updates and 8 AIRL generator updates of 512 lockstep
# steps x n_envs; BC on 20 expert episodes (paper: 1000) for up to 500 epochs with early
# stopping; fine-tuning 6 updates of 512 steps x n_envs each (far below budget=paper),
# curve points every 2 updates on 3 fixed seeds; a Wrong Specialist trained here (only
# when the IPPO agent of that lane misses the expert bar) gets 10.
# 160 generalist updates (GRID and each control; was 20): the smallest measured rung at
# which the oracle, PPO on the true general reward, returns at least 0.9 of the
# overtaker's on the benchmark (4lane_paper, the drivers recorded, SUMO, seed 0, 20
# evaluation seeds, greedy: 20 updates 0.64, 40 0.78, 80 0.88, 160 1.05;
# docs/results/oracle_curve_4lane_paper.md), so that "GRID reaches the oracle" means
# "GRID drives well". It costs the 15-minute default run its target (docs/results/benchmark.md).
generalist:
  ppo: {updates: 160}
baselines:
  airl: {ppo: {updates: 8}}
finetune:
  ppo: {updates: 6}
  wrong_updates: 10
  curve_every: 2
  curve_episodes: 3
# evaluate: every policy in both simulators on 20 seeds each (the same seeds in both, so
# the transfer matrix compares like with like), in both modes (greedy and sampled);
# budget=paper: 50.
evaluate:
  episodes: 20
# GRID on the recordings: 3 GRID seeds of the chosen preset with R_g 256x4 instead of the
# paper's 1024x4 (a quarter of the width, 1/16 of the matmul work per step), so that the
# stage stays near 1.5 min on 2 idle cores; the split figures at 256 are in
# docs/notes/grid-driving.md. budget=paper fits the preset's own width.
grid:
  seeds: [0, 1, 2]
  overrides:
    general: {hidden: 256}
