"""Whole episodes of a population in an ``EnvPool``: evaluation and recording.

Every episode starts from ``reset(seed=...)`` and draws its actions from its own random
generator, so an episode's rows depend on its seed and policies only, not on how many
worker processes ran it or which one.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any, Protocol

import numpy as np
import torch

from sumo_grid.envs.common import REWARD_COMPONENTS
from sumo_grid.rl.env_pool import EnvPool


class Actor(Protocol):
    """Chooses actions for a batch of observations, one generator per row."""

    def act(self, obs: np.ndarray, rngs: list[np.random.Generator]) -> np.ndarray:
        """Actions for ``obs`` (rows, *obs_shape)."""


class PolicyActor:
    """An SB3 actor-critic policy; samples with the episode's generator, or takes the mode."""

    def __init__(self, policy, deterministic: bool = False) -> None:
        self.policy, self.deterministic = policy, deterministic

    def act(self, obs: np.ndarray, rngs: list[np.random.Generator]) -> np.ndarray:
        """Sample (or take the most likely) action of every row."""
        with torch.no_grad():
            dist = self.policy.get_distribution(torch.as_tensor(obs, device=self.policy.device))
            probs = dist.distribution.probs.cpu().numpy().astype(np.float64)
        if self.deterministic:
            return probs.argmax(axis=1)
        cdf = np.cumsum(probs, axis=1)
        u = np.array([rng.random() for rng in rngs]) * cdf[:, -1]
        return np.minimum((cdf < u[:, None]).sum(axis=1), probs.shape[1] - 1)


class RandomActor:
    """Uniformly random meta-actions (the baseline every comparison starts from)."""

    def __init__(self, n_actions: int = 5) -> None:
        self.n = n_actions

    def act(self, obs: np.ndarray, rngs: list[np.random.Generator]) -> np.ndarray:
        """One uniform draw per row."""
        return np.array([rng.integers(self.n) for rng in rngs])


def run_episodes(pool: EnvPool, actors: dict[str, Actor], seeds: list[int],
                 rng_salt: int = 0) -> Iterator[list[dict[str, Any]]]:
    """Run one episode per seed across the pool; yield each episode's rows when it ends.

    A row is one agent-step: the observation the action was chosen from (``obs``,
    flattened), the action, the reward with its parts, and the state the reward was
    computed on (lane, speed after the step). Episodes are yielded in completion order;
    each row carries ``episode`` (the index into ``seeds``) to sort by.
    """
    agents = pool.possible_agents
    queue = list(enumerate(seeds))
    running: dict[int, dict[str, Any]] = {}  # worker -> episode state

    def start(workers: list[int]) -> None:
        jobs = {w: queue.pop(0) for w in workers if queue}
        answers = pool.reset({w: seed for w, (_, seed) in jobs.items()})
        for w, (index, seed) in jobs.items():
            obs, _ = answers[w]
            running[w] = {"index": index, "seed": seed, "obs": obs, "alive": list(agents),
                          "t": 0, "rows": [],
                          "rng": np.random.default_rng([seed, rng_salt])}

    start(list(range(pool.n)))
    while running:
        actions: dict[int, dict[str, int]] = {w: {} for w in running}
        for agent in agents:
            workers = [w for w, ep in running.items() if agent in ep["alive"]]
            if not workers:
                continue
            batch = np.stack([running[w]["obs"][agent] for w in workers])
            chosen = actors[agent].act(batch, [running[w]["rng"] for w in workers])
            for w, a in zip(workers, chosen, strict=True):
                actions[w][agent] = int(a)
        results = pool.step(actions)
        finished = []
        for w, res in results.items():
            ep = running[w]
            for agent in ep["alive"]:
                info = res.infos[agent]
                comps = info["reward_components"]
                ep["rows"].append({
                    "seed": ep["seed"], "episode": ep["index"], "t": ep["t"],
                    "agent": agent, "p": agents.index(agent),
                    "obs": np.asarray(ep["obs"][agent], dtype=np.float32).reshape(-1),
                    "action": actions[w][agent], "reward": float(res.rewards[agent]),
                    "general_reward": float(info["general_reward"]),
                    "specific_reward": float(info["specific_reward"]),
                    **{f"rc_{k}": float(comps[k]) for k in REWARD_COMPONENTS},
                    "lane": int(info["lane"]), "preferred_lane": int(info["preferred_lane"])
                    if info["preferred_lane"] is not None else -1,
                    "speed": float(info["speed"]), "crashed": bool(info["crashed"]),
                    "terminated": bool(res.terminated[agent]),
                    "truncated": bool(res.truncated[agent]),
                })
            ep["t"] += 1
            ep["obs"] = res.obs
            ep["alive"] = [a for a in ep["alive"]
                           if not (res.terminated[a] or res.truncated[a])]
            if res.done:
                finished.append(w)
        for w in finished:
            yield running.pop(w)["rows"]
        start(finished)
