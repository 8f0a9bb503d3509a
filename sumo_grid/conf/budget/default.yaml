# @package _global_
# Small enough that `python -m sumo_grid.run scenario=4lane` finishes in minutes on 2 cores.
rollout:
  episodes: 3
