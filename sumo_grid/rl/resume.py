"""What a resumed training run must share with the interrupted one (``training.train``'s
``key``), the one rule for every learner of the study (IPPO, the generalists, AIRL,
fine-tuning): the run's scenario and its reward, simulator, backend and seed, the PPO
settings that change what training does, and what it learns from (``upstream``: the
fingerprints of the stages it reads, and what else the stage names)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from typing import Any

from omegaconf import DictConfig, OmegaConf

from sumo_grid.rl.training import n_processes
from sumo_grid.scenario import load_scenario

NOT_TRAINING = ("updates", "checkpoints", "eval_episodes", "eval_deterministic")
"""PPO settings left out of the key: how long to train and what to keep or evaluate, so
that a longer run continues from a shorter one's ``resume.pt``."""


def run_key(cfg: Any, section: Any, upstream: str = "") -> str:
    """The key of a training run of ``section``'s PPO settings (the ``ippo`` section, or
    a stage's ``ppo_settings``) on ``upstream``'s inputs. ``n_envs`` counts as the number
    of processes it resolves to. Without ``upstream`` (IPPO, which learns from the
    scenario alone) the key is the one IPPO always had, so its runs resume as before."""
    settings = OmegaConf.to_container(section, resolve=True) \
        if isinstance(section, DictConfig) else dict(section)
    settings = {k: v for k, v in settings.items() if k not in NOT_TRAINING}
    settings["n_envs"] = n_processes(settings.get("n_envs"))
    # The reward trained on is the scenario's: a resumed run must share it.
    reward = dataclasses.asdict(load_scenario(str(cfg.scenario)).reward)
    blob = {"scenario": cfg.scenario, "reward": reward, "simulator": cfg.simulator,
            "backend": cfg.backend, "seed": cfg.seed, "ippo": settings}
    if upstream:
        blob["upstream"] = upstream
    return hashlib.sha256(json.dumps(blob, sort_keys=True, default=str).encode()
                          ).hexdigest()[:16]


def generalist_key(cfg: Any, grid_print: str, method: str) -> str:
    """The resume key of the generalist stage's training of ``method`` (GRID's generalist
    or a control) on the grid stage of fingerprint ``grid_print``: each control learns from
    a reward of its own, so its name is in its key."""
    from sumo_grid.rl.ppo_settings import generalist_settings

    upstream = grid_print if method == "generalist" else f"{grid_print}/{method}"
    return run_key(cfg, generalist_settings(cfg), upstream)
