"""The PPO settings of a study learner: the ``ippo`` section with a stage's overrides.

The GRID paper trains every PPO learner of the study (generalist, AIRL generator,
fine-tuned policies, specialists) with the IPPO settings unless it says otherwise, so a
study stage names only what it changes (``PpoOverrides``: None keeps ``ippo``'s value).
"""

from __future__ import annotations

from typing import Any

from omegaconf import DictConfig, OmegaConf


def ppo_settings(base: Any, overrides: Any | None = None, **fixed: Any) -> DictConfig:
    """``base`` (an ``IppoConfig`` section) with the non-None fields of ``overrides``,
    then ``fixed`` on top. Checkpoints default to the final update only."""
    merged = OmegaConf.to_container(base, resolve=True) if isinstance(base, DictConfig) \
        else dict(base)
    merged["checkpoints"] = []
    if overrides is not None:
        items = OmegaConf.to_container(overrides, resolve=True) \
            if isinstance(overrides, DictConfig) else dict(overrides)
        merged |= {k: v for k, v in items.items() if v is not None}
    merged |= fixed
    return OmegaConf.create(merged)


def generalist_settings(cfg: Any) -> DictConfig:
    """The PPO settings every generalist (GRID's and each control) trains with:
    ``ippo``'s with ``generalist.ppo``'s overrides, one learner shared by every vehicle."""
    return ppo_settings(cfg.ippo, cfg.generalist.ppo, learners="shared")


def env_steps(cfg: Any, n_envs: int) -> int:
    """Environment steps (lockstep decisions x environments) of ``cfg.updates`` updates."""
    return int(cfg.updates) * int(cfg.n_steps) * int(n_envs)
