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
class IppoConfig:
    """The ``ippo`` stage: one SB3 PPO learner per agent, stepped in lockstep (FACTS.md)."""

    updates: int = 30
    """PPO updates of every learner; each update follows ``n_steps`` lockstep steps."""
    n_steps: int = 2048
    """Lockstep decisions per environment between updates (SB3's ``n_steps``)."""
    batch_size: int = 256
    """Minibatch size of the PPO update."""
    n_epochs: int = 10
    """Passes over each learner's rollout per update."""
    learning_rate: float = 3e-4
    """Adam learning rate."""
    gamma: float = 0.95
    """Discount factor."""
    gae_lambda: float = 0.95
    """GAE lambda (SB3's default)."""
    ent_coef: float = 0.05
    """Entropy bonus coefficient."""
    clip_range: float = 0.2
    """PPO clipping (SB3's default)."""
    vf_coef: float = 0.5
    """Value loss coefficient (SB3's default)."""
    max_grad_norm: float = 0.5
    """Gradient clipping (SB3's default)."""
    net_arch: list[int] = field(default_factory=lambda: [64, 64])
    """Hidden layers of the policy and value networks (SB3's MlpPolicy default)."""
    n_envs: int | None = None
    """Environments in parallel, one process each (libsumo: one simulation per process);
    None: the machine's CPU count."""
    torch_threads: int = 1
    """Torch threads of the learning process (small MLPs gain nothing from more)."""
    checkpoints: list[int] = field(default_factory=lambda: [0, 1, 3, 10, 30, 100, 300, 1000])
    """Update counts after which every learner's weights are kept (0: the initial policy);
    counts above ``updates`` are ignored and the final update is always kept."""
    duration: float | None = None
    """Training episode length override in seconds (None: the scenario's)."""
    train_reward: dict[str, float] = field(default_factory=dict)
    """Reward coefficients used while TRAINING only, e.g. ``{lane_preference: 0.5}``
    (names of the scenario's <reward> attributes). Evaluation and recordings always use
    the scenario's own coefficients, so the recorded rewards stay the ground truth; only
    the behaviour that produces the recordings changes. Empty: the scenario's."""
    obs_scale: list[float] | None = None
    """Per-feature-column factors (presence, x, y, vx, vy) by which the POLICY multiplies
    its observation before its networks (a fixed, untrained scaling inside the policy);
    the environment's observation, checkpoints and recordings stay raw. None: unscaled."""
    learners: str = "per_agent"
    """Agent-to-learner mapping (``sumo_grid.rl.learners``): per_agent (Independent PPO,
    one learner per agent), shared (one learner for all agents) or group (agents with the
    same preferred lane or route share a learner)."""
    eval_episodes: int = 10
    """Evaluation episodes of the final population and of the random policy."""
    eval_deterministic: bool = False
    """Evaluate with the most likely action instead of sampling."""


@dataclass
class RecordConfig:
    """The ``record`` stage: rollouts of saved checkpoints, as Parquet shards for GRID."""

    checkpoints: list[int] = field(default_factory=list)
    """Update counts to record from; empty: every checkpoint the ``ippo`` stage kept, the
    early exploratory ones included (the paper's practice, FACTS.md)."""
    episodes: int = 10
    """Episodes recorded from each checkpoint."""
    episodes_per_shard: int = 5
    """Episodes per Parquet shard: the most a kill can lose."""
    deterministic: bool = False
    """Record the most likely action instead of sampling from the policy."""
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
    ippo: IppoConfig = field(default_factory=IppoConfig)
    record: RecordConfig = field(default_factory=RecordConfig)


def register() -> None:
    """Register the schema with Hydra's ConfigStore (idempotent)."""
    ConfigStore.instance().store(name="run_schema", node=RunConfig)
