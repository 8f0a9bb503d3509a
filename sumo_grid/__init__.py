"""sumo_grid: multi-agent driving in SUMO and highway-env, and GRID reward disentanglement."""

# The one place the version is written: pyproject.toml reads it from here, and it comes
# before the imports because sumo_grid.provenance reads it.
__version__ = "0.1.0"

from sumo_grid.envs import env, make_env, parallel_env
from sumo_grid.provenance import provenance
from sumo_grid.scenario import Scenario, ScenarioError, load_scenario

__all__ = ["Scenario", "ScenarioError", "__version__", "env", "load_scenario", "make_env",
           "parallel_env", "provenance"]
