"""Roll policies out in an environment and summarise what happened, per agent."""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sumo_grid.envs.base import DrivingEnv
from sumo_grid.eval.policies import Policy


@dataclass
class AgentEpisode:
    """One agent's episode: returns, length, outcome, where it drove and how close it followed."""

    agent: str
    seed: int
    policy: str = ""
    simulator: str = ""
    ret: float = 0.0
    general_return: float = 0.0
    specific_return: float = 0.0
    length: int = 0
    crashed: bool = False
    speeds: list[float] = field(default_factory=list)
    lanes: list[int] = field(default_factory=list)
    headways: list[float] = field(default_factory=list)
    """Bumper gap (m) to the vehicle ahead in the same lane, at every decision it saw one."""

    def row(self, lanes: int) -> dict[str, Any]:
        """A flat record for tables: occupancy is the share of steps in each lane."""
        occ = np.bincount(np.asarray(self.lanes, dtype=int), minlength=lanes)[:lanes]
        occ = occ / max(1, len(self.lanes))
        return {
            "agent": self.agent, "seed": self.seed, "return": self.ret,
            "general_return": self.general_return, "specific_return": self.specific_return,
            "length": self.length, "crashed": float(self.crashed),
            "mean_speed": float(np.mean(self.speeds)) if self.speeds else 0.0,
            **{f"lane_{k}": float(occ[k]) for k in range(lanes)},
        }


def headway(env: DrivingEnv, agent: str) -> float | None:
    """Bumper gap (m) to the nearest vehicle ahead in the agent's lane, None if none seen."""
    state = env._states[agent]  # the env's own per-decision state, read, never changed
    if state.status != "alive" or not len(state.others):
        return None
    rel = state.others - state.ego
    half = env.scenario.network.lane_width / 2
    ahead = rel[(rel[:, 0] > 0) & (np.abs(rel[:, 1]) < half), 0]
    ahead = ahead[ahead < env.scenario.observation.perception]
    if not len(ahead):
        return None
    return float(ahead.min() - env.scenario.population.vtype.length)


def rollout_episode(env: DrivingEnv, policy: Policy, seed: int, name: str = ""
                    ) -> list[AgentEpisode]:
    """Run one episode from ``reset(seed=seed)``; return one record per agent.

    Each agent draws from its own generator seeded by (seed, agent index), so a stochastic
    policy gives an agent the same action stream in either simulator, whoever else is alive.
    """
    obs, infos = env.reset(seed=seed)
    rngs = {a: np.random.default_rng([seed, k]) for k, a in enumerate(env.possible_agents)}
    records = {a: AgentEpisode(a, seed, name, env.simulator) for a in env.possible_agents}
    while env.agents:
        actions = {a: policy(a, obs[a], infos[a], rngs[a]) for a in env.agents}
        obs, rewards, _, _, infos = env.step(actions)
        for agent, reward in rewards.items():
            rec, info = records[agent], infos[agent]
            rec.ret += reward
            rec.general_return += info["general_reward"]
            rec.specific_return += info["specific_reward"]
            rec.length += 1
            rec.crashed |= bool(info["crashed"])
            if not info["crashed"]:
                rec.speeds.append(info["speed"])
                rec.lanes.append(info["lane"])
                gap = headway(env, agent)
                if gap is not None:
                    rec.headways.append(gap)
    return list(records.values())


def summarise(rows: list[dict[str, Any]], lanes: int) -> dict[str, Any]:
    """Per-agent means (and the standard error of the return) over episodes."""
    by_agent: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for row in rows:
        by_agent[row["agent"]].append(row)
    out = {}
    for agent, items in sorted(by_agent.items()):
        returns = np.array([r["return"] for r in items])
        out[agent] = {
            "episodes": len(items),
            "return": float(returns.mean()),
            "return_se": float(returns.std(ddof=1) / np.sqrt(len(items))) if len(items) > 1
            else 0.0,
            **{k: float(np.mean([r[k] for r in items])) for k in
               ("general_return", "specific_return", "length", "crashed", "mean_speed")},
            "lane_occupancy": [float(np.mean([r[f"lane_{k}"] for r in items]))
                               for k in range(lanes)],
        }
    return out
