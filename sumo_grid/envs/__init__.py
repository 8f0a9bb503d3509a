"""Multi-agent driving environments: SUMO and its highway-env twin, one contract; the
simulators are the records of ``envs.registry.SIMULATORS``.

The entry points follow the ecosystem's habits: ``parallel_env``/``env`` like a PettingZoo
module (and sumo-rl), Gymnasium ids ``sumo_grid/NAME-v0`` registered on import for each
shipped scenario (a one-vehicle view, like highway-env's ids).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pettingzoo import AECEnv
from pettingzoo.utils.conversions import parallel_to_aec

from sumo_grid.envs.base import DrivingEnv
from sumo_grid.envs.gym_single import register_scenarios
from sumo_grid.envs.registry import (
    SIMULATORS,
    Simulator,
    get_simulator,
    make_env,
    register_simulator,
    unregister_simulator,
)
from sumo_grid.scenario import Scenario
from sumo_grid.scenario.shipped import shipped_scenarios


def parallel_env(scenario: Scenario | str | Path = "4lane", simulator: str = "sumo",
                 **kwargs: Any) -> DrivingEnv:
    """The PettingZoo ParallelEnv, as ``module.parallel_env(**kwargs)`` in PettingZoo;
    the same as ``make_env`` (``seed``, ``render_mode``, ``backend`` and overrides)."""
    return make_env(scenario, simulator, **kwargs)


def env(scenario: Scenario | str | Path = "4lane", simulator: str = "sumo",
        **kwargs: Any) -> AECEnv:
    """The AEC form (agents act in turn), by PettingZoo's own ``parallel_to_aec``."""
    return parallel_to_aec(parallel_env(scenario, simulator, **kwargs))


GYM_IDS = register_scenarios(shipped_scenarios())
"""Gymnasium ids registered on import, e.g. ``sumo_grid/4lane-v0``."""

__all__ = ["GYM_IDS", "SIMULATORS", "DrivingEnv", "Simulator", "env", "get_simulator",
           "make_env", "parallel_env", "register_simulator", "unregister_simulator"]
