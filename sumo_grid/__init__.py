"""sumo_grid: multi-agent driving in SUMO and highway-env, and GRID reward disentanglement."""

from sumo_grid.envs import make_env
from sumo_grid.scenario import Scenario, ScenarioError, load_scenario

__all__ = ["Scenario", "ScenarioError", "load_scenario", "make_env"]
__version__ = "0.1.0"
