"""The one episode runner, the metrics every reported figure comes from, and evaluation.

- the ``Policy`` protocol and the built-in policies, re-exported from
  ``sumo_grid.policies`` (learned policies: ``sumo_grid.load_policy``);
- ``runner``: ``run_episodes`` over one environment or an ``EnvPool`` of workers, whose
  rows are the recording rows;
- ``metrics``: per vehicle-episode figures and their aggregates (the paper's definitions),
  the expert bar and the one ``mean ± s.e.`` formatter;
- ``evaluation``: the run's env spec (which options go to which simulator) and
  ``evaluate_teams``, the one way a stage evaluates; ``modes``: its evaluation modes
  (greedy, sampled);
- ``catalogue`` and ``both_simulators``: a run's policies, found through the method records,
  evaluated in every simulator (the evaluate stage).
"""

from sumo_grid.policies import (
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
