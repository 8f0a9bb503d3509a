"""The simulators: one record each (``Simulator``), in ``SIMULATORS``, the one list that
everything naming a simulator reads (``make_env``, the command line's check, the
config's defaults, the evaluation recipe, the single-vehicle Gymnasium view, the report,
the examples and the scenario validator).

A record names its env class lazily (``"module:Class"``: ``import sumo_grid`` stays free
of libsumo and highway-env) and declares the keyword options its class takes beyond the
scenario, the seed and ``render_mode``; the class itself (a ``DrivingEnv``) declares what
it accepts (``check_scenario``) and the traffic contract (``background()``,
``background_lanes()``). A new simulator is its env class plus one
``register_simulator(Simulator(...))``.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sumo_grid.scenario import Scenario, load_scenario

if TYPE_CHECKING:
    from sumo_grid.envs.base import DrivingEnv


@dataclass(frozen=True)
class Simulator:
    """One simulator behind ``make_env``."""

    name: str
    """Its name (``simulator=`` of the config, ``make_env``'s argument, the results'
    ``simulator`` column)."""
    env: str
    """Its ``DrivingEnv`` class, ``"module:Class"`` (imported on first use)."""
    options: tuple[str, ...] = ()
    """Keyword options of the class beyond scenario, seed and ``render_mode``."""
    summary: str = ""
    """One line on what it is, for messages."""

    def env_class(self) -> type[DrivingEnv]:
        """The env class (imported here)."""
        module, _, name = self.env.partition(":")
        return getattr(importlib.import_module(module), name)

    def refusal(self, scenario: Scenario) -> str | None:
        """Why this simulator cannot drive ``scenario`` (None: it can)."""
        from sumo_grid.scenario import ScenarioError

        try:
            self.env_class().check_scenario(scenario)
        except ScenarioError as err:
            return err.problem
        return None


SIMULATORS: dict[str, Simulator] = {}
"""Every simulator by name, in registration order (tables list them in this order)."""


def register_simulator(sim: Simulator) -> Simulator:
    """Add ``sim`` to ``SIMULATORS``; returns it."""
    if ":" not in sim.env:
        raise ValueError(f"simulator {sim.name}: env {sim.env!r} is not 'module:Class'")
    SIMULATORS[sim.name] = sim
    return sim


def unregister_simulator(name: str) -> None:
    """Remove a simulator (tests that add a toy one take it away again)."""
    SIMULATORS.pop(name, None)


def get_simulator(name: str) -> Simulator:
    """The record of ``name``; ``ValueError`` naming the registered ones."""
    if name not in SIMULATORS:
        raise ValueError(f"simulator={name!r}; use one of {tuple(SIMULATORS)}")
    return SIMULATORS[name]


def make_env(scenario: Scenario | str | Path, simulator: str = "sumo",
             seed: int | None = None, **overrides: Any) -> DrivingEnv:
    """Build a PettingZoo ParallelEnv for ``scenario`` in a simulator of ``SIMULATORS``.

    ``overrides`` are the simulator's options (``Simulator.options``: for SUMO
    ``backend="traci"`` and ``gui=True`` (sumo-gui, needs a display); for the twin
    ``traffic="auto"`` (default: compiled unless the road splits), ``"compiled"``,
    ``"batched"`` or ``"upstream"``: its background's model), ``render_mode``, or
    scenario settings (see ``Scenario.with_overrides``: ``duration=10``, ``agents=2``...).
    An option of another simulator is refused, naming it.
    """
    sim = get_simulator(simulator)
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    options = {k: overrides.pop(k) for k in (*sim.options, "render_mode") if k in overrides}
    for key in overrides:
        owners = [s.name for s in SIMULATORS.values() if key in s.options]
        if owners:
            raise TypeError(f"{key}= applies to simulator={owners[0]!r} only"
                            + (f" ({sim.name}: {sim.summary})" if sim.summary else ""))
    scenario = scenario.with_overrides(**overrides)
    return sim.env_class()(scenario, seed=seed, **options)


for _sim in (
    Simulator("sumo", "sumo_grid.envs.sumo:SumoEnv", ("backend", "gui"),
              "SUMO's own background traffic"),
    Simulator("highway", "sumo_grid.envs.highway:HighwayEnv", ("traffic",),
              "the highway-env twin"),
):
    register_simulator(_sim)
