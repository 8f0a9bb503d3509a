"""Runnable examples that put the environment in other libraries' trainers; each is a
module of the installed package (``python -m sumo_grid.examples.NAME --help``) and needs
its extra (``rllib_ppo``: ``sumo_grid[ray]``; ``torchrl_ppo``: ``sumo_grid[torchrl]``)."""
