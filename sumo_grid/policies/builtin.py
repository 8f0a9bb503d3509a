"""The built-in reference policies (idle, faster, random, lane keeping, crawler) and SB3's,
behind the ``Policy`` protocol (``policies.protocol``)."""

from __future__ import annotations

import numpy as np

from sumo_grid.envs.common import Action, HeadwayReader
from sumo_grid.policies.drivers import CarefulLaneKeeping, LaneKeeping, Overtaking
from sumo_grid.policies.protocol import Policy, Rng, sample_actions
from sumo_grid.scenario.model import Scenario

N_ACTIONS = len(Action)


class Constant:
    """Always the same meta-action (``idle``: keep lane and target speed; ``faster``)."""

    def __init__(self, action: int) -> None:
        self.action = int(action)

    def act(self, obs: np.ndarray, *, deterministic: bool = True, rng: Rng = None
            ) -> np.ndarray:
        """The constant action for every row (no draws)."""
        return np.full(len(obs), self.action, dtype=np.int64)


class RandomPolicy:
    """Uniformly random meta-actions, always sampled (``deterministic`` is ignored: a
    random reference that took its mode would be ``LANE_LEFT`` for ever)."""

    def act(self, obs: np.ndarray, *, deterministic: bool = True, rng: Rng = None
            ) -> np.ndarray:
        """One uniform draw per row, mapped onto the five actions."""
        probs = np.full((len(obs), N_ACTIONS), 1.0 / N_ACTIONS)
        return sample_actions(probs, deterministic=False, rng=rng)


class Crawler:
    """SLOWER until the ego drives at the scenario's lowest target speed, then IDLE: it
    never changes lane. A reference for a benchmark's sensitivity: a reward on which
    crawling scores like good driving measures survival, not driving. The ego's speed
    is read from its observation row (``vx``), as ``LaneKeeping`` reads its lane."""

    TOLERANCE = 0.5
    """m/s above the lowest target speed that count as at it (the speed controller
    settles on the target from above)."""

    def __init__(self, scenario: Scenario) -> None:
        self.reader = HeadwayReader(scenario)
        self.lowest = float(min(scenario.target_speeds))

    def act(self, obs: np.ndarray, *, deterministic: bool = True, rng: Rng = None
            ) -> np.ndarray:
        """SLOWER for rows faster than the lowest target speed, IDLE for the others."""
        speed = self.reader.metres(np.asarray(obs)[:, 0], "vx")
        out = np.full(len(obs), int(Action.IDLE), dtype=np.int64)
        out[speed > self.lowest + self.TOLERANCE] = int(Action.SLOWER)
        return out


class SB3Policy:
    """A live SB3 ``ActorCriticPolicy`` (e.g. mid-training) behind the ``Policy`` protocol;
    its observation scaling, if any, lives inside it. A saved policy folder loads with
    ``sumo_grid.load_policy`` instead."""

    def __init__(self, policy) -> None:
        self.policy = policy

    def probs(self, obs: np.ndarray) -> np.ndarray:
        """Action probabilities (N, n_actions)."""
        import torch

        with torch.no_grad():
            tensor = torch.as_tensor(np.asarray(obs, dtype=np.float32),
                                     device=self.policy.device)
            dist = self.policy.get_distribution(tensor)
            return dist.distribution.probs.cpu().numpy().astype(np.float64)

    def act(self, obs: np.ndarray, *, deterministic: bool = True, rng: Rng = None
            ) -> np.ndarray:
        """The mode, or one inverse-CDF draw per row."""
        return sample_actions(self.probs(obs), deterministic=deterministic, rng=rng)


BUILTIN: tuple[str, ...] = ("idle", "faster", "random", "lane_keeping", "crawler", "careful",
                             "overtaking")
"""Built-in policies by name; ``careful`` and ``overtaking`` are the rule-based drivers
of ``policies.drivers`` (``CarefulLaneKeeping``, ``Overtaking``) at their defaults,
``crawler`` slows to the lowest target speed and holds its lane (``Crawler``). None of
them takes a most likely action: each ignores ``deterministic``."""


def builtin(name: str, scenario: Scenario, preferred_lane: int | None = None) -> Policy:
    """A built-in policy by name; ``lane_keeping``, ``careful`` and ``overtaking`` keep
    ``preferred_lane``."""
    if name == "idle":
        return Constant(Action.IDLE)
    if name == "faster":
        return Constant(Action.FASTER)
    if name == "random":
        return RandomPolicy()
    if name == "lane_keeping":
        return LaneKeeping(preferred_lane, scenario)
    if name == "crawler":
        return Crawler(scenario)
    if name in ("careful", "overtaking"):
        return (CarefulLaneKeeping if name == "careful" else Overtaking)(preferred_lane,
                                                                          scenario)
    raise KeyError(f"unknown policy {name!r}; built-in policies: {', '.join(BUILTIN)}")


def builtin_team(name: str, scenario: Scenario) -> dict[str, Policy]:
    """The built-in policy ``name`` for every agent of ``scenario`` (lane_keeping: each
    agent keeps its own preferred lane)."""
    return {a.name: builtin(name, scenario, a.preferred_lane)
            for a in scenario.population.agents}
