"""Shipped networks and their plain-XML sources; installed as ``sumo_grid.networks``."""
