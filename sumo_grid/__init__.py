"""sumo_grid: multi-agent driving in SUMO and highway-env, and GRID reward disentanglement."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from sumo_grid.envs import env, make_env, parallel_env
from sumo_grid.provenance import provenance
from sumo_grid.scenario import Scenario, ScenarioError, load_scenario
from sumo_grid.version import __version__

if TYPE_CHECKING:
    from sumo_grid.policies.folder import NeuralPolicy


def load_policy(path: str | Path) -> NeuralPolicy:
    """A saved policy folder as a ``NeuralPolicy`` (``sumo_grid.policies.folder.load_policy``;
    imported on first use, so ``import sumo_grid`` stays free of torch)."""
    from sumo_grid.policies.folder import load_policy as load

    return load(path)


__all__ = ["Scenario", "ScenarioError", "__version__", "env", "load_policy", "load_scenario",
           "make_env", "parallel_env", "provenance"]
