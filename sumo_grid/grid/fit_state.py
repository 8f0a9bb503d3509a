"""A GRID fit that resumes where it stopped: its loop state saved every minute or so.

The grid stage's fits grow with the recorded data (about an hour at 16x the default
episodes on 2 cores): a fit interrupted with its machine would otherwise start over, and a
fit longer than one machine's life could never finish. ``FitState`` keeps, at
``GridConfig.resume_path``, everything the epoch loop carries (weights, Adam's moments,
the minibatch generator, the global torch generator, the history, the best epoch's
weights, the early-stopping count), so that a resumed fit takes the same steps as one that
ran through: the same weights, bit for bit (``tests/test_grid_resume.py``).

The state is used only by a fit of the same key: the config's settings that change what a
fit computes (not ``epochs``, so a longer fit continues a shorter one's state, as a longer
PPO training continues a shorter one's ``resume.pt``) and a digest of the data it fits. A
state of another key is set aside with a message and the fit starts over. Written
atomically, read without unpickling (``rl.checkpoint``'s torch file helpers)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from sumo_grid.grid.config import GridConfig
from sumo_grid.rl.checkpoint import load_weights, save_torch_atomic

SAVE_EVERY_S = 60.0
"""Seconds between two saves of a fit's state (and at its end): a few MB each at the
paper's width, against the minute of fitting an interruption may then cost."""

NOT_IN_KEY = ("epochs", "progress", "log_dir", "resume_path")
"""Settings that do not change a fit's steps: how long it runs and what it shows or keeps."""


def fit_key(config: GridConfig, device: torch.device, *arrays: np.ndarray | None) -> str:
    """The key of a fit of ``config`` on ``device`` over ``arrays`` (its data)."""
    settings = {k: v for k, v in dataclasses.asdict(config).items() if k not in NOT_IN_KEY}
    settings["device"] = device.type  # a CPU fit and a CUDA fit take other steps
    h = hashlib.sha256(json.dumps(settings, sort_keys=True, default=str).encode())
    for a in arrays:
        if a is None:
            h.update(b"none")
            continue
        a = np.ascontiguousarray(a)
        h.update(f"{a.dtype}{a.shape}".encode())
        h.update(a.data)
    return h.hexdigest()[:16]


class FitState:
    """The loop state of one fit at ``path`` (None: nothing kept, a fit starts over)."""

    def __init__(self, path: str | Path | None, key: str, every_s: float | None = None):
        self.path = None if path is None else Path(path)
        self.key = key
        self.every_s = SAVE_EVERY_S if every_s is None else every_s
        self._saved_at = time.monotonic()

    def load(self) -> dict[str, Any] | None:
        """The state kept for this key, or None (none kept, or another key's: said)."""
        if self.path is None or not self.path.is_file():
            return None
        state = load_weights(self.path)
        if state.get("key") != self.key:
            print(f"[grid] not resuming {self.path}: written for another fit (key "
                  f"{state.get('key')}, this fit's {self.key}); fitting from epoch 0")
            return None
        print(f"[grid] resuming the fit after epoch {state['epoch']} ({self.path})")
        return state

    def due(self, now: bool = False) -> bool:
        """Whether a save is due: ``every_s`` has passed since the last one, or ``now``
        (never without a path)."""
        return self.path is not None and (
            now or time.monotonic() - self._saved_at >= self.every_s)

    def save(self, state: dict[str, Any]) -> None:
        """Keep ``state`` with the key (``due`` says when)."""
        assert self.path is not None
        self.path.parent.mkdir(parents=True, exist_ok=True)
        save_torch_atomic(self.path, {"key": self.key, **state})
        self._saved_at = time.monotonic()


def rng_state(gen: torch.Generator) -> dict[str, torch.Tensor]:
    """The minibatch generator's and the global torch generator's states."""
    return {"generator": gen.get_state(), "torch_rng": torch.get_rng_state()}


def restore_rng(gen: torch.Generator, state: dict[str, Any]) -> None:
    """Put back what ``rng_state`` kept."""
    gen.set_state(state["generator"])
    torch.set_rng_state(state["torch_rng"])
