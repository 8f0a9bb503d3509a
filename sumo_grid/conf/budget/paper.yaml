# @package _global_
# The paper's study size (Chang et al. 2026, arXiv:2606.18537): 50 evaluation seeds.
rollout:
  episodes: 50
# IPPO at the paper's settings (the schema's defaults: n_steps 2048, batch 256, 10 epochs,
# learning rate 3e-4, ent_coef 0.05, gamma 0.95, MLP 64x64), long enough for expert
# drivers; recordings from early exploratory to final checkpoints.
# Observation and reward, as the paper has them and as every budget has them: the
# scenario's <observation> (4lane: the 5 nearest vehicles' presence, x, y, vx, vy,
# normalised to the scenario's ranges) reaches the networks unscaled (no obs_scale, unlike
# the default budget), and every stage trains on, records and judges the scenario's one
# <reward> (4lane: lane preference 1.0, high speed 1.0 between 20 and 30 m/s, collision -7,
# headway -3 below 1.5 s).
ippo:
  updates: 300
  checkpoints: [0, 1, 3, 10, 30, 100, 200, 300]
  eval_episodes: 50
record:
  episodes: 100
  episodes_per_shard: 10
  expert_episodes: 1000
# The study stages at the paper's settings (Chang et al. 2026: BC 500 epochs, batch 2048;
# AIRL and every PPO learner with the IPPO settings; 1000 expert demonstrations). The
# paper's fine-tuning step budget is not stated in the sources we have: 100 updates of
# 2048 steps x n_envs each (the same for all five) is our choice.
generalist:
  ppo: {updates: 300}
baselines:
  airl: {ppo: {updates: 300}}
finetune:
  ppo: {updates: 100}
  wrong_updates: 300
  curve_every: 10
  curve_episodes: 10
# evaluate: the paper's 50 seeds per policy, in both simulators.
evaluate:
  episodes: 50
# GRID at the paper's sizes (R_g 1024x4, the presets' own), 3 seeds, with the paper's
# `driving` preset fitted beside the chosen one for comparison.
grid:
  seeds: [0, 1, 2]
  compare: [driving]
