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

from sumo_grid.rl.trajectory import RolloutBatch


class HeadwayShaping:
    """The relabelling hook ``rewards - coef * headway_penalty(next_obs)``."""

    def __init__(self, scenario, coef: float, min_headway: float) -> None:
        if coef < 0 or min_headway <= 0:
            raise ValueError(f"headway shaping needs coef >= 0 and min_headway > 0 s, got "
                             f"{coef} and {min_headway}")
        features = list(scenario.observation.features)
        missing = [f for f in ("presence", "x", "y", "vx") if f not in features]
        if missing:
            raise ValueError(f"headway shaping reads presence, x, y and vx from the "
                             f"observation; the scenario's observation lacks {missing}")
        self.coef, self.min_headway = float(coef), float(min_headway)
        self._col = {f: features.index(f) for f in ("presence", "x", "y", "vx")}
        self._range = scenario.feature_ranges()
        self._normalized = bool(scenario.observation.normalize)
        self._half_lane = 0.5 * float(scenario.network.lane_width)
        self._length = float(scenario.population.vtype.length)

    def metres(self, obs: np.ndarray, feature: str) -> np.ndarray:
        """Column ``feature`` of observation rows, un-normalised to metres (m/s)."""
        v = obs[..., self._col[feature]].astype(np.float64)
        if not self._normalized:
            return v
        lo, hi = self._range[feature]
        return (v + 1.0) * 0.5 * (hi - lo) + lo

    def headway(self, obs: np.ndarray) -> np.ndarray:
        """Time headway (s) to the leader in the ego's lane for each observation (T, V, F);
        +inf where no leader is seen."""
        present = obs[:, 1:, self._col["presence"]] > 0.5
        dx, dy = self.metres(obs[:, 1:], "x"), self.metres(obs[:, 1:], "y")
        speed = np.maximum(self.metres(obs[:, 0], "vx"), 1.0)
        ahead = present & (dx > 0) & (np.abs(dy) < self._half_lane)
        gap = np.where(ahead, dx - self._length, np.inf).min(axis=1)
        return np.maximum(gap, 0.0) / speed

    def penalty(self, obs: np.ndarray) -> np.ndarray:
        """``clip(1 - headway / min_headway, 0, 1)`` per observation."""
        return np.clip(1.0 - self.headway(obs) / self.min_headway, 0.0, 1.0)

    def __call__(self, learner: str, batch: RolloutBatch) -> np.ndarray:
        """The training reward minus the headway penalty after each step."""
        return batch.rewards - self.coef * self.penalty(batch.next_obs) * ~batch.terminated
