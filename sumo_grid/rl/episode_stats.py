"""Per-agent statistics of the episodes that finished during one training update, for
TensorBoard and the training summary.

``episode/return`` here is the RAW return: the sum of the environment's reward R_p the
learner collected (before any relabelling hook), not the evaluation's ``return``
(``rollout.metrics``: the general reward normalised to [0, 1] per step). Lane occupancy
follows ``rollout.metrics``' convention: the crash step counts in the last lane the car
was in, so the lane counts add up to the episode length."""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sumo_grid.envs.common import REWARD_COMPONENTS


@dataclass
class EpisodeStats:
    """One agent's finished episodes during an update."""

    returns: list[float] = field(default_factory=list)
    lengths: list[int] = field(default_factory=list)
    crashes: list[float] = field(default_factory=list)
    components: dict[str, float] = field(default_factory=lambda: defaultdict(float))
    lanes: dict[int, int] = field(default_factory=lambda: defaultdict(int))
    # the running episode
    ret: float = 0.0
    length: int = 0

    def step(self, reward: float, info: dict[str, Any], done: bool) -> None:
        """Count one transition; close the episode when ``done``."""
        self.ret += reward
        self.length += 1
        for k in REWARD_COMPONENTS:
            self.components[k] += info[f"rc_{k}"]
        self.lanes[int(info["lane"])] += 1
        if done:
            self.returns.append(self.ret)
            self.lengths.append(self.length)
            self.crashes.append(float(info["crashed"]))
            self.ret, self.length = 0.0, 0

    def scalars(self, lanes: int) -> dict[str, float]:
        """Per-episode means: return, length, crash rate, reward components, occupancy."""
        n = max(1, len(self.returns))
        steps = max(1, sum(self.lanes.values()))
        out = {"episode/return": float(np.mean(self.returns)) if self.returns else 0.0,
               "episode/length": float(np.mean(self.lengths)) if self.lengths else 0.0,
               "episode/crash_rate": float(np.mean(self.crashes)) if self.crashes else 0.0,
               "episode/count": float(len(self.returns))}
        out |= {f"reward/{k}": self.components[k] / n for k in REWARD_COMPONENTS}
        out |= {f"lane_occupancy/lane_{k}": self.lanes[k] / steps for k in range(lanes)}
        return out
