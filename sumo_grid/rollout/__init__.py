"""Policies, the one episode runner, and the metrics every reported figure comes from.

- ``policy``: the ``Policy`` protocol and its one sampling rule, and the built-in
  idle/faster/random/lane_keeping policies (learned policies: ``sumo_grid.load_policy``);
- ``runner``: ``run_episodes`` over one environment or an ``EnvPool`` of workers, whose
  rows are the recording rows;
- ``metrics``: per vehicle-episode figures and their aggregates (the paper's definitions),
  the expert bar and the one ``mean ± s.e.`` formatter;
- ``evaluation``: the run's env spec (which options go to which simulator) and
  ``evaluate_teams``, the one way a stage evaluates;
- ``catalogue`` and ``both_simulators``: a run's policies, found through the method records,
  evaluated in every simulator (the evaluate stage).
"""

from sumo_grid.rollout.policy import (
    BUILTIN,
    Policy,
    SB3Policy,
    builtin,
    builtin_team,
    sample_actions,
)
from sumo_grid.rollout.runner import LocalPool, run_episodes

__all__ = ["BUILTIN", "LocalPool", "Policy", "SB3Policy", "builtin", "builtin_team",
           "run_episodes", "sample_actions"]
