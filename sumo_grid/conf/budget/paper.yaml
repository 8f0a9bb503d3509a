# @package _global_
# The paper's study size (FACTS.md): 50 evaluation seeds.
rollout:
  episodes: 50
