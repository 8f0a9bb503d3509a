# @package _global_
# The default study sized for the highway-env twin: within about an hour on 2 cores.
# Measured (2026-12-13, loaded 2-core machine, CPU time so the load matters less): the twin
# takes 8.6 decisions per CPU-second with 3 agents among 64 vehicles, SUMO 180 (random
# policy, seeded resets included); the default budget's ~107k decisions would take about
# 1.75 h of both cores in the twin. This preset halves the training stages (about 48k
# decisions, ~47 min) and keeps every stage's shape. Use: simulator=highway budget=twin.
defaults:
  - default
  - _self_
ippo:
  updates: 16
  checkpoints: [0, 1, 3, 8, 16]
record:
  episodes: 5
  expert_episodes: 10
generalist:
  ppo: {updates: 8}
baselines:
  airl: {ppo: {updates: 4}}
finetune:
  wrong_updates: 8
evaluate:
  episodes: 10
