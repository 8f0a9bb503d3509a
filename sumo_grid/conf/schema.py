"""Typed configuration of a run (Hydra structured configs: a typo fails loudly).

Stages add their own section here; every field has a docstring, cleanrl-style.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import PurePath
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import OmegaConf

from sumo_grid.study import methods


@dataclass
class RolloutConfig:
    """The ``rollout`` stage: built-in policies rolled out in the scenario."""

    episodes: int = 3
    """Episodes per policy."""
    policies: list[str] = field(default_factory=lambda: ["idle", "random"])
    """Built-in policies (``sumo_grid.policies.BUILTIN``): idle, faster, random,
    lane_keeping, careful, overtaking."""
    duration: float | None = None
    """Episode length override in seconds (None: the scenario's)."""


@dataclass
class IppoConfig:
    """The ``ippo`` stage: one SB3 PPO learner per agent, stepped in lockstep (the paper's
    demonstrators)."""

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
    overlap: bool = False
    """Collect the next rollout while the learner runs the PPO epochs on the last one (one
    update of policy lag, as in APPO; ``sumo_grid.rl.training``); false: lockstep, the
    environments wait while the learner learns. Every learner of the study (IPPO,
    generalists, AIRL, fine-tuning) follows this setting. Off by default: with as many
    environments as cores (the stages' placement) the learner thread takes its time from
    the environments: on 2 cores overlap measured no faster than lockstep, and its stale
    rollouts learnt less per update over the first 8 (``docs/results/ippo_throughput.md``).
    It can pay with cores to spare."""
    checkpoints: list[int] = field(default_factory=lambda: [0, 1, 3, 10, 30, 100, 300, 1000])
    """Update counts after which every learner's weights are kept (0: the initial policy);
    counts above ``updates`` are ignored and the final update is always kept."""
    duration: float | None = None
    """Training episode length override in seconds (None: the scenario's)."""
    obs_scale: list[float] | None = None
    """Per-feature-column factors (presence, x, y, vx, vy) by which the POLICY multiplies
    its observation before its networks (a fixed, untrained scaling inside the policy);
    the environment's observation, checkpoints and recordings stay raw. None: unscaled."""
    learners: str = "per_agent"
    """Agent-to-learner mapping (``sumo_grid.policies.team.LearnerMap``): per_agent
    (Independent PPO, one learner per agent), shared (one learner for all agents) or group
    (agents with the same preferred lane and route share a learner, e.g.
    ``lane_2+route_ramp``)."""
    eval_episodes: int = 10
    """Evaluation episodes of the final population and of the random policy."""
    eval_deterministic: bool = False
    """Evaluate with the most likely action instead of sampling."""


@dataclass
class RecordConfig:
    """The ``record`` stage: rollouts of saved checkpoints, as Parquet shards for GRID."""

    checkpoints: list[int] = field(default_factory=list)
    """Update counts to record from; empty: every checkpoint the ``ippo`` stage kept, the
    early exploratory ones included (the paper's practice: data that covers
    exploration and expert behaviour)."""
    episodes: int = 10
    """Episodes recorded from each checkpoint."""
    episodes_per_shard: int = 5
    """Episodes per Parquet shard: the most a kill can lose."""
    deterministic: bool = False
    """Record the most likely action instead of sampling from the policy."""
    duration: float | None = None
    """Episode length override in seconds (None: the scenario's)."""
    expert_episodes: int = 20
    """Episodes of the FINAL population recorded as a separate, tagged set of expert
    demonstrations (``DIR/record/expert/``) for BC and AIRL; GRID's checkpoint mix is
    not changed by it. The paper used 1000; 0 records none."""
    demonstrators: str = "ippo"
    """Who is recorded: ``ippo`` (the ippo stage's checkpoints) or ``drivers`` (rule-based
    preference drivers, ``policies.drivers.Overtaking`` per agent with its preferred lane,
    mixed with random actions at the ``epsilons`` levels; the ippo stage is then not run
    and BC and AIRL imitate the drivers)."""
    epsilons: list[float] = field(default_factory=lambda: [1.0, 0.5, 0.25, 0.1, 0.05, 0.0])
    """With ``demonstrators=drivers``: the share of uniformly random actions at each
    recorded level, standing in for IPPO's checkpoints from untrained to final (the
    recordings' ``checkpoint`` column holds the level's index); the expert
    demonstrations use the last level."""


def _simulators() -> tuple[str, ...]:
    """The simulators there are (``envs.SIMULATORS``, the one list)."""
    from sumo_grid.envs import SIMULATORS

    return tuple(SIMULATORS)


@dataclass
class EvaluateConfig:
    """The ``evaluate`` stage: every policy of the run in both simulators."""

    episodes: int = 20
    """Evaluation seeds per policy, the same in every simulator; the paper used 50."""
    simulators: list[str] = field(default_factory=lambda: list(_simulators()))
    """Simulators every policy is evaluated in, whichever trained it."""
    references: list[str] = field(default_factory=lambda: ["random", "idle", "crawler",
                                                           "careful", "overtaking"])
    """Built-in policies evaluated beside the learned ones (``policies.BUILTIN``; careful
    and overtaking are the rule-based drivers of ``policies.drivers``; the crawler and
    the ladder they form are the report's Sensitivity check)."""
    single_vehicle: bool = True
    """Also evaluate each generalist alone (agents=1: one car among the traffic)."""
    modes: list[str] = field(default_factory=lambda: ["greedy", "sampled"])
    """Evaluation modes, each a full evaluation on the same seeds: ``greedy`` takes each
    learned policy's most likely action, ``sampled`` draws it (one draw per vehicle and
    step from the episode's generators). ``results.parquet`` has a ``mode`` column. The
    stages' own evaluations (curves, checks) sample unless ``sampled`` is left out."""
    duration: float | None = None
    """Episode length override in seconds (None: the scenario's)."""
    n_envs: int | None = None
    """Environments in parallel, one process each; None: the machine's CPU count."""


@dataclass
class GridStageConfig:
    """The ``grid`` stage: GRID fitted to the run's recordings, judged on held-out episodes."""

    preset: str = "driving_median"
    """GRID preset (a file of ``sumo_grid/conf/grid/``) whose best seed is saved to
    ``DIR/grid/model`` and reported at the top of ``metrics.json``."""
    compare: list[str] = field(default_factory=list)
    """More presets fitted on the same split and reported under ``presets``."""
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    """GRID seeds of every preset; the best on held-out reconstruction is kept, and
    mean and worst over seeds are reported."""
    held_out: float = 0.2
    """Share of the recorded episodes held out (whole episodes) for the diagnostics."""
    split_seed: int | None = None
    """Seed of the episode split; None: the run's ``seed``."""
    checkpoints: list[int] | None = None
    """Recorded checkpoints to fit on; None: all of them."""
    overrides: dict[str, Any] = field(default_factory=dict)
    """GridConfig overrides applied to every preset (e.g. ``{epochs: 20}``); the budget
    presets use them to size the stage."""
    references: bool = True
    """Also fit the R_g network alone to the true general reward (the ceiling) and to
    R_p without agent identity (the pooled reference for ``pooled_lane_bias``), and save
    both as model folders (``grid/references/``) for the ceiling and pooled controls."""
    reward_range: str = "paper"
    """The range every generalist's reward is mapped onto (GRID's R_g, the oracle's, the
    ceiling's and the pooled one alike; ``sumo_grid.grid.rescaling``): paper ([-1, 1],
    the GRID paper's) or survival ([0, 1], highway-env's convention: every step alive
    earns something). The saved models carry it; ``diagnostics.md`` says what it pays."""
    plots: bool = True
    """Write the PNG figures."""


@dataclass
class PpoOverrides:
    """PPO settings of a study stage; a field left None takes the ``ippo`` section's value
    (the paper trains every PPO learner with the IPPO settings unless it says otherwise)."""

    updates: int | None = None
    """PPO updates; each follows ``n_steps`` lockstep decisions in every environment."""
    n_steps: int | None = None
    """Lockstep decisions per environment between updates."""
    batch_size: int | None = None
    """Minibatch size of the PPO update."""
    n_epochs: int | None = None
    """Passes over the rollout per update."""
    learning_rate: float | None = None
    """Adam learning rate."""
    ent_coef: float | None = None
    """Entropy bonus coefficient."""
    net_arch: list[int] | None = None
    """Hidden layers of a policy trained from scratch (warm starts keep their prior's)."""
    checkpoints: list[int] | None = None
    """Update counts whose weights are kept (the final one always is)."""


def generalist_controls() -> list[str]:
    """The generalist stage's controls: ``study.methods``' controls, in study order."""
    return [m.name for m in methods.controls()]


def baseline_methods() -> list[str]:
    """The baselines stage's methods: ``study.methods``' records of that stage."""
    return [m.name for m in methods.trained_by("baselines")]


def finetune_policies() -> list[str]:
    """The fine-tuning stage's policies: the keys of ``study.methods``' records, the
    fine-tuned priors first (study order), then those trained from scratch."""
    keyed = [m for m in methods.of_kind("finetune") if m.finetune_key]
    return [m.finetune_key for m in sorted(keyed, key=lambda m: m.prior is None)]


@dataclass
class GeneralistConfig:
    """The ``generalist`` stage: SB3 PPO on GRID's rescaled R_g only, one policy shared
    by every controlled vehicle, no access to the true rewards."""

    ppo: PpoOverrides = field(default_factory=lambda: PpoOverrides(updates=30))
    """PPO settings (unset fields: ``ippo``'s)."""
    duration: float | None = None
    """Training episode length override in seconds (None: the scenario's)."""
    controls: list[str] = field(default_factory=generalist_controls)
    """Controls trained beside the GRID generalist with its PPO settings, budget, seed
    and env, each on another reward mapped onto ``grid.reward_range``: oracle (the true
    general reward), ceiling (the grid stage's (s, a) fit of it) and pooled (its (s, a)
    fit of R_p without agent identity; ceiling and pooled need ``grid.references``).
    Empty: none."""


@dataclass
class BCConfig:
    """Behavioural Cloning (GRID paper's baseline: [256, 256], lr 1e-3, batch 2048, 500
    epochs)."""

    net_arch: list[int] = field(default_factory=lambda: [256, 256])
    """Hidden layers of the SB3 MlpPolicy whose actor is cloned."""
    learning_rate: float = 1e-3
    """Adam learning rate."""
    batch_size: int = 2048
    """Minibatch size."""
    epochs: int = 500
    """Most epochs; early stopping on held-out episodes usually ends sooner."""
    patience: int = 20
    """Epochs without a lower held-out loss before stopping."""
    val_fraction: float = 0.2
    """Share of the expert episodes held out for early stopping."""


@dataclass
class AirlConfig:
    """AIRL (Fu et al. 2018): generator PPO warm-started from BC, discriminator
    D = exp(f) / (exp(f) + pi), f = g(s, a) + gamma h(s') - h(s)."""

    ppo: PpoOverrides = field(default_factory=lambda: PpoOverrides(updates=20))
    """The generator's PPO settings (unset fields: ``ippo``'s, the paper's choice)."""
    hidden: list[int] = field(default_factory=lambda: [256, 256])
    """Hidden layers of g and of h."""
    learning_rate: float = 3e-4
    """Adam learning rate of the discriminator."""
    batch_size: int = 256
    """Discriminator minibatch (half expert, half generator rows)."""
    disc_steps: int = 50
    """Discriminator minibatch steps after each generator update."""
    absorbing: bool = False
    """Terminations lead to a learnt absorbing state (Discriminator-Actor-Critic,
    Kostrikov et al. 2019), so that a generator cannot escape a negative reward by
    crashing (``rl.airl``). Off: the paper's AIRL, every episode end treated alike."""


@dataclass
class BaselinesConfig:
    """The ``baselines`` stage: BC and AIRL generalists from the expert demonstrations
    (``record.expert_episodes``), each one policy shared by every controlled vehicle."""

    methods: list[str] = field(default_factory=baseline_methods)
    """Which baselines to train (``study.methods``' records of this stage, each with its
    trainer; a baseline's prior is trained with it: AIRL starts from BC)."""
    bc: BCConfig = field(default_factory=BCConfig)
    """Behavioural Cloning."""
    airl: AirlConfig = field(default_factory=AirlConfig)
    """AIRL."""
    duration: float | None = None
    """Training episode length override in seconds (None: the scenario's)."""


@dataclass
class PriorConfig:
    """KL-control settings of one prior (GRID paper: per-prior beta and learning rate)."""

    beta: float = 0.05
    """Weight of the KL term beta * (log pi_prior - log pi) (task reward: 1 per step in
    the held-out lane, unnormalised)."""
    learning_rate: float = 5e-5
    """Adam learning rate of the fine-tuned policy."""


@dataclass
class FinetuneConfig:
    """The ``finetune`` stage: KL-control fine-tuning of each prior to the held-out lane,
    and the Right Specialist from scratch, all with the same step budget."""

    policies: list[str] = field(default_factory=finetune_policies)
    """Which of grid, bc, airl, wrong, right to train."""
    ppo: PpoOverrides = field(default_factory=lambda: PpoOverrides(updates=6))
    """PPO settings shared by all five (unset fields: ``ippo``'s); the learning rate is
    the prior's below."""
    grid: PriorConfig = field(default_factory=lambda: PriorConfig(0.05, 5e-5))
    """The GRID generalist as prior."""
    bc: PriorConfig = field(default_factory=lambda: PriorConfig(0.2, 1e-3))
    """BC as prior."""
    airl: PriorConfig = field(default_factory=lambda: PriorConfig(0.2, 1e-5))
    """AIRL as prior."""
    wrong: PriorConfig = field(default_factory=lambda: PriorConfig(0.05, 5e-3))
    """The Wrong Specialist as prior."""
    right_learning_rate: float = 5e-4
    """The Right Specialist's learning rate (trained from scratch, no KL term)."""
    wrong_lane: int | None = None
    """The Wrong Specialist's lane (scenario numbering); None: the leftmost lane, the
    paper's lane 0."""
    wrong_updates: int = 20
    """PPO updates of a Wrong Specialist trained here, when no IPPO agent preferring
    ``wrong_lane`` passes the expert bar (own lane >= 0.7, crashes <= 0.35, faster than
    random)."""
    curve_every: int = 2
    """Updates between two points of the learning curves (update 0 included)."""
    curve_episodes: int = 4
    """Fixed evaluation seeds per curve point."""


@dataclass
class RunConfig:
    """A whole run: which scenario and simulator, where results go, which stages run."""

    scenario: str = "4lane"
    """Scenario name (looked up in scenarios/) or path to a scenario XML file."""
    simulator: str = "sumo"
    """Simulator that training and recording use: one of ``envs.SIMULATORS`` (sumo,
    highway)."""
    backend: str = "libsumo"
    """SUMO backend: libsumo (fast, one per process) or traci."""
    seed: int = 0
    """One seed for everything: random, numpy, torch and SUMO's --seed."""
    out: str = ("runs/${run_name:${scenario}}-${simulator}"
                "${population_tag:${record.demonstrators}}${budget_tag:${budget}}-seed${seed}")
    """Run directory; each stage writes into out/<stage>/ (a scenario given as a path
    names it by its file stem: runs/my_road-sumo-seed0; a run recording the rule-based
    drivers is runs/4lane-sumo-drivers-seed0; a budget other than the default is named
    too, runs/4lane-sumo-paper-seed0, so that it never replaces the default run)."""
    stages: list[str] = field(default_factory=list)
    """Stages to run, in pipeline order; empty runs all of them."""
    force: bool = False
    """Rerun stages even when their inputs have not changed."""
    budget: str = "default"
    """The budget preset this run was composed with (``budget=NAME`` picks one of
    sumo_grid/conf/budget/; the command line records its choice here)."""
    progress: bool | None = None
    """Show progress bars: true, false, or null (the default) for only when stderr is a
    terminal (the SUMO_GRID_PROGRESS environment variable, 1 or 0, decides a null too)."""
    executor: str = "local"
    """Where environment workers, evaluation seeds and the runs of a ``-m`` sweep live:
    local (processes of this machine) or ray (Ray actors and tasks; needs
    ``pip install "sumo_grid[ray]"``). Results do not depend on it."""
    ray_address: str | None = None
    """executor=ray: the Ray cluster to join (auto, ray://HOST:10001, HOST:6379); None:
    the one named by RAY_ADDRESS, else a new local Ray instance."""
    sweep_jobs: int | None = None
    """Runs of a ``-m`` sweep at once (each in its own process, or a Ray task of one CPU
    under executor=ray); None: one per CPU of this machine, or of the Ray cluster."""
    launcher: str = "process"
    """How a ``-m`` sweep's runs are started: process (a process of this machine each, or
    a Ray task under executor=ray) or ray (each whole run a Ray task declaring its CPUs,
    at ``ray_address``; its log streamed here and its bundle gathered into its run
    folder here, so cluster nodes need no shared filesystem)."""
    bundles: str | None = None
    """A folder of published bundles (a study's ``docs/results/<study>/runs``): a run
    whose bundle there matches its configuration is not rerun, and a finished run copies
    its bundle there (``sumo_grid.study.bundle``)."""
    rollout: RolloutConfig = field(default_factory=RolloutConfig)
    ippo: IppoConfig = field(default_factory=IppoConfig)
    record: RecordConfig = field(default_factory=RecordConfig)
    grid: GridStageConfig = field(default_factory=GridStageConfig)
    generalist: GeneralistConfig = field(default_factory=GeneralistConfig)
    baselines: BaselinesConfig = field(default_factory=BaselinesConfig)
    finetune: FinetuneConfig = field(default_factory=FinetuneConfig)
    evaluate: EvaluateConfig = field(default_factory=EvaluateConfig)


def run_name(scenario: str) -> str:
    """A scenario's name in a run directory: a shipped name as is, a path by its stem."""
    path = PurePath(scenario)
    return path.stem if scenario.endswith(".xml") or len(path.parts) > 1 else scenario


def population_tag(demonstrators: str) -> str:
    """The run directory's mark of its demonstrators: none for IPPO, ``-drivers`` else."""
    return "" if demonstrators == "ippo" else f"-{demonstrators}"


def budget_tag(budget: str) -> str:
    """The run directory's mark of its budget preset: none for the default, ``-NAME``
    else."""
    return "" if budget == "default" else f"-{budget}"


def register() -> None:
    """Register the schema with Hydra's ConfigStore (idempotent)."""
    OmegaConf.register_new_resolver("run_name", run_name, replace=True)
    OmegaConf.register_new_resolver("population_tag", population_tag, replace=True)
    OmegaConf.register_new_resolver("budget_tag", budget_tag, replace=True)
    ConfigStore.instance().store(name="run_schema", node=RunConfig)
