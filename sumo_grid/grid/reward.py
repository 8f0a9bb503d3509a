"""GeneralReward: the fitted R_g as a reward function, rescaled onto its reward range
(``sumo_grid.grid.rescaling``: [-1, 1] or [0, 1])."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from sumo_grid.grid.fitted import FittedGrid
from sumo_grid.grid.model_file import load

# Batches up to this many rows are evaluated on a single CPU thread (see _general).
_ONE_THREAD_ROWS = 64


class GeneralReward:
    """The rescaled general reward r(s, a) on its range, for use in place of an env's reward.

    ``reward(s, a)`` takes a batch (s of shape (rows, state_dim) or (rows, *obs_shape), a of
    shape (rows,)) and returns a float32 array (rows,); a single unbatched state (and a
    scalar action) returns a Python float. Pass ``a=None`` only when the model was
    fitted without actions. Runs without autograd, on the model's device.
    """

    def __init__(self, fitted: FittedGrid):
        model = fitted.model
        self.model = model.eval()
        self.rescaling = fitted.rescaling
        self.state_dim = model.state_dim
        self.n_actions = model.n_actions
        self._device = next(model.parameters()).device

    @classmethod
    def from_file(cls, path: str | Path, device: str = "cpu",
                  reward_range: str | None = None) -> GeneralReward:
        """Load a saved model (see ``sumo_grid.grid.save``) straight into a reward function;
        it maps R_g onto the range saved with it, or onto ``reward_range`` (a name of
        ``rescaling.REWARD_RANGES``) with the same percentile map.

        Handy in environment worker processes: each loads the files itself, and nothing
        is pickled between processes.
        """
        fitted = load(path, device=device)
        if reward_range is not None:
            fitted = replace(fitted, rescaling=fitted.rescaling.with_range(reward_range))
        return cls(fitted)

    def _tensors(
        self, s: np.ndarray, a: np.ndarray | int | None
    ) -> tuple[torch.Tensor, torch.Tensor | None, bool]:
        s = np.asarray(s, dtype=np.float32)
        # One sample: a scalar action (with actions), or a 1-D state (without).
        single = (a is not None and np.ndim(a) == 0) if self.n_actions else s.ndim == 1
        if s.size % self.state_dim == 0:
            s = s.reshape(-1, self.state_dim)
        if s.ndim != 2 or s.shape[1] != self.state_dim:
            raise ValueError(f"states must have {self.state_dim} features; got shape {s.shape}")
        s_t = torch.from_numpy(s).to(self._device)
        if self.n_actions == 0:
            return s_t, None, single
        if a is None:
            raise ValueError(f"this general reward takes an action (one of {self.n_actions})")
        a_t = torch.as_tensor(np.asarray(a, dtype=np.int64).reshape(-1), device=self._device)
        if a_t.shape[0] != s_t.shape[0]:
            raise ValueError(f"{s_t.shape[0]} states but {a_t.shape[0]} actions")
        return s_t, a_t, single

    def _general(self, s_t: torch.Tensor, a_t: torch.Tensor | None) -> torch.Tensor:
        """R_g in reward units. Small CPU batches run on one thread: a few rows cannot
        feed two cores, and handing them over cost 10-30x on a busy machine (measured
        for one driving row: 31 ms on 2 threads against 1-3 ms on 1)."""
        small = self._device.type == "cpu" and s_t.shape[0] <= _ONE_THREAD_ROWS
        previous = torch.get_num_threads()
        if small and previous != 1:
            torch.set_num_threads(1)
        try:
            R_g = self.model.general_reward(s_t, a_t)
        finally:
            if small and previous != 1:
                torch.set_num_threads(previous)
        return R_g * self.model.target_std + self.model.target_mean

    @torch.inference_mode()
    def raw(self, s: np.ndarray, a: np.ndarray | int | None = None) -> np.ndarray:
        """R_g(s, a) in the units of R_p, before rescaling; float32 array (rows,)."""
        s_t, a_t, _ = self._tensors(s, a)
        return self._general(s_t, a_t).cpu().numpy()

    @torch.inference_mode()
    def __call__(self, s: np.ndarray, a: np.ndarray | int | None = None) -> np.ndarray | float:
        """Rescaled general reward on its range: array (rows,), or a float for one state."""
        s_t, a_t, single = self._tensors(s, a)
        out = self.rescaling.apply(self._general(s_t, a_t)).cpu().numpy()
        return float(out[0]) if single else out
