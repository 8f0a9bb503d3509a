"""How a learner is built: an SB3 PPO learner from the run's PPO settings, fresh or
warm-started from a saved policy (``build_learner``). Which learner drives which agent is
``policies.team.LearnerMap`` (config key ``ippo.learners``)."""

from __future__ import annotations

from typing import Any

from gymnasium import spaces

from sumo_grid.policies.folder import NeuralPolicy, policy_kwargs
from sumo_grid.rl.sb3_adapter import PpoLearner, new_ppo


def build_learner(cfg: Any, obs_space: spaces.Space, act_space: spaces.Space, seed: int,
                  init: NeuralPolicy | None = None) -> PpoLearner:
    """A PPO learner from the PPO settings in ``cfg`` (``IppoConfig``'s fields).

    With ``init`` the learner takes that policy's architecture and weights (a warm start;
    its optimiser starts afresh); otherwise ``cfg.net_arch`` / ``cfg.obs_scale`` with
    initial weights that depend on ``seed`` only.
    """
    if init is not None:
        meta = init.meta
        kwargs = policy_kwargs(meta["net_arch"], meta.get("obs_scale"),
                               meta.get("activation", "tanh"))
        if tuple(meta["observation"]["shape"]) != tuple(obs_space.shape):
            raise ValueError(f"the initial policy observes {meta['observation']['shape']}, "
                             f"the environment gives {list(obs_space.shape)}")
    else:
        kwargs = policy_kwargs(cfg.net_arch, getattr(cfg, "obs_scale", None))
    model = new_ppo(obs_space, act_space, kwargs, seed=seed, batch_size=int(cfg.batch_size),
                    learning_rate=float(cfg.learning_rate), n_epochs=int(cfg.n_epochs),
                    gamma=float(cfg.gamma), gae_lambda=float(cfg.gae_lambda),
                    clip_range=float(cfg.clip_range), ent_coef=float(cfg.ent_coef),
                    vf_coef=float(cfg.vf_coef), max_grad_norm=float(cfg.max_grad_norm))
    learner = PpoLearner(model)
    if init is not None:
        learner.load_weights(init.module.state_dict())
    return learner

