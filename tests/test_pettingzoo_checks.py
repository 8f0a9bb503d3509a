"""PettingZoo's own checks, ``parallel_api_test`` and ``parallel_seed_test``, on every
shipped scenario in both simulators (real SUMO, real highway-env), and ``seed_test`` on the
AEC env as a user builds it (the default SUMO backend: the second env of the process runs
over TraCI).

Episodes are cut to a few decisions (``duration``) and the checks to a few cycles: the
contract is the same at every step, and the twin is slow on the 30-agent crowd. PettingZoo's
seed test compares two environments step by step (it stops at the first termination); the
multi-step determinism of each simulator has its own tests (test_highway, test_sumo_env).
"""

from __future__ import annotations

import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test, seed_test

import sumo_grid
from sumo_grid.scenario.shipped import shipped_scenarios

CYCLES = 3
DURATION = 3


def build(name: str, simulator: str, **options):
    """The scenario cut to ``DURATION`` seconds; SUMO over TraCI where two run at once."""
    return sumo_grid.parallel_env(name, simulator, duration=DURATION, **options)


@pytest.mark.parametrize("simulator", ["sumo", "highway"])
@pytest.mark.parametrize("name", shipped_scenarios())
def test_parallel_api(name, simulator):
    env = build(name, simulator)
    try:
        parallel_api_test(env, num_cycles=CYCLES)
    finally:
        env.close()


@pytest.mark.parametrize("simulator", ["sumo", "highway"])
@pytest.mark.parametrize("name", shipped_scenarios())
def test_parallel_seed(name, simulator):
    # Two environments side by side: libsumo holds one simulation per process.
    options = {"backend": "traci"} if simulator == "sumo" else {}
    parallel_seed_test(lambda: build(name, simulator, **options), num_cycles=CYCLES)


@pytest.mark.parametrize("simulator", ["sumo", "highway"])
def test_aec_seed_test_with_the_default_backend(simulator):
    seed_test(lambda: sumo_grid.env("4lane", simulator, duration=DURATION),
              num_cycles=CYCLES)
