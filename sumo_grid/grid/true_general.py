"""The ground-truth general reward as a training reward: the oracle control's reward.

Per transition, the weighted sum of the scenario's general components (``GENERAL_COMPONENTS``)::

    true_general = sum_k coefficient_k * component_k,   k in GENERAL_COMPONENTS

with the unweighted components the environment reports (``info["rc_<name>"]``,
a recording's ``rc_*`` columns, a rollout batch's ``components``), then mapped onto the
run's reward range by the same kind of map as GRID's R_g (``Rescaling``: the 1st and 99th
percentiles of the true general reward over the grid stage's training rows go to the
range's ends, clipped). Without ``normalize`` in the scenario it equals the environment's
``general_reward`` row by row; with it the two differ by an affine map that the range map
absorbs.

The grid stage writes it as a small JSON (``RunLayout.oracle_reward``), so the oracle
trains on the map fitted on the same rows as GRID's and the references'.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from sumo_grid.atomic import write_json_atomic
from sumo_grid.grid.rescaling import Rescaling
from sumo_grid.integrity import ArtifactError
from sumo_grid.scenario.model import GENERAL_COMPONENTS, weighted_sum

FORMAT = "sumo_grid.grid.true_general"


@dataclass(frozen=True)
class TrueGeneralReward:
    """The weighted sum of the general components, mapped by ``rescaling``."""

    coefficients: dict[str, float]
    """Component name -> the scenario's coefficient, for every general component."""
    rescaling: Rescaling

    @classmethod
    def of_scenario(cls, scenario: Any) -> dict[str, float]:
        """The coefficients of ``scenario``'s general components."""
        return {k: float(getattr(scenario.reward, k)) for k in GENERAL_COMPONENTS}

    @classmethod
    def fit(cls, coefficients: Mapping[str, float], components: Mapping[str, np.ndarray],
            percentiles: tuple[float, float] = (1.0, 99.0), reward_range: str = "paper"
            ) -> TrueGeneralReward:
        """The map fitted on the true general reward of ``components`` (the training rows)."""
        coefficients = {k: float(coefficients[k]) for k in GENERAL_COMPONENTS}
        raw = weighted_sum(coefficients, components)
        return cls(coefficients, Rescaling.fit(raw, percentiles, reward_range))

    def raw(self, components: Mapping[str, np.ndarray]) -> np.ndarray:
        """The true general reward before the range map (float64, one per row)."""
        return weighted_sum(self.coefficients, components)

    def __call__(self, components: Mapping[str, np.ndarray]) -> np.ndarray:
        """The true general reward on the range (float64, one per row)."""
        return self.rescaling.apply_numpy(self.raw(components))

    def with_range(self, reward_range: str) -> TrueGeneralReward:
        """The same percentile map onto another range."""
        return replace(self, rescaling=self.rescaling.with_range(reward_range))

    def save(self, path: str | Path) -> Path:
        """Write it as JSON (atomically); returns the path."""
        write_json_atomic(Path(path), {"format": FORMAT, "components": list(GENERAL_COMPONENTS),
                                       "coefficients": self.coefficients,
                                       "rescaling": self.rescaling.to_dict()})
        return Path(path)

    @classmethod
    def load(cls, path: str | Path, reward_range: str | None = None) -> TrueGeneralReward:
        """Read ``save``'s file (onto ``reward_range`` when given); ``ArtifactError``
        naming the file when it does not read or names other components."""
        path = Path(path)
        try:
            meta = json.loads(path.read_text())
            if meta.get("format") != FORMAT:
                raise ValueError(f"its format is not {FORMAT!r}")
            if list(meta["components"]) != list(GENERAL_COMPONENTS):
                raise ValueError(f"it weights {meta['components']}, but the general "
                                 f"components are {list(GENERAL_COMPONENTS)}")
            out = cls({k: float(v) for k, v in meta["coefficients"].items()},
                      Rescaling.from_dict(meta["rescaling"]))
        except (OSError, KeyError, TypeError, ValueError, AttributeError) as err:
            raise ArtifactError(path, f"not a true general reward ({err})") from None
        return out if reward_range is None else out.with_range(reward_range)

