"""Which learner drives which agent, and how a learner is built.

A ``LearnerMap`` assigns every agent of a scenario to a learner by name. Each learner has
its own parameters and optimiser; every agent mapped to it feeds it its transitions.

- ``LearnerMap.per_agent(agents)``: one learner per agent (Independent PPO; the learner
  is named after its agent).
- ``LearnerMap.shared(agents, name)``: one learner for every controlled vehicle
  (parameter sharing: the generalist, BC/AIRL generators, fine-tuned policies).
- ``LearnerMap.by_preference(scenario)``: agents with the same preferred lane and route
  share a learner, named ``lane_<k>``, ``route_<edges>``, ``lane_<k>+route_<edges>`` or
  ``no_preference`` (parameters shared within a group, independent across groups).

Config key ``ippo.learners``: ``per_agent`` (default) | ``shared`` | ``group``.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from gymnasium import spaces

from sumo_grid.rl.policy import NeuralPolicy, policy_kwargs
from sumo_grid.rl.sb3_adapter import PpoLearner, new_ppo
from sumo_grid.scenario.population import preference_key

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


def build_learner(cfg: Any, obs_space: spaces.Space, act_space: spaces.Space, seed: int,
                  init: NeuralPolicy | None = None) -> PpoLearner:
    """A PPO learner from the PPO settings in ``cfg`` (``IppoConfig``'s fields).

    With ``init`` the learner takes that policy's architecture and weights (a warm start;
    its optimiser starts afresh); otherwise ``cfg.net_arch`` / ``cfg.obs_scale`` with
    initial weights that depend on ``seed`` only.
    """
    if init is not None:
        meta = init.meta
        kwargs = policy_kwargs(meta["net_arch"], meta.get("obs_scale"),
                               meta.get("activation", "tanh"))
        if tuple(meta["observation"]["shape"]) != tuple(obs_space.shape):
            raise ValueError(f"the initial policy observes {meta['observation']['shape']}, "
                             f"the environment gives {list(obs_space.shape)}")
    else:
        kwargs = policy_kwargs(cfg.net_arch, getattr(cfg, "obs_scale", None))
    model = new_ppo(obs_space, act_space, kwargs, seed=seed, batch_size=int(cfg.batch_size),
                    learning_rate=float(cfg.learning_rate), n_epochs=int(cfg.n_epochs),
                    gamma=float(cfg.gamma), gae_lambda=float(cfg.gae_lambda),
                    clip_range=float(cfg.clip_range), ent_coef=float(cfg.ent_coef),
                    vf_coef=float(cfg.vf_coef), max_grad_norm=float(cfg.max_grad_norm))
    learner = PpoLearner(model)
    if init is not None:
        learner.load_weights(init.module.state_dict())
    return learner

