"""Stage ``baselines``: the BC and AIRL generalists of the GRID paper, learnt from the
expert demonstrations (the final IPPO population, ``DIR/record/expert/``, all agents
pooled, the same rows for both), each one policy shared by every controlled vehicle.

- BC (``sumo_grid.rl.bc``): the actor of an SB3 MlpPolicy [256, 256] fitted by
  cross-entropy, early stopping on held-out episodes; ``baselines/bc/policy/``.
- AIRL (``sumo_grid.rl.airl``): the generator PPO (the IPPO settings) starts from BC and
  learns from log D - log(1 - D); before each generator update the discriminator takes
  ``disc_steps`` minibatch steps on the expert rows against the transitions just
  collected. ``baselines/airl/policy/`` and the learnt reward g in
  ``baselines/airl/reward/`` (safetensors + JSON).

Both train in the run's simulator. Each is a ``study.methods`` record of this stage whose
``trainer`` the stage calls (a new baseline: its trainer and its record). ``table.md``:
the baselines next to the demonstrators, scored on the ground-truth general reward on the
evaluation seeds.
"""

from __future__ import annotations

import importlib
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
import torch

from sumo_grid.data import read_recordings
from sumo_grid.envs import common
from sumo_grid.envs.pool import EnvPool
from sumo_grid.pipeline import StageContext, stage
from sumo_grid.policies.folder import load_policy, policy_kwargs, save_policy
from sumo_grid.policies.team import LearnerMap
from sumo_grid.report.tables import publish_tables
from sumo_grid.rl import training
from sumo_grid.rl.airl import (
    Airl,
    AirlDiscriminator,
    Transitions,
    save_reward,
    transitions_from_rows,
)
from sumo_grid.rl.bc import build_policy
from sumo_grid.rl.bc import train_bc as train_bc_policy
from sumo_grid.rl.ppo_settings import ppo_settings
from sumo_grid.rl.resume import run_key
from sumo_grid.rl.trajectory import RolloutBatch
from sumo_grid.rollout.evaluation import env_spec, evaluate_run, team_of
from sumo_grid.scenario import Scenario, load_scenario
from sumo_grid.stages.demonstrators import expert_label, expert_team
from sumo_grid.study import methods
from sumo_grid.study.layout import RunLayout
from sumo_grid.study.methods import METHODS, Method

LEARNER = "airl"


def expert_rows(ctx: StageContext):
    """The expert demonstrations the record stage wrote (``record.expert_episodes``)."""
    folder = RunLayout(ctx.run_dir).expert_demonstrations
    if not (folder / "shards").is_dir():
        raise RuntimeError(f"no expert demonstrations in {folder}: set record.expert_episodes "
                           "> 0 and rerun the record stage (stages=[record])")
    return read_recordings(folder)


def _log_pi(policy: Any, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """log pi(a|s) of a live SB3 policy, (rows,) float64, without gradients."""
    with torch.no_grad():
        dist = policy.get_distribution(torch.as_tensor(obs, dtype=torch.float32))
        return dist.log_prob(torch.as_tensor(actions)).double().numpy()


class AirlReward:
    """AIRL as a relabelling hook: discriminator steps on (expert, these transitions),
    then the generator's reward log D - log(1 - D) = f - log pi for these transitions."""

    def __init__(self, airl: Airl, expert: Transitions, policy: Any, steps: int) -> None:
        self.airl, self.expert, self.policy, self.steps = airl, expert, policy, int(steps)
        self.last: dict[str, float] = {}

    def __call__(self, learner: str, batch: RolloutBatch) -> np.ndarray:
        generated = Transitions(batch.obs, batch.actions, batch.next_obs,
                                batch.terminated | batch.truncated, batch.terminated)
        # The policy that collected the batch is the current one: its log pi on the
        # expert rows and the batch's behaviour log pi define D. The expert's is taken on
        # the rows the minibatches draw: with 5120 demonstrations, log pi of all 595k
        # expert rows at every update took most of its 5-6 s of learning.
        policy, expert = self.policy, self.expert

        def expert_lp(rows: np.ndarray) -> np.ndarray:
            return _log_pi(policy, expert.obs[rows], expert.actions[rows])

        self.last = self.airl.update(self.expert, expert_lp, generated, batch.log_probs,
                                     self.steps)
        return self.airl.reward(generated, batch.log_probs)

    def after_update(self, update: int, batches: dict, policies: dict[str, Any]
                     ) -> dict[str, float]:
        """Follow the live policy (the next batch's behaviour policy); log D's figures."""
        self.policy = policies[LEARNER]
        return self.last

    def state_dict(self) -> dict[str, Any]:
        """The discriminator and its optimiser, for ``resume.pt``."""
        return {"disc": self.airl.disc.state_dict(),
                "optimiser": self.airl.optimiser.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Continue with a saved discriminator."""
        self.airl.disc.load_state_dict(state["disc"])
        self.airl.optimiser.load_state_dict(state["optimiser"])


@dataclass(frozen=True)
class Demonstrations:
    """What a baseline's trainer (``Method.trainer``) is called with: the run and the
    expert demonstrations, all agents pooled."""

    ctx: StageContext
    layout: RunLayout
    scenario: Scenario
    frame: pd.DataFrame
    """The expert rows (``record.expert_episodes``)."""
    obs: np.ndarray
    """(rows, *observation shape) float32."""
    actions: np.ndarray
    """(rows,) int64."""
    groups: np.ndarray
    """(rows,) the episode of each row (held-out splits keep episodes whole)."""
    n_envs: int
    """Environments in parallel for a trainer that drives the environment."""


def train_bc(d: Demonstrations) -> dict[str, Any]:
    """BC: an SB3 MlpPolicy's actor fitted by cross-entropy; its policy folder."""
    cfg, bc_cfg = d.ctx.cfg, d.ctx.cfg.baselines.bc
    obs_space = common.observation_space(d.scenario)
    policy = build_policy(obs_space, len(common.Action), list(bc_cfg.net_arch),
                          policy_kwargs(list(bc_cfg.net_arch), cfg.ippo.obs_scale),
                          seed=int(cfg.seed))
    fit = train_bc_policy(d.obs, d.actions, policy, groups=d.groups,
                          learning_rate=float(bc_cfg.learning_rate),
                          batch_size=int(bc_cfg.batch_size), epochs=int(bc_cfg.epochs),
                          val_fraction=float(bc_cfg.val_fraction),
                          patience=int(bc_cfg.patience), seed=int(cfg.seed),
                          progress=bool(cfg.progress))
    save_policy(d.layout.policy("bc"), fit.policy, scenario=d.scenario,
                trained_in=str(cfg.simulator), trainer="bc", extra=fit.summary())
    return fit.summary()


def train_airl(d: Demonstrations) -> dict[str, Any]:
    """AIRL: the generator PPO starts from its prior (BC) and learns from the
    discriminator; its policy folder and the learnt reward."""
    cfg, acfg, layout = d.ctx.cfg, d.ctx.cfg.baselines.airl, d.layout
    obs_space = common.observation_space(d.scenario)
    prior = load_policy(layout.policy(METHODS["airl"].prior))
    ppo = ppo_settings(cfg.ippo, acfg.ppo, learners="shared")
    disc = AirlDiscriminator(obs_space.shape, len(common.Action), float(ppo.gamma),
                             list(acfg.hidden), cfg.ippo.obs_scale, bool(acfg.absorbing))
    airl = Airl(disc, float(acfg.learning_rate), int(acfg.batch_size), int(cfg.seed))
    hook = AirlReward(airl, transitions_from_rows(d.frame, obs_space.shape), prior.module,
                      int(acfg.disc_steps))
    record_print = layout.fingerprint("record").read_text().strip()
    with EnvPool(env_spec(cfg, cfg.baselines.duration), d.n_envs) as pool:
        agents = list(pool.possible_agents)
        summary = training.train(ppo, pool, layout.training("airl"), seed=int(cfg.seed),
                                 key=run_key(cfg, ppo, record_print + str(acfg)),
                                 learners=LearnerMap.shared(agents, LEARNER),
                                 relabel=hook, init={LEARNER: prior}, trainer="airl",
                                 progress=bool(cfg.progress),
                                 policy_dirs={LEARNER: layout.policy("airl")})
    save_reward(layout.airl_reward, disc,
                extra={"trained_with": layout.relative(layout.policy("airl")),
                       "env_steps": summary["env_steps"]})
    return {"training": summary, "discriminator": hook.last}


def trainer_of(method: Method) -> Callable[[Demonstrations], dict[str, Any]]:
    """The function named by a baseline's ``Method.trainer`` (``module:function``)."""
    module, _, name = str(method.trainer).partition(":")
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as err:
        raise ValueError(f"baseline {method.name}: its trainer {method.trainer!r} does not "
                         f"load ({err}); fix its study.methods record") from None


def with_priors(chosen: list[str], records: list[Method]) -> list[Method]:
    """The records to train for ``chosen``, in study order: each chosen baseline and the
    prior of this stage it starts from (AIRL needs BC)."""
    names = {m.name: m for m in records}
    wanted, todo = set(), list(chosen)
    while todo:
        name = todo.pop()
        if name not in wanted:
            wanted.add(name)
            prior = names[name].prior
            if prior in names:
                todo.append(prior)
    return [m for m in records if m.name in wanted]


@stage("baselines", inputs=("scenario", "simulator", "backend", "seed", "ippo", "baselines",
                            "evaluate"), after=("ippo", "record"))
def run(ctx: StageContext) -> dict[str, Any]:
    """Fit the chosen baselines (BC, AIRL) and evaluate them next to the demonstrators.

    The baselines are ``study.methods``' records of this stage, each trained by its
    record's trainer, a prior before what starts from it."""
    cfg, bcfg = ctx.cfg, ctx.cfg.baselines
    layout = RunLayout(ctx.run_dir)
    records = methods.trained_by("baselines")
    chosen = [str(m) for m in bcfg.methods]
    unknown = sorted(set(chosen) - {m.name for m in records})
    if unknown:
        raise ValueError(f"baselines.methods: unknown {unknown}; choose from "
                         f"{', '.join(m.name for m in records)}")
    scenario = load_scenario(cfg.scenario)
    obs_space = common.observation_space(scenario)
    frame = expert_rows(ctx)
    obs = np.stack([np.asarray(o, dtype=np.float32) for o in frame["obs"]]).reshape(
        (len(frame), *obs_space.shape))
    torch.set_num_threads(max(1, int(cfg.ippo.torch_threads)))
    demos = Demonstrations(ctx, layout, scenario, frame, obs,
                           frame["action"].to_numpy(np.int64),
                           frame["episode"].to_numpy(np.int64),
                           training.n_processes(cfg.ippo.n_envs))
    out: dict[str, Any] = {"expert_rows": len(frame),
                           "expert_episodes": int(frame["episode"].nunique())}
    trained = with_priors(chosen, records)
    for m in records:  # a baseline not trained leaves no policy for evaluate to find
        if m not in trained:
            shutil.rmtree(layout.method_dir(m), ignore_errors=True)
    for m in trained:
        out[m.name] = trainer_of(m)(demos)
    policies = {m.label: load_policy(layout.policy(m)) for m in trained if m.name in chosen}
    summaries, episodes, _, seeds = evaluate_run(cfg, lambda pool: {
        **{name: team_of(p, pool.possible_agents) for name, p in policies.items()},
        expert_label(cfg): expert_team(cfg, ctx.run_dir, pool.scenario)})
    labels = list(policies)
    names = (", ".join(labels[:-1]) + " and " + labels[-1] if len(labels) > 1
             else labels[0] if labels else "No baselines")
    caption = (f"{names} generalists vs the {expert_label(cfg)}, {cfg.scenario} "
               f"({cfg.simulator}), {len(seeds)} evaluation seeds, every controlled vehicle "
               f"driven by the policy; {out['expert_episodes']} expert episodes "
               f"({len(frame)} agent-steps); return = ground-truth general reward "
               f"normalised to [0, 1] per step; mean ± s.e. over vehicle-episodes")
    publish_tables(ctx.dir, summaries, episodes, scenario.lanes, caption)
    return out | {"evaluation": summaries, "eval_seeds": seeds,
                  "policies": {m.name: layout.relative(layout.policy(m)) for m in trained},
                  "airl_reward": layout.relative(layout.airl_reward)}
