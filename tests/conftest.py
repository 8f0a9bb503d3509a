"""Shared fixtures: the shipped scenario, and short real-SUMO environments."""

from __future__ import annotations

import dataclasses

import pytest

import sumo_grid
from sumo_grid.scenario import Scenario


@pytest.fixture(scope="session")
def scenario() -> Scenario:
    """The shipped 4lane scenario."""
    return sumo_grid.load_scenario("4lane")


def place(scenario: Scenario, *lanes: int) -> Scenario:
    """The scenario with its first ``len(lanes)`` agents starting in the given lanes."""
    agents = tuple(dataclasses.replace(a, start_lane=lane)
                   for a, lane in zip(scenario.population.agents, lanes, strict=False))
    population = dataclasses.replace(scenario.population, agents=agents[: len(lanes)])
    return dataclasses.replace(scenario, population=population)


@pytest.fixture
def empty_road(scenario: Scenario):
    """Factory: a SUMO env on an empty road with agents in the given start lanes."""
    envs = []

    def make(*lanes: int, **overrides):
        overrides = {"density": 0, "warmup": 0, "duration": 20, **overrides}
        env = sumo_grid.make_env(place(scenario, *lanes), seed=0, **overrides)
        envs.append(env)
        return env

    yield make
    for env in envs:
        env.close()
