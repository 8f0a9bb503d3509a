"""The one place that touches stable-baselines3's private API.

SB3's ``PPO`` expects to own a vectorised environment and its rollout loop. Here rollouts
are collected by the lockstep cohort (``rl.cohort``) from a pool of PettingZoo
environments, so a learner is built from the spaces alone and handed a filled
``RolloutBuffer`` to train on. Doing that needs four private members of ``PPO``:
``_init_setup_model`` / ``_setup_model`` (build from spaces without an env),
``_current_progress_remaining`` (drives the learning-rate and clip schedules) and
``_n_updates`` (SB3's gradient-step counter, kept across resumes). Nothing else in
sumo_grid uses them.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.logger import Logger

from sumo_grid.atomic import atomic_file


def new_ppo(obs_space: spaces.Space, act_space: spaces.Space, policy_kwargs: dict[str, Any],
            *, seed: int | None = None, batch_size: int = 64, **ppo_kwargs: Any) -> PPO:
    """A PPO model built from spaces only (no environment, nothing unpickled).

    SB3 allocates an ``n_steps`` buffer up front; ours are sized per update instead, so
    the up-front one is kept minimal (``n_steps = batch_size``).
    """
    model = PPO("MlpPolicy", env=None, n_steps=batch_size, batch_size=batch_size,
                policy_kwargs=policy_kwargs, seed=seed, device="cpu",
                _init_setup_model=False, **ppo_kwargs)
    model.observation_space, model.action_space, model.n_envs = obs_space, act_space, 1
    model._setup_model()
    model.set_logger(Logger(folder=None, output_formats=[]))
    return model


class PpoLearner:
    """One SB3 PPO learner trained on buffers that someone else collected."""

    def __init__(self, model: PPO) -> None:
        self.model = model

    @property
    def policy(self):
        """The learner's live ``ActorCriticPolicy``."""
        return self.model.policy

    def train_on(self, buffer: RolloutBuffer, progress_remaining: float) -> dict[str, float]:
        """SB3's PPO epochs on ``buffer``; ``progress_remaining`` (1 -> 0) drives SB3's
        schedules. Returns the losses SB3 logged, as ``losses/<name>``."""
        model = self.model
        model.rollout_buffer = buffer
        model.num_timesteps += buffer.buffer_size * buffer.n_envs
        model._current_progress_remaining = float(progress_remaining)
        model.train()
        out = {k.replace("train/", "losses/"): float(v)
               for k, v in model.logger.name_to_value.items()}
        model.logger.dump()
        model.rollout_buffer = None  # the next update brings its own; free this one
        return out

    def state(self) -> dict[str, Any]:
        """Weights, optimiser state and counters, for ``resume.pt``."""
        return {"policy": self.model.policy.state_dict(),
                "optimizer": self.model.policy.optimizer.state_dict(),
                "num_timesteps": int(self.model.num_timesteps),
                "n_updates": int(self.model._n_updates)}

    def load_state(self, state: dict[str, Any]) -> None:
        """Continue from what ``state`` returned."""
        self.model.policy.load_state_dict(state["policy"])
        self.model.policy.optimizer.load_state_dict(state["optimizer"])
        self.model.num_timesteps = int(state["num_timesteps"])
        self.model._n_updates = int(state["n_updates"])

    def load_weights(self, state_dict: dict[str, torch.Tensor]) -> None:
        """Warm start: take these policy weights (the optimiser starts afresh)."""
        self.model.policy.load_state_dict(state_dict)


def export_sb3_zip(policy_folder: str | Path, zip_path: str | Path,
                   **ppo_kwargs: Any) -> Path:
    """Write the policy in ``policy_folder`` as an SB3 ``.zip`` that ``PPO.load`` reads
    (``ppo_kwargs``: hyperparameters stored with it, e.g. ``learning_rate``)."""
    from sumo_grid.policies.folder import load_policy, policy_kwargs

    neural = load_policy(policy_folder)
    meta = neural.meta
    model = new_ppo(neural.module.observation_space, neural.module.action_space,
                    policy_kwargs(meta["net_arch"], meta.get("obs_scale"),
                                  meta.get("activation", "tanh")), **ppo_kwargs)
    model.policy.load_state_dict(neural.module.state_dict())
    zip_path = Path(zip_path)
    with atomic_file(zip_path, "wb") as fh:
        model.save(fh)
    return zip_path
