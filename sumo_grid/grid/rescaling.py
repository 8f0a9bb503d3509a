"""The affine map that puts a general reward on the run's reward range (``GeneralReward``
applies it; so does the oracle's true general reward, ``sumo_grid.grid.true_general``).

Why rescale: a constant can move freely between R_g and R_s, and in episodic RL a
constant per-step reward is a survival bonus (or penalty). Fixing R_g's range takes that
choice away from the optimiser, and makes it the study's (``grid.reward_range``):

- ``paper``: [-1, 1], the GRID paper's. A reward below 0 makes every step a cost, so
  ending the episode early (a crash) can pay.
- ``survival``: [0, 1], highway-env's convention (``normalize_reward``): every step is
  worth something, so staying alive pays.

Outliers: the map is fitted so that the ``lo``-th and ``hi``-th percentiles of R_g over
the training rows (default 1st and 99th) land on the range's bottom and top, and anything
outside is clipped into the range. A handful of extreme rows therefore cannot squash
everyone else into a narrow band; with percentiles [0, 100] the map uses the exact min and
max and clips nothing on the training rows. The two percentile values (``lo``, ``hi``) do
not depend on the range, so ``with_range``
moves a fitted map to another range exactly::

    y = clip(scale * R_g + offset, bottom, top),
    scale = (top - bottom) / (hi - lo),  offset = (bottom * hi - top * lo) / (hi - lo).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # the tensors come from the caller: the reward ranges need no torch
    import torch

REWARD_RANGES: dict[str, tuple[float, float]] = {"paper": (-1.0, 1.0), "survival": (0.0, 1.0)}
"""``grid.reward_range``'s values and the interval each maps a general reward onto."""


def check_range(name: str) -> tuple[float, float]:
    """The interval of a reward range's name; ``ValueError`` naming the valid ones."""
    if name not in REWARD_RANGES:
        valid = ", ".join(f"{k} ({list(v)})" for k, v in REWARD_RANGES.items())
        raise ValueError(f"grid.reward_range {name!r} is not one of {valid}")
    return REWARD_RANGES[name]


@dataclass(frozen=True)
class Rescaling:
    """y = clip(scale * R_g + offset, bottom, top) on ``reward_range``'s interval,
    fitted on the training rows (``lo``, ``hi``: the R_g values at ``percentiles``)."""

    scale: float
    offset: float
    lo: float
    hi: float
    percentiles: tuple[float, float]
    reward_range: str = "paper"
    """A name of ``REWARD_RANGES``."""

    @classmethod
    def fit(cls, values: np.ndarray, percentiles: tuple[float, float] = (1.0, 99.0),
            reward_range: str = "paper") -> Rescaling:
        """Fit the map so the two percentiles of ``values`` go to the range's ends."""
        check_range(reward_range)
        lo_q, hi_q = float(percentiles[0]), float(percentiles[1])
        if not 0.0 <= lo_q < hi_q <= 100.0:
            raise ValueError(f"rescale percentiles must satisfy 0 <= lo < hi <= 100: {percentiles}")
        values = np.asarray(values, dtype=np.float64)
        lo, hi = (float(v) for v in np.percentile(values, [lo_q, hi_q]))
        return cls._map(lo, hi, (lo_q, hi_q), reward_range)

    @classmethod
    def _map(cls, lo: float, hi: float, percentiles: tuple[float, float], reward_range: str
             ) -> Rescaling:
        bottom, top = check_range(reward_range)
        if hi - lo <= 1e-12 * max(1.0, abs(lo), abs(hi)):
            # A constant R_g carries no preference at all; map it to 0 rather than divide by 0.
            return cls(scale=0.0, offset=0.0, lo=lo, hi=hi, percentiles=percentiles,
                       reward_range=reward_range)
        # Stored as float32-representable numbers, so torch applies exactly the saved map.
        # For paper these are 2 / (hi - lo) and -(hi + lo) / (hi - lo), bit for bit.
        scale = float(np.float32((top - bottom) / (hi - lo)))
        offset = float(np.float32((bottom * hi - top * lo) / (hi - lo)))
        return cls(scale=scale, offset=offset, lo=lo, hi=hi, percentiles=percentiles,
                   reward_range=reward_range)

    @property
    def bounds(self) -> tuple[float, float]:
        """The (bottom, top) of the range."""
        return REWARD_RANGES[self.reward_range]

    def with_range(self, reward_range: str) -> Rescaling:
        """The same percentile map onto another range (itself when it is the same)."""
        if reward_range == self.reward_range:
            return self
        return self._map(self.lo, self.hi, self.percentiles, reward_range)

    def apply(self, R_g: torch.Tensor) -> torch.Tensor:
        """The rescaled, clipped general reward."""
        bottom, top = self.bounds
        return (R_g * self.scale + self.offset).clamp(bottom, top)

    def apply_numpy(self, R_g: np.ndarray) -> np.ndarray:
        """``apply`` on a NumPy array (float64 in, float64 out)."""
        import torch  # here, not at the top: the command line's check reads this module

        return self.apply(torch.from_numpy(np.asarray(R_g, dtype=np.float64))).numpy()

    def to_dict(self) -> dict:
        """JSON-ready form."""
        d = asdict(self)
        d["percentiles"] = list(self.percentiles)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> Rescaling:
        """Inverse of to_dict (a map saved before ranges existed is ``paper``'s)."""
        reward_range = str(d.get("reward_range", "paper"))
        check_range(reward_range)
        return cls(
            scale=float(d["scale"]),
            offset=float(d["offset"]),
            lo=float(d["lo"]),
            hi=float(d["hi"]),
            percentiles=(float(d["percentiles"][0]), float(d["percentiles"][1])),
            reward_range=reward_range,
        )
