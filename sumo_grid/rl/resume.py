"""What a resumed training run must share with the interrupted one (``training.train``'s
``key``): the run's scenario, simulator, backend and seed, the PPO settings and the
fingerprints of the stages it learns from."""

from __future__ import annotations

import hashlib
import json
from typing import Any

from omegaconf import OmegaConf


def run_key(cfg: Any, section: Any, upstream: str) -> str:
    """The key of a training run of ``section``'s PPO settings on ``upstream``'s inputs."""
    blob = json.dumps({"scenario": cfg.scenario, "simulator": cfg.simulator,
                       "backend": cfg.backend, "seed": cfg.seed,
                       "ppo": OmegaConf.to_container(section, resolve=True),
                       "upstream": upstream}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]
