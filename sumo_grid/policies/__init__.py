"""Policies: the protocol every rollout uses and its one sampling rule (``protocol``), the
built-in references (``builtin``) and rule-based drivers (``drivers``), the policy folder
on disk (``folder``: ``save_policy``, ``load_policy``), and who drives which vehicle
(``team``: ``LearnerMap``, ``load_team``).

Policies sit below the trainers (``rl``) and the evaluation (``rollout``), which both use
them; they import neither.
"""

from sumo_grid.policies.builtin import (
    BUILTIN,
    Constant,
    LaneKeeping,
    RandomPolicy,
    SB3Policy,
    builtin,
    builtin_team,
)
from sumo_grid.policies.protocol import Policy, Rng, sample_actions

__all__ = ["BUILTIN", "Constant", "LaneKeeping", "Policy", "RandomPolicy", "Rng", "SB3Policy",
           "builtin", "builtin_team", "sample_actions"]
