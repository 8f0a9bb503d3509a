"""Rule-based reference drivers: what a demonstrator could reach on a scenario.

They read only the agent's own Kinematics observation (no simulator state), like a learnt
policy, and serve as yardsticks for the IPPO demonstrators
(``python -m sumo_grid.analysis.expert_bounds``):

- ``LaneKeeping`` moves to its preferred lane and stays there (the built-in
  ``lane_keeping``; the two below build on it).
- ``CarefulLaneKeeping`` moves to its preferred lane and stays there, FASTER while the time
  headway to its leader exceeds ``faster_above`` seconds and SLOWER below
  ``slower_below``: the fastest way to drive that never leaves the lane.
- ``Overtaking`` does the same, but when its headway falls below ``trigger`` it changes to
  an adjacent lane that is clear (no observed vehicle from ``behind`` metres back to
  ``ahead`` metres forward), and returns to its lane as soon as that lane is clear from
  ``return_behind`` back to ``return_ahead`` forward (20 m: a shorter gap than leaving).

Both are deterministic (``rng`` is ignored) and vectorised over the batch.
``EpsilonMix`` gives a driver the spread of a learner's checkpoints (random actions at a
stated share), and ``driver_team`` is the population ``record.demonstrators=drivers``
records.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sumo_grid.envs.common import Action, HeadwayReader
from sumo_grid.policies.protocol import Policy, Rng, sample_actions
from sumo_grid.scenario.model import Scenario


class LaneKeeping:
    """Move to ``preferred_lane`` (scenario numbering, 0 = rightmost), then hold it at
    the top of the speed ladder; the ego's lane is read from its observation row."""

    def __init__(self, preferred_lane: int | None, scenario: Scenario) -> None:
        features = scenario.observation.features
        if "y" not in features:
            raise ValueError("lane_keeping reads the ego's lane from the observation's y "
                             f"feature; the scenario observes only {features}")
        self.preferred = preferred_lane
        self.column = features.index("y")
        lo, hi = scenario.feature_ranges()["y"]
        self.lo, self.hi = lo, hi
        self.normalized = scenario.observation.normalize
        self.width = scenario.network.lane_width
        self.lanes = scenario.lanes

    def lanes_of(self, obs: np.ndarray) -> np.ndarray:
        """Ego lane of each row (scenario numbering): its y (common frame: leftmost lane
        centre at 0, y to the right) is un-normalised and rounded to a lane centre."""
        y = np.asarray(obs, dtype=np.float64)[:, 0, self.column]
        if self.normalized:
            y = self.lo + (y + 1.0) * (self.hi - self.lo) / 2.0
        from_left = np.clip(np.rint(y / self.width), 0, self.lanes - 1).astype(np.int64)
        return self.lanes - 1 - from_left

    def act(self, obs: np.ndarray, *, deterministic: bool = True, rng: Rng = None
            ) -> np.ndarray:
        """FASTER in the preferred lane (or with none), else one lane change towards it."""
        lanes = self.lanes_of(obs)
        out = np.full(len(obs), int(Action.FASTER), dtype=np.int64)
        if self.preferred is not None:
            out[lanes < self.preferred] = int(Action.LANE_LEFT)  # left = higher SUMO index
            out[lanes > self.preferred] = int(Action.LANE_RIGHT)
        return out


class CarefulLaneKeeping:
    """Hold ``preferred_lane``; FASTER above ``faster_above`` s of headway, SLOWER below
    ``slower_below`` s, IDLE between."""

    def __init__(self, preferred_lane: int | None, scenario: Scenario, *,
                 faster_above: float = 2.0, slower_below: float = 1.0) -> None:
        if not 0 < slower_below <= faster_above:
            raise ValueError(f"need 0 < slower_below <= faster_above, got {slower_below} and "
                             f"{faster_above}")
        self.keep = LaneKeeping(preferred_lane, scenario)
        self.reader = HeadwayReader(scenario)
        self.preferred = preferred_lane
        self.faster_above, self.slower_below = faster_above, slower_below

    def speed_actions(self, obs: np.ndarray) -> np.ndarray:
        """FASTER / IDLE / SLOWER by the headway to the leader in the ego's lane."""
        headway = self.reader.headway_s(obs)
        out = np.full(len(obs), int(Action.IDLE), dtype=np.int64)
        out[headway > self.faster_above] = int(Action.FASTER)
        out[headway < self.slower_below] = int(Action.SLOWER)
        return out

    def act(self, obs: np.ndarray, *, deterministic: bool = True, rng: Rng = None
            ) -> np.ndarray:
        """A lane change towards the preferred lane, else the speed action."""
        towards = self.keep.act(obs)
        out = self.speed_actions(obs)
        moving = towards != int(Action.FASTER)  # LaneKeeping's lane-change rows
        out[moving] = towards[moving]
        return out


class Overtaking(CarefulLaneKeeping):
    """``CarefulLaneKeeping`` that overtakes a slow leader through a clear adjacent lane."""

    def __init__(self, preferred_lane: int | None, scenario: Scenario, *,
                 trigger: float = 1.0, ahead: float = 30.0, behind: float = 8.0,
                 return_ahead: float | None = 20.0, return_behind: float | None = None,
                 faster_above: float = 2.0, slower_below: float = 1.0) -> None:
        super().__init__(preferred_lane, scenario, faster_above=faster_above,
                         slower_below=slower_below)
        self.trigger, self.ahead, self.behind = trigger, ahead, behind
        # The way back asks for a shorter gap ahead than leaving (None: the same): with
        # 30 m, as leaving, the drivers held their own lane only 0.58-0.71 of the time
        # (docs/results/expert_bounds.md); with 20 m, 0.72-0.79 at a crash rate of
        # 0.04-0.08 (100 episodes, SUMO).
        self.return_ahead = ahead if return_ahead is None else return_ahead
        self.return_behind = behind if return_behind is None else return_behind
        self.width = float(scenario.network.lane_width)
        self.lanes = scenario.lanes

    def clear(self, obs: np.ndarray, side: int, ahead: float | None = None,
              behind: float | None = None) -> np.ndarray:
        """Rows whose lane on ``side`` (+1: the driver's right, -1: left, in the common frame
        where y grows to the right) has no observed vehicle in [-behind, ahead] metres
        (default: the overtaking gap)."""
        ahead = self.ahead if ahead is None else ahead
        behind = self.behind if behind is None else behind
        present = obs[:, 1:, 0] > 0.5
        dx = self.reader.metres(obs[:, 1:], "x")
        dy = self.reader.metres(obs[:, 1:], "y")
        there = present & (np.abs(dy - side * self.width) < 0.5 * self.width)
        return ~np.any(there & (dx > -behind) & (dx < ahead), axis=1)

    def act(self, obs: np.ndarray, *, deterministic: bool = True, rng: Rng = None
            ) -> np.ndarray:
        """Return to the preferred lane when it is clear; overtake from it when blocked;
        else the speed action."""
        lane = self.keep.lanes_of(obs)
        out = self.speed_actions(obs)
        left_clear, right_clear = self.clear(obs, -1), self.clear(obs, +1)
        can_left = (lane < self.lanes - 1) & left_clear  # left = higher scenario index
        can_right = (lane > 0) & right_clear
        if self.preferred is None:
            in_lane = np.ones(len(obs), dtype=bool)
        else:
            below, above = lane < self.preferred, lane > self.preferred
            in_lane = ~below & ~above
            back = (self.return_ahead, self.return_behind)
            out[below & self.clear(obs, -1, *back)] = int(Action.LANE_LEFT)
            out[above & self.clear(obs, +1, *back)] = int(Action.LANE_RIGHT)
        # Only from the preferred lane: a driver already out of it waits for its way back.
        blocked = in_lane & (self.reader.headway_s(obs) < self.trigger)
        overtake_left = blocked & can_left
        overtake_right = blocked & ~can_left & can_right
        out[overtake_left] = int(Action.LANE_LEFT)
        out[overtake_right] = int(Action.LANE_RIGHT)
        return out


DEMONSTRATORS: tuple[str, ...] = ("ippo", "drivers")
"""Who the record stage records (``record.demonstrators``)."""


def records_drivers(cfg: Any) -> bool:
    """Whether the run records the rule-based drivers (``record.demonstrators=drivers``)."""
    return str(cfg.record.demonstrators) == "drivers"


def check_demonstrators(demonstrators: str, epsilons: list[float]) -> None:
    """Refuse an unknown ``record.demonstrators`` or ``record.epsilons`` outside [0, 1]
    (``ValueError`` naming the key, the value and the remedy)."""
    if demonstrators not in DEMONSTRATORS:
        raise ValueError(f"record.demonstrators={demonstrators}: not a population. Fix: use "
                         f"{' or '.join(DEMONSTRATORS)}")
    if demonstrators == "drivers":
        bad = [e for e in epsilons if not 0.0 <= float(e) <= 1.0]
        if not epsilons or bad:
            raise ValueError(f"record.epsilons={list(epsilons)}: need one or more shares of "
                             "random actions, each in [0, 1]. Fix: e.g. "
                             "record.epsilons=[1.0,0.5,0.25,0.1,0.05,0.0]")


class EpsilonMix:
    """``driver``'s action, or with probability ``epsilon`` a uniformly random one.

    Sampling goes through the protocol's one rule (``sample_actions``, one draw per row) on
    the probabilities ``(1 - epsilon) * onehot(driver's action) + epsilon / n_actions``;
    the most likely action (``deterministic=True``) is the driver's own."""

    def __init__(self, driver: Policy, epsilon: float) -> None:
        if not 0.0 <= epsilon <= 1.0:
            raise ValueError(f"epsilon must be in [0, 1], got {epsilon}")
        self.driver, self.epsilon = driver, float(epsilon)

    def act(self, obs: np.ndarray, *, deterministic: bool = True, rng: Rng = None
            ) -> np.ndarray:
        """The driver's action, mixed with uniform random ones when sampling."""
        chosen = self.driver.act(obs, deterministic=True)
        if deterministic:
            return chosen
        probs = np.full((len(obs), len(Action)), self.epsilon / len(Action))
        probs[np.arange(len(obs)), chosen] += 1.0 - self.epsilon
        return sample_actions(probs, deterministic=False, rng=rng)


def driver_team(scenario: Scenario, epsilon: float = 0.0) -> dict[str, Policy]:
    """The rule-based demonstrator population: one ``Overtaking`` driver per agent with
    that agent's preferred lane, mixed with random actions at ``epsilon``."""
    return {a.name: EpsilonMix(Overtaking(a.preferred_lane, scenario), epsilon)
            for a in scenario.population.agents}
