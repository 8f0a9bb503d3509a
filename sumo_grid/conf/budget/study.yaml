# @package _global_
# budget=study: budget=default with every budget axis at the rung the budget ladder
# chose (docs/results/budget_ladder.md): record.episodes=160,
# generalist.ppo.updates=640, finetune.ppo.updates=96, finetune.curve_every=32,
# baselines.airl.ppo.updates=512, baselines.airl.absorbing=True,
# record.expert_episodes=5120. The axes were climbed one at a time; the combination is
# not measured. Chosen rungs: recorded x16 (unconfirmed); generalist x4 (unconfirmed);
# finetune x16 (unconfirmed); finetune_same x16 (unconfirmed); airl x4 (confirmed;
# replaced by airl_absorbing); airl_absorbing x64 (unconfirmed); bc_demos x256
# (unconfirmed). The sizes not named here are budget=default's; its file says why.
rollout:
  episodes: 3
ippo:
  updates: 80
  n_steps: 512
  ent_coef: 0.03
  learning_rate: 0.001
  checkpoints:
  - 0
  - 1
  - 3
  - 10
  - 40
  - 80
  obs_scale:
  - 1.0
  - 5.0
  - 4.0
  - 10.0
  - 10.0
  eval_episodes: 20
record:
  episodes: 160
  episodes_per_shard: 5
  expert_episodes: 5120
generalist:
  ppo:
    updates: 640
baselines:
  airl:
    ppo:
      updates: 512
    absorbing: true
finetune:
  ppo:
    updates: 96
  wrong_updates: 10
  curve_every: 32
  curve_episodes: 3
evaluate:
  episodes: 20
grid:
  seeds:
  - 0
  - 1
  - 2
  overrides:
    general:
      hidden: 256
