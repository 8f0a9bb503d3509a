"""One learner's transitions of one update, kept per environment stream.

An agent that has crashed or left contributes nothing more to its episode, so learners fill
their buffers at different rates. Each learner therefore keeps one stream per environment
(that agent's own consecutive transitions there) and its buffer holds exactly what it
collected. Returns and advantages are computed per stream with SB3's GAE recursion, and
SB3's time-limit trick: a truncated episode's last reward gets ``gamma * V(final obs)``
added, so truncation bootstraps and termination does not.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
from stable_baselines3.common.buffers import RolloutBuffer


@dataclass
class Stream:
    """Consecutive transitions of one agent in one environment."""

    obs: list[np.ndarray] = field(default_factory=list)
    actions: list[int] = field(default_factory=list)
    values: list[float] = field(default_factory=list)
    log_probs: list[float] = field(default_factory=list)
    rewards: list[float] = field(default_factory=list)
    starts: list[bool] = field(default_factory=list)
    """The transition opens an episode."""
    dones: list[bool] = field(default_factory=list)
    """The transition closes an episode (terminated or truncated)."""
    last_value: float = 0.0
    """V of the observation after the last transition, when that episode goes on."""
    next_start: bool = True

    def __len__(self) -> int:
        return len(self.rewards)


class Trajectories:
    """A learner's streams for one update; ``to_buffer`` fills an SB3 ``RolloutBuffer``."""

    def __init__(self, n_envs: int, gamma: float, gae_lambda: float) -> None:
        self.gamma, self.gae_lambda = gamma, gae_lambda
        self.streams = [Stream() for _ in range(n_envs)]

    def __len__(self) -> int:
        return sum(len(s) for s in self.streams)

    def add(self, env: int, obs: np.ndarray, action: int, value: float, log_prob: float,
            reward: float, terminated: bool, truncated: bool,
            final_value: float = 0.0) -> None:
        """Record one transition; ``final_value`` is V(final obs), used on truncation only."""
        s = self.streams[env]
        if truncated and not terminated:
            reward = reward + self.gamma * final_value  # SB3: bootstrap a time limit
        s.obs.append(obs)
        s.actions.append(int(action))
        s.values.append(float(value))
        s.log_probs.append(float(log_prob))
        s.rewards.append(float(reward))
        s.starts.append(s.next_start)
        s.dones.append(bool(terminated or truncated))
        s.next_start = bool(terminated or truncated)

    def set_last_value(self, env: int, value: float) -> None:
        """V of the observation the stream stopped at, when its episode is still running."""
        self.streams[env].last_value = float(value)

    def returns_and_advantages(self, s: Stream) -> tuple[np.ndarray, np.ndarray]:
        """SB3's ``compute_returns_and_advantage`` on one stream."""
        n = len(s)
        values = np.asarray(s.values, dtype=np.float64)
        rewards = np.asarray(s.rewards, dtype=np.float64)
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

    def to_buffer(self, model) -> RolloutBuffer:
        """A full ``RolloutBuffer`` (one column) for ``model.train()``, sized to the data."""
        size = len(self)
        buf = RolloutBuffer(size, model.observation_space, model.action_space,
                            device=model.device, gamma=self.gamma, gae_lambda=self.gae_lambda,
                            n_envs=1)
        rows = [s for s in self.streams if len(s)]
        ret_adv = [self.returns_and_advantages(s) for s in rows]
        buf.observations[:, 0] = np.concatenate([np.asarray(s.obs) for s in rows])
        buf.actions[:, 0, 0] = np.concatenate([s.actions for s in rows])
        buf.rewards[:, 0] = np.concatenate([s.rewards for s in rows])
        buf.episode_starts[:, 0] = np.concatenate([s.starts for s in rows])
        buf.values[:, 0] = np.concatenate([s.values for s in rows])
        buf.log_probs[:, 0] = np.concatenate([s.log_probs for s in rows])
        buf.returns[:, 0] = np.concatenate([r for r, _ in ret_adv])
        buf.advantages[:, 0] = np.concatenate([a for _, a in ret_adv])
        buf.pos, buf.full = size, True
        return buf


def policy_step(policy, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sample actions for a batch of observations: (actions, values, log_probs)."""
    with torch.no_grad():
        tensor = torch.as_tensor(obs, device=policy.device)
        actions, values, log_probs = policy(tensor)
    return actions.cpu().numpy(), values.cpu().numpy().reshape(-1), log_probs.cpu().numpy()


def state_values(policy, obs: np.ndarray) -> np.ndarray:
    """V(obs) for a batch of observations."""
    with torch.no_grad():
        return policy.predict_values(torch.as_tensor(obs, device=policy.device)
                                     ).cpu().numpy().reshape(-1)
