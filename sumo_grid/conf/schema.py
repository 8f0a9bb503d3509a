"""Typed configuration of a run (Hydra structured configs: a typo fails loudly).

Stages add their own section here; every field has a docstring, cleanrl-style.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from hydra.core.config_store import ConfigStore


@dataclass
class RolloutConfig:
    """The ``rollout`` stage: built-in policies rolled out in the scenario."""

    episodes: int = 3
    """Episodes per policy."""
    policies: list[str] = field(default_factory=lambda: ["idle", "random"])
    """Built-in policies (see ``sumo_grid.eval.policies``)."""
    duration: float | None = None
    """Episode length override in seconds (None: the scenario's)."""


@dataclass
class RunConfig:
    """A whole run: which scenario and simulator, where results go, which stages run."""

    scenario: str = "4lane"
    """Scenario name (looked up in scenarios/) or path to a scenario XML file."""
    simulator: str = "sumo"
    """Simulator that training and recording use: sumo or highway."""
    backend: str = "libsumo"
    """SUMO backend: libsumo (fast, one per process) or traci."""
    seed: int = 0
    """One seed for everything: random, numpy, torch and SUMO's --seed."""
    out: str = "runs/${scenario}-${simulator}-seed${seed}"
    """Run directory; each stage writes into out/<stage>/."""
    stages: list[str] = field(default_factory=list)
    """Stages to run, in pipeline order; empty runs all of them."""
    force: bool = False
    """Rerun stages even when their inputs have not changed."""
    progress: bool = True
    """Show progress bars."""
    rollout: RolloutConfig = field(default_factory=RolloutConfig)


def register() -> None:
    """Register the schema with Hydra's ConfigStore (idempotent)."""
    ConfigStore.instance().store(name="run_schema", node=RunConfig)
