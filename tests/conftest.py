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


def exit_near_split() -> Scenario:
    """The shipped exit scenario with the agents spawned 850-950 m along, just before the
    split at 1000 m, so that short episodes reach it."""
    sc = sumo_grid.load_scenario("exit")
    return dataclasses.replace(sc, population=dataclasses.replace(
        sc.population, spawn_min=850.0, spawn_max=950.0))


def run_pipeline(out, *overrides: str, timeout: int = 1800):
    """``python -m sumo_grid.run`` in a subprocess (the user's command), output captured."""
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-m", "sumo_grid.run", *overrides, f"out={out}",
                           "progress=false"], capture_output=True, text=True,
                          timeout=timeout, check=False)


def _tiny_run(tmp_path_factory, simulator: str, *overrides: str):
    out = tmp_path_factory.mktemp(f"tiny-{simulator}") / "run"
    proc = run_pipeline(out, "scenario=4lane", f"simulator={simulator}", "budget=tiny",
                        *overrides)
    assert proc.returncode == 0, f"tiny {simulator} pipeline failed:\n{proc.stderr[-3000:]}"
    return out, proc


@pytest.fixture(scope="session")
def tiny_run(tmp_path_factory):
    """The whole study on ``budget=tiny`` in SUMO, run once per test session by the real
    CLI: ``(run_dir, completed_process)``. Tests read it; they must not write into it."""
    return _tiny_run(tmp_path_factory, "sumo")


@pytest.fixture(scope="session")
def tiny_run_highway(tmp_path_factory):
    """The same tiny study trained in the highway-env twin (about 150 CPU-seconds, half as
    much again as SUMO's: only tests that need a twin-trained run, such as the transfer
    matrix, ask for it)."""
    return _tiny_run(tmp_path_factory, "highway")


@pytest.fixture(scope="session")
def tiny_drivers_run(tmp_path_factory):
    """The tiny study in SUMO recorded from the rule-based drivers at two epsilon levels
    (no IPPO: the ippo stage is off, the rule-based drivers are the demonstrators)."""
    return _tiny_run(tmp_path_factory, "sumo", "record.demonstrators=drivers",
                     "record.epsilons=[1.0,0.0]")


@pytest.fixture
def one_torch_thread():
    """Small networks on a shared machine: one thread, or the threads spin against load
    (and one thread keeps the result independent of the core count)."""
    import torch

    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)
