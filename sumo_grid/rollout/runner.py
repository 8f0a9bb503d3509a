"""The one episode runner: whole episodes of controlled vehicles, over one environment or
an ``EnvPool`` of worker processes, yielding the recording rows.

Every episode starts from ``reset(seed=...)``, and each of its vehicles draws its actions
from its own generator ``default_rng([seed, rng_salt, p])`` (p: the agent's index), so an
episode's rows depend on its seed, salt and policies only, never on how many workers ran
it or which one, and a vehicle's stream of draws does not depend on when the others crash
(the same seed gives an agent the same draws in either simulator). Episodes are yielded in
the order of ``seeds``.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np

from sumo_grid.envs.base import DrivingEnv
from sumo_grid.envs.common import REWARD_COMPONENTS, route_names
from sumo_grid.envs.pool import EnvPool, StepResult
from sumo_grid.policies import Policy


class LocalPool:
    """One environment in this process behind the ``EnvPool`` interface (``n == 1``)."""

    def __init__(self, env: DrivingEnv) -> None:
        self.env, self.n = env, 1
        self.possible_agents = list(env.possible_agents)
        self.scenario = env.scenario

    def reset(self, seeds: dict[int, int | None]) -> dict[int, tuple[dict, dict]]:
        """Reset the one environment (index 0)."""
        return {i: self.env.reset(seed=s) for i, s in seeds.items()}

    def step(self, actions: dict[int, dict[str, int]]) -> dict[int, StepResult]:
        """Step the one environment (index 0)."""
        out = {}
        for i, act in actions.items():
            obs, rew, term, trunc, infos = self.env.step(act)
            out[i] = StepResult(obs, rew, term, trunc, infos, not self.env.agents)
        return out


def _as_pool(pool_or_env: EnvPool | LocalPool | DrivingEnv) -> EnvPool | LocalPool:
    return LocalPool(pool_or_env) if isinstance(pool_or_env, DrivingEnv) else pool_or_env


def _row(ep: dict[str, Any], agent: str, p: int, action: int, res: StepResult,
         routes: tuple[str, ...]) -> dict[str, Any]:
    info = res.infos[agent]
    return {
        "seed": ep["seed"], "episode": ep["index"], "t": ep["t"], "agent": agent, "p": p,
        "obs": np.asarray(ep["obs"][agent], dtype=np.float32).reshape(-1),
        "action": int(action), "reward": float(res.rewards[agent]),
        "general_reward": float(info["general_reward"]),
        "specific_reward": float(info["specific_reward"]),
        **{f"rc_{k}": float(info[f"rc_{k}"]) for k in REWARD_COMPONENTS},
        "lane": int(info["lane"]), "preferred_lane": int(info["preferred_lane"]),
        # The infos carry route codes; the recordings keep the names.
        "preferred_route": routes[int(info["preferred_route"])],
        "route": routes[int(info["route"])],
        "on_preferred_route": bool(info["on_preferred_route"]),
        "speed": float(info["speed"]), "crashed": bool(info["crashed"]),
        "terminated": bool(res.terminated[agent]), "truncated": bool(res.truncated[agent]),
    }


def run_episodes(pool_or_env: EnvPool | LocalPool | DrivingEnv,
                 policies: dict[str, Policy], seeds: Sequence[int], *, deterministic: bool,
                 rng_salt: int = 0) -> Iterator[list[dict[str, Any]]]:
    """Run one episode per seed; yield each episode's rows, in the order of ``seeds``.

    ``policies`` maps every agent of the environment to its policy; agents that share one
    policy object are batched into one ``act`` call. A row is one agent-step (the
    recording schema, ``sumo_grid.data.schema``, less run_id/simulator/scenario/
    checkpoint): the observation the action was chosen from (flattened), the action, the
    reward with its parts, and the state after the step. ``episode`` is the index into
    ``seeds``. A vehicle's episode ends when it crashes, leaves the road or time runs
    out; the others drive on.
    """
    pool = _as_pool(pool_or_env)
    agents = list(pool.possible_agents)
    missing = [a for a in agents if a not in policies]
    if missing:
        raise KeyError(f"no policy for {missing}; the environment's agents are {agents}")
    # Groups of agents sharing a policy, in agent order: one act() per group and decision.
    groups: list[tuple[Policy, list[str]]] = []
    for agent in agents:
        for pol, members in groups:
            if pol is policies[agent]:
                members.append(agent)
                break
        else:
            groups.append((policies[agent], [agent]))
    index = {a: k for k, a in enumerate(agents)}
    routes = route_names(pool.scenario)
    queue = list(enumerate(int(s) for s in seeds))
    running: dict[int, dict[str, Any]] = {}  # worker -> episode state
    done: dict[int, list[dict[str, Any]]] = {}
    next_out = 0

    def start(workers: list[int]) -> None:
        jobs = {w: queue.pop(0) for w in workers if queue}
        if not jobs:
            return
        answers = pool.reset({w: seed for w, (_, seed) in jobs.items()})
        for w, (i, seed) in jobs.items():
            running[w] = {"index": i, "seed": seed, "obs": answers[w][0],
                          "alive": list(agents), "t": 0, "rows": [],
                          "rng": {a: np.random.default_rng([seed, rng_salt, p])
                                  for a, p in index.items()}}

    start(list(range(pool.n)))
    while running:
        actions: dict[int, dict[str, int]] = {w: {} for w in running}
        for pol, members in groups:
            keys = [(w, a) for w, ep in running.items() for a in members if a in ep["alive"]]
            if not keys:
                continue
            batch = np.stack([running[w]["obs"][a] for w, a in keys])
            chosen = pol.act(batch, deterministic=deterministic,
                             rng=[running[w]["rng"][a] for w, a in keys])
            for (w, a), act in zip(keys, chosen, strict=True):
                actions[w][a] = int(act)
        results = pool.step(actions)
        finished = []
        for w, res in results.items():
            ep = running[w]
            for agent in ep["alive"]:
                ep["rows"].append(_row(ep, agent, index[agent], actions[w][agent], res,
                                       routes))
            ep["t"] += 1
            ep["obs"] = res.obs
            ep["alive"] = [a for a in ep["alive"] if not (res.terminated[a] or res.truncated[a])]
            if res.done:
                finished.append(w)
        for w in finished:
            ep = running.pop(w)
            done[ep["index"]] = ep["rows"]
        while next_out in done:
            yield done.pop(next_out)
            next_out += 1
        start(finished)
