"""Who drives which vehicle: the map from agents to learners, and the one way to load a
run's IPPO team.

A ``LearnerMap`` says which learner (one policy) drives each agent: one per agent (IPPO),
one shared by all (a generalist), or one per preference group (``ippo.learners=group``);
a training folder keeps it as ``learners.json``. ``load_team`` reads a run's final IPPO
population through it, so every caller sees group learners alike.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sumo_grid.policies.folder import load_policy
from sumo_grid.scenario.population import preference_key
from sumo_grid.study.layout import RunLayout

KINDS = ("per_agent", "shared", "group")


@dataclass(frozen=True)
class LearnerMap:
    """Agent name -> learner name, in the scenario's agent order."""

    pairs: tuple[tuple[str, str], ...]

    @classmethod
    def per_agent(cls, agents: Iterable[str]) -> LearnerMap:
        """One learner per agent, named after it."""
        return cls(tuple((a, a) for a in agents))

    @classmethod
    def shared(cls, agents: Iterable[str], name: str = "shared") -> LearnerMap:
        """One learner, ``name``, for every agent."""
        return cls(tuple((a, name) for a in agents))

    @classmethod
    def by_preference(cls, scenario: Any) -> LearnerMap:
        """Agents with the same preference share a learner: the same preferred lane AND
        the same preferred route (``scenario.population.preference_key``), drawn or not."""
        return cls(tuple((spec.name, preference_key(spec))
                         for spec in scenario.population.agents))

    @classmethod
    def from_config(cls, kind: str, scenario: Any, name: str = "shared") -> LearnerMap:
        """The mapping that config value ``kind`` names, over the scenario's agents."""
        agents = [a.name for a in scenario.population.agents]
        if kind == "per_agent":
            return cls.per_agent(agents)
        if kind == "shared":
            return cls.shared(agents, name)
        if kind == "group":
            return cls.by_preference(scenario)
        raise ValueError(f"unknown learner mapping {kind!r}; choose one of {', '.join(KINDS)}")

    @property
    def agents(self) -> list[str]:
        """Every mapped agent, in order."""
        return [a for a, _ in self.pairs]

    @property
    def learners(self) -> list[str]:
        """Learner names, in order of first appearance."""
        return list(dict.fromkeys(learner for _, learner in self.pairs))

    def __getitem__(self, agent: str) -> str:
        for a, learner in self.pairs:
            if a == agent:
                return learner
        raise KeyError(f"agent {agent!r} is not mapped to a learner; mapped: {self.agents}")

    def agents_of(self, learner: str) -> list[str]:
        """The agents that ``learner`` drives."""
        return [a for a, name in self.pairs if name == learner]

    def check_covers(self, agents: Iterable[str]) -> None:
        """Refuse a mapping that leaves out an agent of the environment."""
        missing = [a for a in agents if a not in self.agents]
        if missing:
            raise ValueError(f"agents {missing} have no learner in {self.pairs}")

    def to_json(self) -> str:
        """Written beside a training folder's checkpoints as ``learners.json``."""
        return json.dumps({"agents": dict(self.pairs)}, indent=2)

    @classmethod
    def from_json(cls, text: str) -> LearnerMap:
        """Read what ``to_json`` wrote."""
        return cls(tuple(json.loads(text)["agents"].items()))


def load_team(run_dir: Path) -> dict[str, Any]:
    """The run's final IPPO population, agent -> its policy (agents sharing a learner
    share one policy object, so the runner batches them)."""
    layout = RunLayout(run_dir)
    mapping = LearnerMap.from_json(layout.learners_json.read_text())
    loaded = {name: load_policy(layout.expert_policy(name)) for name in mapping.learners}
    return {a: loaded[mapping[a]] for a in mapping.agents}
