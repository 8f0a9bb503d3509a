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


@dataclasses.dataclass
class Progress:
    """What a fit's epoch loop carries from one epoch to the next (besides the weights,
    the optimiser and the generators): one for the GRID fit and the reference fits."""

    epochs: int = 0
    """Epochs run."""
    stopped: bool = False
    """Early-stopped: a resumed fit runs no further epoch."""
    best_val: float = float("inf")
    best_epoch: int = -1
    stale: int = 0
    """Epochs since the held-out loss last improved."""
    best_state: dict[str, torch.Tensor] | None = None
    """The best held-out epoch's weights."""
    history: list[dict[str, Any]] = dataclasses.field(default_factory=list)

    def judge(self, epoch: int, watched: float, model: torch.nn.Module,
              patience: int | None) -> None:
        """After epoch ``epoch`` with held-out loss ``watched``: keep the weights of the
        best epoch; stop once ``patience`` epochs have passed without an improvement."""
        if watched < self.best_val:
            self.best_val, self.best_epoch, self.stale = watched, epoch, 0
            self.best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
            return
        self.stale += 1
        if patience is not None and self.stale >= patience:
            self.stopped = True


class FitState:
    """The loop state of one fit at ``path`` (None: nothing kept, a fit starts over)."""

    def __init__(self, path: str | Path | None, key: str, every_s: float | None = None):
        self.path = None if path is None else Path(path)
        self.key = key
        self.every_s = SAVE_EVERY_S if every_s is None else every_s
        self._saved_at = time.monotonic()

    def resume(self, model: torch.nn.Module, optim: torch.optim.Optimizer,
               gen: torch.Generator) -> Progress:
        """Put the kept state of this key into ``model``, ``optim`` and the generators,
        and return its progress; a fresh ``Progress`` where none is kept (or another
        key's: said)."""
        if self.path is None or not self.path.is_file():
            return Progress()
        state = load_weights(self.path)
        if state.get("key") != self.key:
            print(f"[grid] not resuming {self.path}: written for another fit (key "
                  f"{state.get('key')}, this fit's {self.key}); fitting from epoch 0")
            return Progress()
        model.load_state_dict(state["model"])
        optim.load_state_dict(state["optim"])
        gen.set_state(state["generator"])
        torch.set_rng_state(state["torch_rng"])
        progress = Progress(**state["progress"])
        print(f"[grid] resuming the fit after epoch {progress.epochs} ({self.path})")
        return progress

    def keep(self, model: torch.nn.Module, optim: torch.optim.Optimizer,
             gen: torch.Generator, progress: Progress, now: bool = False) -> None:
        """Save the loop state if ``every_s`` has passed since the last save, or ``now``
        (never without a path). Atomic: an interruption leaves the last whole state."""
        if self.path is None or not (now or time.monotonic() - self._saved_at >= self.every_s):
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        save_torch_atomic(self.path, {
            "key": self.key, "model": model.state_dict(), "optim": optim.state_dict(),
            "generator": gen.get_state(), "torch_rng": torch.get_rng_state(),
            "progress": {f.name: getattr(progress, f.name)
                         for f in dataclasses.fields(progress)}})
        self._saved_at = time.monotonic()
