"""Hydra configuration of ``python -m sumo_grid.run``: the typed schema and its YAML groups."""
