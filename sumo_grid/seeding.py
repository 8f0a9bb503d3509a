"""One seed drives everything; evaluation seeds are kept apart from training seeds."""

from __future__ import annotations

import random

import numpy as np

EVALUATION_OFFSET = 1_000_000
"""Evaluation episodes use seeds from here on, so they never repeat a training episode."""


def seed_everything(seed: int) -> None:
    """Seed Python's random, numpy's global generator and torch."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    try:
        import torch
    except ImportError:  # pragma: no cover - torch is a dependency
        return
    torch.manual_seed(seed)


def evaluation_seeds(seed: int, episodes: int) -> list[int]:
    """``episodes`` evaluation seeds of run ``seed``, disjoint from training seeds."""
    return [EVALUATION_OFFSET + seed * 10_000 + i for i in range(episodes)]


def training_seed(seed: int, worker: int, episode: int) -> int:
    """Seed of a training episode: distinct per run seed, worker and episode, below 1e6."""
    return (seed * 7919 + worker * 104_729 + episode) % EVALUATION_OFFSET
