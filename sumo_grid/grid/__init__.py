"""GRID: General Reward Inference and Disentanglement.

Splits each demonstrator's reward R_p(s, a) into a general part R_g(s, a), shared by
everyone, and a specific part R_s(s, a, w_p) carrying agent p's own preference.

Typical use::

    from sumo_grid.grid import GridDataset, GeneralReward, fit, load_preset, save, load

    data = GridDataset.from_arrays(p, s, a, r, n_agents=3, n_actions=5)
    model = fit(data, load_preset("driving", ["seed=1"]))
    save(model, "run/grid")
    reward = GeneralReward(load("run/grid"))   # reward(s, a) in [-1, 1]
"""

from sumo_grid.grid.checkpoint import GridFileError, load, save
from sumo_grid.grid.config import GridConfig, MLPConfig, load_preset, preset_names
from sumo_grid.grid.dataset import GridDataset
from sumo_grid.grid.model import GridModel
from sumo_grid.grid.rescaling import GeneralReward, Rescaling
from sumo_grid.grid.train import fit

__all__ = [
    "GeneralReward",
    "GridConfig",
    "GridDataset",
    "GridFileError",
    "GridModel",
    "MLPConfig",
    "Rescaling",
    "fit",
    "load",
    "load_preset",
    "preset_names",
    "save",
]
