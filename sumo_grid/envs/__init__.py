"""Multi-agent driving environments: SUMO and its highway-env twin, one contract."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from sumo_grid.envs.base import DrivingEnv
from sumo_grid.scenario import Scenario, load_scenario

SIMULATORS = ("sumo", "highway")
ENV_OPTIONS = ("backend", "render_mode")


def make_env(scenario: Scenario | str | Path, simulator: str = "sumo", seed: int | None = None,
             **overrides: Any) -> DrivingEnv:
    """Build a PettingZoo ParallelEnv for ``scenario`` in ``simulator`` ("sumo"/"highway").

    ``overrides`` are environment options (``backend="traci"``, ``render_mode``) or
    scenario settings (see ``Scenario.with_overrides``: ``duration=10``, ``agents=2``...).
    """
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    options = {k: overrides.pop(k) for k in ENV_OPTIONS if k in overrides}
    scenario = scenario.with_overrides(**overrides)
    if simulator == "sumo":
        from sumo_grid.envs.sumo import SumoEnv

        return SumoEnv(scenario, seed=seed, **options)
    if simulator == "highway":
        try:
            from sumo_grid.envs.highway import HighwayEnv
        except ImportError as err:  # pragma: no cover - until the twin lands
            raise NotImplementedError("the highway-env twin is not available yet") from err
        if "backend" in options:
            raise TypeError("backend= applies to simulator='sumo' only")
        return HighwayEnv(scenario, seed=seed, **options)
    raise ValueError(f"simulator={simulator!r}; use one of {SIMULATORS}")


__all__ = ["SIMULATORS", "DrivingEnv", "make_env"]
