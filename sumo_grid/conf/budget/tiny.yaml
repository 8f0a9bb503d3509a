# @package _global_
# Smoke tests: the least that exercises every stage.
rollout:
  episodes: 1
  duration: 5
