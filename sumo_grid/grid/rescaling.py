"""The affine map that puts R_g on [-1, 1] (``GeneralReward`` applies it).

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

import numpy as np
import torch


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
