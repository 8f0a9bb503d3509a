"""Training-only reward shaping for the demonstrators: keep a safe time headway.

Trained IPPO agents crash mostly by driving into their leader: in 66 crashes of a default
population (seed 0, 40 episodes) 47 were rear-ends with the leader 5-16 m ahead at the
decision, 35 of them on FASTER. The crash penalty arrives once, at the end, so PPO learns
slowly what led there. ``HeadwayShaping`` adds a dense signal: after every step, a penalty
that grows as the time headway to the leader in the agent's lane falls below
``min_headway`` seconds,

    penalty = coef * clip(1 - headway / min_headway, 0, 1),
    headway = (leader's x - ego x - vehicle length) / max(ego speed, 1 m/s),

read from the observation after the step (the leader: the nearest present vehicle ahead
whose lateral offset is under half a lane). It is a relabelling hook of the training loop
(``rl.training``), so it shapes only what the demonstrators learn from: evaluation and the
recordings keep the scenario's own reward, GRID's ground truth. A crash step (terminated)
gets no headway term; it has its collision reward.
"""

from __future__ import annotations

import numpy as np

from sumo_grid.envs.common import HeadwayReader
from sumo_grid.rl.trajectory import RolloutBatch


class HeadwayShaping(HeadwayReader):
    """The relabelling hook ``rewards - coef * headway_penalty(next_obs)``."""

    def __init__(self, scenario, coef: float, min_headway: float) -> None:
        if coef < 0 or min_headway <= 0:
            raise ValueError(f"headway shaping needs coef >= 0 and min_headway > 0 s, got "
                             f"{coef} and {min_headway}")
        super().__init__(scenario)
        self.coef, self.min_headway = float(coef), float(min_headway)

    def penalty(self, obs: np.ndarray) -> np.ndarray:
        """``clip(1 - headway / min_headway, 0, 1)`` per observation."""
        return np.clip(1.0 - self.headway(obs) / self.min_headway, 0.0, 1.0)

    def __call__(self, learner: str, batch: RolloutBatch) -> np.ndarray:
        """The training reward minus the headway penalty after each step."""
        return batch.rewards - self.coef * self.penalty(batch.next_obs) * ~batch.terminated
