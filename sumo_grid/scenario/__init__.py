"""Scenarios: the XML format users write, its schema, and the typed ``Scenario``."""

from sumo_grid.scenario.errors import ScenarioError
from sumo_grid.scenario.loader import load_scenario
from sumo_grid.scenario.model import (
    AgentSpec,
    Network,
    ObservationConfig,
    Population,
    RewardConfig,
    Scenario,
    Timing,
    Traffic,
    VehicleType,
)
from sumo_grid.scenario.sumo_network import load_network

__all__ = [
    "AgentSpec",
    "Network",
    "ObservationConfig",
    "Population",
    "RewardConfig",
    "Scenario",
    "ScenarioError",
    "Timing",
    "Traffic",
    "VehicleType",
    "load_network",
    "load_scenario",
]
