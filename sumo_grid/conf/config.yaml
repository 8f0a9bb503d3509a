# Primary config of `python -m sumo_grid.run`. The schema lives in schema.py.
defaults:
  - run_schema
  - budget: default
  - _self_
