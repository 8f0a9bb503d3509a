"""GRID: General Reward Inference and Disentanglement.

Splits each demonstrator's reward R_p(s, a) into a general part R_g(s, a), shared by
everyone, and a specific part R_s(s, a, w_p) carrying agent p's own preference.

Typical use::

    from sumo_grid.grid import GridDataset, GeneralReward, fit, load_preset, save

    data = GridDataset.from_recordings("run/record")        # or from_arrays(p, s, a, r)
    fitted = fit(data, load_preset("driving", ["seed=1"]))  # model, rescaling, history
    save(fitted, "run/grid/model")
    reward = GeneralReward.from_file("run/grid/model")       # reward(s, a) in [-1, 1]
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from sumo_grid.grid.config import GridConfig, MLPConfig, load_preset, preset_names
    from sumo_grid.grid.dataset import GridDataset
    from sumo_grid.grid.fitted import FittedGrid
    from sumo_grid.grid.model import GridModel
    from sumo_grid.grid.model_file import GridFileError, load, save
    from sumo_grid.grid.rescaling import Rescaling
    from sumo_grid.grid.reward import GeneralReward
    from sumo_grid.grid.train import fit, fit_general_only

# Where each public name lives. They are imported on first use (PEP 562), so a module
# that reads one light submodule (the command line's check reads ``rescaling``'s reward
# ranges) does not import torch and the rest of the package.
_HOME = {
    "GridConfig": "config", "MLPConfig": "config", "load_preset": "config",
    "preset_names": "config", "GridDataset": "dataset", "FittedGrid": "fitted",
    "GridModel": "model", "GridFileError": "model_file", "load": "model_file",
    "save": "model_file", "Rescaling": "rescaling", "GeneralReward": "reward",
    "fit": "train", "fit_general_only": "train",
}


def __getattr__(name: str) -> Any:
    if name not in _HOME:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{_HOME[name]}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_HOME))


__all__ = [
    "FittedGrid",
    "GeneralReward",
    "GridConfig",
    "GridDataset",
    "GridFileError",
    "GridModel",
    "MLPConfig",
    "Rescaling",
    "fit",
    "fit_general_only",
    "load",
    "load_preset",
    "preset_names",
    "save",
]
