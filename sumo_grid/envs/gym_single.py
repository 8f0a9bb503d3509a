"""A Gymnasium view of one controlled vehicle, the way highway-env is used with SB3.

``gymnasium.make("sumo_grid/4lane-v0")`` (ids registered on ``import sumo_grid``, one per
shipped scenario) builds this: the scenario with only its first agent controlled
(``agents=1``), every other vehicle background traffic. Observation, action, reward and
``info`` are that agent's from the multi-agent environment; the episode terminates on a
crash and truncates at the scenario's duration or when the vehicle leaves the road.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, ClassVar

import gymnasium
import numpy as np

from sumo_grid.envs.base import DrivingEnv
from sumo_grid.envs.registry import get_simulator, make_env
from sumo_grid.scenario import Scenario


class SingleAgentEnv(gymnasium.Env):
    """One controlled vehicle of ``scenario`` in ``simulator`` as a ``gymnasium.Env``.

    ``overrides`` are ``make_env``'s (``duration=20``, ``backend="traci"``, ...);
    ``agents`` is fixed to 1. ``env`` is the underlying ParallelEnv. A rendering SUMO view
    runs over TraCI unless ``backend`` is given: libsumo holds one simulation per process,
    and a view to watch or record usually sits beside a training env (as in Gymnasium's
    ``check_env``, which makes one per render mode while the checked env is open).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array", "human"],
                                          "render_fps": 1}

    def __init__(self, scenario: Scenario | str | Path = "4lane", simulator: str = "sumo",
                 render_mode: str | None = None, **overrides: Any) -> None:
        if overrides.get("agents", 1) != 1:
            raise ValueError("the single-agent view controls one vehicle; use "
                             "sumo_grid.parallel_env for several")
        overrides["agents"] = 1
        if "backend" in get_simulator(simulator).options and render_mode is not None:
            overrides.setdefault("backend", "traci")
        self.env: DrivingEnv = make_env(scenario, simulator, render_mode=render_mode,
                                        **overrides)
        self.agent = self.env.possible_agents[0]
        self.observation_space = self.env.observation_space(self.agent)
        self.action_space = self.env.action_space(self.agent)
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_modes": self.env.metadata["render_modes"]}

    def reset(self, *, seed: int | None = None, options: dict | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode (``seed`` as in ``DrivingEnv.reset``)."""
        super().reset(seed=seed)
        obs, infos = self.env.reset(seed=seed, options=options)
        return obs[self.agent], infos[self.agent]

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One decision of the controlled vehicle."""
        if self.agent not in self.env.agents:
            raise RuntimeError("the episode is over; call reset()")
        obs, rewards, terms, truncs, infos = self.env.step({self.agent: int(action)})
        a = self.agent
        return obs[a], float(rewards[a]), bool(terms[a]), bool(truncs[a]), infos[a]

    def render(self) -> np.ndarray | None:
        """The shared renderer's frame (``render_mode="rgb_array"``) or window (``"human"``)."""
        return self.env.render()

    def close(self) -> None:
        """Close the simulation."""
        self.env.close()


def register_scenarios(names: list[str]) -> list[str]:
    """Register ``sumo_grid/NAME-v0`` for each scenario name; return the ids."""
    ids = []
    for name in names:
        env_id = f"sumo_grid/{name}-v0"
        if env_id not in gymnasium.registry:
            gymnasium.register(env_id, entry_point="sumo_grid.envs.gym_single:SingleAgentEnv",
                               kwargs={"scenario": name})
        ids.append(env_id)
    return ids


__all__ = ["SingleAgentEnv", "register_scenarios"]
