"""The generalists' rewards: a general reward in place of the env's, one call per update.

The GRID generalist is PPO on the rescaled R_g alone (GRID paper, "Generalist"): one
policy shared by every controlled vehicle, which never sees the true rewards.
``GeneralRewardRelabel`` replaces the rollout's rewards with ``GeneralReward(s, a)`` (R_g
mapped onto the run's reward range, ``sumo_grid.grid.rescaling``) before advantages are
computed. It evaluates the model ONCE per update for all the learner's transitions (every
vehicle, every decision) in one batch, on the learner side; the environment workers never
load it. The ceiling and pooled controls use it with their own model folders.

``s`` is the flattened Kinematics observation the action was chosen from, ``a`` the
meta-action: exactly the (obs, action) columns of the recordings GRID was fitted on.

``TrueGeneralRelabel`` is the oracle control's: the ground-truth general reward of each
transition (the scenario's coefficients times the batch's reward components, summed over
the general components; ``sumo_grid.grid.true_general``), mapped onto the same range.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sumo_grid.rl.trajectory import RolloutBatch


class GeneralRewardRelabel:
    """Relabelling hook: rewards := GRID's rescaled R_g(obs, action), one call per batch.

    ``reward``: a ``sumo_grid.grid.GeneralReward`` (or anything with its call signature).
    ``calls`` and ``rows`` count the GRID evaluations, for tests and the stage's metrics.
    """

    def __init__(self, reward: Any) -> None:
        self.reward = reward
        self.calls = 0
        self.rows = 0

    def __call__(self, learner: str, batch: RolloutBatch) -> np.ndarray:
        states = np.asarray(batch.obs, dtype=np.float32).reshape(len(batch), -1)
        out = np.asarray(self.reward(states, np.asarray(batch.actions, dtype=np.int64)),
                         dtype=np.float64).reshape(-1)
        self.calls += 1
        self.rows += len(batch)
        return out

    def state_dict(self) -> dict[str, int]:
        """Counters kept across a resumed run."""
        return {"calls": self.calls, "rows": self.rows}

    def load_state_dict(self, state: dict[str, int]) -> None:
        """Restore ``state_dict``'s counters."""
        self.calls, self.rows = int(state["calls"]), int(state["rows"])


class TrueGeneralRelabel(GeneralRewardRelabel):
    """Relabelling hook: rewards := the true general reward of each transition, mapped
    onto the range. ``reward``: a ``sumo_grid.grid.true_general.TrueGeneralReward`` (or
    anything called with the batch's ``components``)."""

    def __call__(self, learner: str, batch: RolloutBatch) -> np.ndarray:
        out = np.asarray(self.reward(batch.components), dtype=np.float64).reshape(-1)
        self.calls += 1
        self.rows += len(batch)
        return out
