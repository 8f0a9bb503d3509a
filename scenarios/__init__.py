"""Shipped scenarios; installed as the data package ``sumo_grid.scenarios``."""
