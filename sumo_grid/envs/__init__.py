"""Multi-agent driving environments: SUMO and its highway-env twin, one contract.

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
from sumo_grid.scenario import Scenario, load_scenario
from sumo_grid.scenario.shipped import shipped_scenarios

SIMULATORS = ("sumo", "highway")
ENV_OPTIONS = ("backend", "gui", "render_mode", "traffic")


def make_env(scenario: Scenario | str | Path, simulator: str = "sumo", seed: int | None = None,
             **overrides: Any) -> DrivingEnv:
    """Build a PettingZoo ParallelEnv for ``scenario`` in ``simulator`` ("sumo"/"highway").

    ``overrides`` are environment options (``backend="traci"``, ``render_mode``, for SUMO
    ``gui=True`` (sumo-gui, needs a display), and for the
    twin ``traffic="auto"`` (default: compiled unless the road splits), ``"compiled"``,
    ``"batched"`` or ``"upstream"``: its background's model) or
    scenario settings (see ``Scenario.with_overrides``: ``duration=10``, ``agents=2``...).
    """
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    options = {k: overrides.pop(k) for k in ENV_OPTIONS if k in overrides}
    scenario = scenario.with_overrides(**overrides)
    if simulator == "sumo":
        from sumo_grid.envs.sumo import SumoEnv

        if "traffic" in options:
            raise TypeError("traffic= applies to simulator='highway' only (SUMO's background "
                            "is SUMO's own)")

        return SumoEnv(scenario, seed=seed, **options)
    if simulator == "highway":
        try:
            from sumo_grid.envs.highway import HighwayEnv
        except ImportError as err:  # pragma: no cover - until the twin lands
            raise NotImplementedError("the highway-env twin is not available yet") from err
        for key in ("backend", "gui"):
            if key in options:
                raise TypeError(f"{key}= applies to simulator='sumo' only")
        return HighwayEnv(scenario, seed=seed, **options)
    raise ValueError(f"simulator={simulator!r}; use one of {SIMULATORS}")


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

__all__ = ["GYM_IDS", "SIMULATORS", "DrivingEnv", "env", "make_env", "parallel_env"]
