"""The affine map that puts R_g on [-1, 1], and GeneralReward, the callable that applies it.

Why rescale: a constant can move freely between R_g and R_s, and in episodic RL a
constant per-step reward is a survival bonus (or penalty). Fixing R_g's range to [-1, 1]
takes that choice away from the optimiser.

Outliers: the map is fitted so that the ``lo``-th and ``hi``-th percentiles of R_g over
the training rows (default 1st and 99th) land on -1 and +1, and anything outside is
clipped. A handful of extreme rows therefore cannot squash everyone else into a narrow
band; with percentiles [0, 100] the map uses the exact min and max and clips nothing on
the training rows.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from sumo_grid.grid.model import GridModel

# Batches up to this many rows are evaluated on a single CPU thread (see _general).
_ONE_THREAD_ROWS = 64


@dataclass(frozen=True)
class Rescaling:
    """y = clip(scale * R_g + offset, -1, 1), fitted on the training rows."""

    scale: float
    offset: float
    lo: float
    hi: float
    percentiles: tuple[float, float]

    @classmethod
    def fit(cls, values: np.ndarray, percentiles: tuple[float, float] = (1.0, 99.0)) -> Rescaling:
        """Fit the map so the two percentiles of ``values`` go to -1 and +1."""
        lo_q, hi_q = float(percentiles[0]), float(percentiles[1])
        if not 0.0 <= lo_q < hi_q <= 100.0:
            raise ValueError(f"rescale percentiles must satisfy 0 <= lo < hi <= 100: {percentiles}")
        values = np.asarray(values, dtype=np.float64)
        lo, hi = (float(v) for v in np.percentile(values, [lo_q, hi_q]))
        if hi - lo <= 1e-12 * max(1.0, abs(lo), abs(hi)):
            # A constant R_g carries no preference at all; map it to 0 rather than divide by 0.
            return cls(scale=0.0, offset=0.0, lo=lo, hi=hi, percentiles=(lo_q, hi_q))
        # Stored as float32-representable numbers, so torch applies exactly the saved map.
        scale = float(np.float32(2.0 / (hi - lo)))
        offset = float(np.float32(-(hi + lo) / (hi - lo)))
        return cls(scale=scale, offset=offset, lo=lo, hi=hi, percentiles=(lo_q, hi_q))

    def apply(self, R_g: torch.Tensor) -> torch.Tensor:
        """The rescaled, clipped general reward."""
        return torch.clamp(R_g * self.scale + self.offset, -1.0, 1.0)

    def to_dict(self) -> dict:
        """JSON-ready form."""
        d = asdict(self)
        d["percentiles"] = list(self.percentiles)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> Rescaling:
        """Inverse of to_dict."""
        return cls(
            scale=float(d["scale"]),
            offset=float(d["offset"]),
            lo=float(d["lo"]),
            hi=float(d["hi"]),
            percentiles=(float(d["percentiles"][0]), float(d["percentiles"][1])),
        )


class GeneralReward:
    """The rescaled general reward r(s, a) in [-1, 1], for use in place of an env's reward.

    ``reward(s, a)`` takes a batch (s of shape (rows, state_dim) or (rows, *obs_shape), a of
    shape (rows,)) and returns a float32 array (rows,); a single unbatched state (and a
    scalar action) returns a Python float. Pass ``a=None`` only when the model was
    fitted without actions. Runs without autograd, on the model's device.
    """

    def __init__(self, model: GridModel, rescaling: Rescaling | None = None):
        rescaling = rescaling if rescaling is not None else getattr(model, "rescaling", None)
        if rescaling is None:
            raise ValueError("GeneralReward needs a fitted rescaling (fit() or load() sets one)")
        self.model = model.eval()
        self.rescaling = rescaling
        self.state_dim = model.state_dim
        self.n_actions = model.n_actions
        self._device = next(model.parameters()).device

    @classmethod
    def from_file(cls, path: str | Path, device: str = "cpu") -> GeneralReward:
        """Load a saved model (see ``sumo_grid.grid.save``) straight into a reward function.

        Handy in environment worker processes: each loads the files itself, and nothing
        is pickled between processes.
        """
        from sumo_grid.grid.checkpoint import load  # checkpoint imports this module

        return cls(load(path, device=device))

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
        """Rescaled general reward in [-1, 1]: array (rows,), or a float for one state."""
        s_t, a_t, single = self._tensors(s, a)
        out = self.rescaling.apply(self._general(s_t, a_t)).cpu().numpy()
        return float(out[0]) if single else out
