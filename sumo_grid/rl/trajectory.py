"""One learner's transitions of one update, kept per (environment, agent) stream.

An agent that has crashed or left contributes nothing more to its episode, so learners fill
their buffers at different rates. Each learner therefore keeps one stream per
(environment, agent) it drives (that agent's own consecutive transitions there) and its
buffer holds exactly what it collected.

Before advantages are computed the learner's transitions are offered, as one
``RolloutBatch``, to the run's relabelling hook (``rl.training``), which returns the
rewards to learn from. Then SB3's time-limit trick is applied to those rewards: a
truncated (not terminated) transition gets ``gamma * V(final obs)`` added, so truncation
bootstraps and termination does not. Returns and advantages follow per stream with SB3's
GAE recursion.
"""

from __future__ import annotations

from collections.abc import Hashable
from dataclasses import dataclass, field

import numpy as np
from stable_baselines3.common.buffers import RolloutBuffer

from sumo_grid.envs.common import REWARD_COMPONENTS


@dataclass
class RolloutBatch:
    """A learner's collected transitions of one update, streams concatenated.

    Row ``t`` is one decision of agent ``agent[t]`` in environment ``env[t]``; rows of one
    stream are consecutive and in time order, ``episode_start[t]`` marks the first row of
    an episode. ``rewards`` are the environment's (the training reward); ``log_probs`` and
    ``values`` are the behaviour policy's at collection time (the current weights, before
    this update). ``next_obs`` is the observation after the step (for a terminated or
    truncated row: the final one).
    """

    obs: np.ndarray
    """(T, vehicles, features) float32."""
    actions: np.ndarray
    """(T,) int64."""
    rewards: np.ndarray
    """(T,) float64, the environment's reward."""
    next_obs: np.ndarray
    """(T, vehicles, features) float32."""
    terminated: np.ndarray
    """(T,) bool: the episode ended for this agent (crash, left the road)."""
    truncated: np.ndarray
    """(T,) bool: the time limit (or the end of the others' episode) cut it."""
    log_probs: np.ndarray
    """(T,) float64, log pi_behaviour(action | obs)."""
    values: np.ndarray
    """(T,) float64, V(obs) of the behaviour critic."""
    lane: np.ndarray
    """(T,) int64, the agent's lane after the step (scenario numbering)."""
    components: dict[str, np.ndarray]
    """Reward components of the environment (``REWARD_COMPONENTS``), each (T,)."""
    general_reward: np.ndarray
    """(T,) float64, the environment's general part of the reward."""
    agent: list[str]
    """(T,) agent names."""
    env: np.ndarray
    """(T,) int64, environment (worker) index."""
    episode_start: np.ndarray
    """(T,) bool."""

    def __len__(self) -> int:
        return len(self.actions)


@dataclass
class Stream:
    """Consecutive transitions of one agent in one environment."""

    agent: str
    env: int
    obs: list[np.ndarray] = field(default_factory=list)
    next_obs: list[np.ndarray] = field(default_factory=list)
    actions: list[int] = field(default_factory=list)
    values: list[float] = field(default_factory=list)
    log_probs: list[float] = field(default_factory=list)
    rewards: list[float] = field(default_factory=list)
    final_values: list[float] = field(default_factory=list)
    """V(final obs) on truncated rows (0 elsewhere)."""
    terminated: list[bool] = field(default_factory=list)
    truncated: list[bool] = field(default_factory=list)
    lanes: list[int] = field(default_factory=list)
    general: list[float] = field(default_factory=list)
    components: list[tuple[float, ...]] = field(default_factory=list)
    starts: list[bool] = field(default_factory=list)
    """The transition opens an episode."""
    last_value: float = 0.0
    """V of the observation after the last transition, when that episode goes on."""
    next_start: bool = True

    def __len__(self) -> int:
        return len(self.rewards)

    @property
    def dones(self) -> list[bool]:
        """The transition closes an episode (terminated or truncated)."""
        return [a or b for a, b in zip(self.terminated, self.truncated, strict=True)]


class Trajectories:
    """A learner's streams for one update; ``batch()`` for the hook, ``to_buffer`` for SB3."""

    def __init__(self, gamma: float, gae_lambda: float) -> None:
        self.gamma, self.gae_lambda = gamma, gae_lambda
        self.streams: dict[Hashable, Stream] = {}

    def __len__(self) -> int:
        return sum(len(s) for s in self.streams.values())

    def stream(self, env: int, agent: str) -> Stream:
        """The stream of ``agent`` in environment ``env`` (created on first use)."""
        key = (env, agent)
        if key not in self.streams:
            self.streams[key] = Stream(agent, env)
        return self.streams[key]

    def add(self, env: int, agent: str, obs: np.ndarray, action: int, value: float,
            log_prob: float, reward: float, terminated: bool, truncated: bool,
            final_value: float = 0.0, next_obs: np.ndarray | None = None,
            info: dict | None = None) -> None:
        """Record one transition. ``final_value`` is V(final obs), used on truncation only;
        ``info`` is the environment's info for the agent (lane, reward components)."""
        s = self.stream(env, agent)
        s.obs.append(obs)
        s.next_obs.append(obs if next_obs is None else next_obs)
        s.actions.append(int(action))
        s.values.append(float(value))
        s.log_probs.append(float(log_prob))
        s.rewards.append(float(reward))
        s.final_values.append(float(final_value) if truncated and not terminated else 0.0)
        s.terminated.append(bool(terminated))
        s.truncated.append(bool(truncated))
        info = info or {}
        s.lanes.append(int(info.get("lane", -1)))
        s.general.append(float(info.get("general_reward", 0.0)))
        s.components.append(tuple(float(info.get(f"rc_{k}", 0.0)) for k in REWARD_COMPONENTS))
        s.starts.append(s.next_start)
        s.next_start = bool(terminated or truncated)

    def set_last_value(self, env: int, agent: str, value: float) -> None:
        """V of the observation the stream stopped at, when its episode is still running."""
        self.stream(env, agent).last_value = float(value)

    def _rows(self) -> list[Stream]:
        return [s for s in self.streams.values() if len(s)]

    def batch(self) -> RolloutBatch:
        """Every transition, streams concatenated (the relabelling hook's input)."""
        rows = self._rows()
        if not rows:
            raise ValueError("no transitions collected: nothing to batch")

        def cat(name, dtype):
            return np.concatenate([np.asarray(getattr(s, name), dtype=dtype) for s in rows])

        comps = np.concatenate([np.asarray(s.components, dtype=np.float64) for s in rows])
        return RolloutBatch(
            obs=np.concatenate([np.asarray(s.obs, dtype=np.float32) for s in rows]),
            actions=cat("actions", np.int64), rewards=cat("rewards", np.float64),
            next_obs=np.concatenate([np.asarray(s.next_obs, dtype=np.float32) for s in rows]),
            terminated=cat("terminated", bool), truncated=cat("truncated", bool),
            log_probs=cat("log_probs", np.float64), values=cat("values", np.float64),
            lane=cat("lanes", np.int64),
            components={k: comps[:, i] for i, k in enumerate(REWARD_COMPONENTS)},
            general_reward=cat("general", np.float64),
            agent=[s.agent for s in rows for _ in range(len(s))],
            env=np.concatenate([np.full(len(s), s.env, dtype=np.int64) for s in rows]),
            episode_start=cat("starts", bool))

    def learning_rewards(self, rewards: np.ndarray | None = None) -> np.ndarray:
        """The rewards GAE sees: ``rewards`` (default: the environment's), plus
        ``gamma * V(final obs)`` on truncated rows (SB3's time-limit bootstrap)."""
        rows = self._rows()
        env = np.concatenate([np.asarray(s.rewards, dtype=np.float64) for s in rows]) \
            if rows else np.zeros(0)
        base = env if rewards is None else np.asarray(rewards, dtype=np.float64)
        boot = np.concatenate([np.asarray(s.final_values, dtype=np.float64) for s in rows]) \
            if rows else np.zeros(0)
        return base + self.gamma * boot

    def returns_and_advantages(self, s: Stream, rewards: np.ndarray
                               ) -> tuple[np.ndarray, np.ndarray]:
        """SB3's ``compute_returns_and_advantage`` on one stream with these rewards."""
        n = len(s)
        values = np.asarray(s.values, dtype=np.float64)
        dones = np.asarray(s.dones, dtype=np.float64)
        adv = np.zeros(n)
        last = 0.0
        for t in reversed(range(n)):
            next_value = s.last_value if t == n - 1 else values[t + 1]
            non_terminal = 1.0 - dones[t]
            delta = rewards[t] + self.gamma * next_value * non_terminal - values[t]
            last = delta + self.gamma * self.gae_lambda * non_terminal * last
            adv[t] = last
        return adv + values, adv

    def to_buffer(self, obs_space, act_space, rewards: np.ndarray | None = None
                  ) -> RolloutBuffer:
        """A full ``RolloutBuffer`` (one column) for SB3's PPO epochs, sized to the data.

        ``rewards``: what the relabelling hook returned (one per row of ``batch()``);
        None: the environment's. The truncation bootstrap is added here, after it.
        """
        size = len(self)
        buf = RolloutBuffer(size, obs_space, act_space, device="cpu", gamma=self.gamma,
                            gae_lambda=self.gae_lambda, n_envs=1)
        rows = self._rows()
        learn = self.learning_rewards(rewards)
        bounds = np.cumsum([0] + [len(s) for s in rows])
        ret_adv = [self.returns_and_advantages(s, learn[a:b])
                   for s, a, b in zip(rows, bounds[:-1], bounds[1:], strict=True)]
        buf.observations[:, 0] = np.concatenate([np.asarray(s.obs) for s in rows])
        buf.actions[:, 0, 0] = np.concatenate([s.actions for s in rows])
        buf.rewards[:, 0] = learn
        buf.episode_starts[:, 0] = np.concatenate([s.starts for s in rows])
        buf.values[:, 0] = np.concatenate([s.values for s in rows])
        buf.log_probs[:, 0] = np.concatenate([s.log_probs for s in rows])
        buf.returns[:, 0] = np.concatenate([r for r, _ in ret_adv])
        buf.advantages[:, 0] = np.concatenate([a for _, a in ret_adv])
        buf.pos, buf.full = size, True
        return buf
