"""Investigations with command lines of their own (``python -m sumo_grid.analysis.NAME``).

Each module is an experiment or a report over runs: it uses the library's public API and
nothing in the library imports it. The results they write live in ``docs/results/``.
"""
