"""Built-in fixed policies: baselines for every comparison, in both simulators.

A policy maps (agent, observation, info, rng) to an action; it sees the ``info`` of the
previous step so that rules can use the agent's lane in scenario numbering.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from sumo_grid.envs.common import Action

Policy = Callable[[str, np.ndarray, dict[str, Any], np.random.Generator], int]


def idle(agent: str, obs: np.ndarray, info: dict[str, Any], rng: np.random.Generator) -> int:
    """Keep lane and target speed."""
    return int(Action.IDLE)


def faster(agent: str, obs: np.ndarray, info: dict[str, Any], rng: np.random.Generator) -> int:
    """Always accelerate to the top of the speed ladder."""
    return int(Action.FASTER)


def random(agent: str, obs: np.ndarray, info: dict[str, Any], rng: np.random.Generator) -> int:
    """Uniformly random meta-actions."""
    return int(rng.integers(len(Action)))


def lane_keeping(agent: str, obs: np.ndarray, info: dict[str, Any],
                 rng: np.random.Generator) -> int:
    """Move to the preferred lane (left = higher SUMO index), then hold it at top speed."""
    lane, preferred = info.get("lane"), info.get("preferred_lane")
    if preferred is None or lane is None or lane == preferred:
        return int(Action.FASTER)
    return int(Action.LANE_LEFT if preferred > lane else Action.LANE_RIGHT)


BUILTIN: dict[str, Policy] = {
    "idle": idle, "faster": faster, "random": random, "lane_keeping": lane_keeping,
}


def builtin(name: str) -> Policy:
    """A built-in policy by name; ``KeyError`` lists the valid names."""
    if name not in BUILTIN:
        raise KeyError(f"unknown policy {name!r}; built-in policies: {', '.join(BUILTIN)}")
    return BUILTIN[name]
