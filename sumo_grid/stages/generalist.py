"""Stage ``generalist``: PPO on GRID's rescaled general reward R_g only, one policy shared
by every controlled vehicle (parameter sharing), without access to the true rewards; and,
with exactly its PPO settings, budget, seed and env, the controls of
``generalist.controls``, each on another reward mapped onto the same range
(``grid.reward_range``):

- ``oracle``: the ground-truth general reward of each transition (the scenario's
  coefficients times the rollout's reward components; ``sumo_grid.grid.true_general``);
- ``ceiling``: R_g's network fitted alone to the true general reward (the grid stage's
  ``grid/references/ceiling``): what any (s, a) function of that size gives;
- ``pooled``: the same network fitted to R_p without agent identity
  (``grid/references/pooled``): GRID without disentangling.

Rewards: the learner-side relabelling hooks (``sumo_grid.rl.general_reward_hook``) evaluate
the reward once per update for all the transitions of all vehicles. The run's simulator
decides where they train and which recordings the rewards were fitted on
(``simulator=highway``: the twin, from the twin's recordings).

Writes ``generalist/policy/`` (``sumo_grid.load_policy``) and ``generalist/training/``
(resume, TensorBoard with env steps on the x-axis, ``updates.csv``), each control's
``generalist/<name>/policy/`` and ``generalist/<name>/training/`` (each resumes on its
own), and ``table.md``: the generalists next to the IPPO demonstrators and IDLE on the
evaluation seeds, all scored on the ground-truth general reward.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sumo_grid.envs.pool import EnvPool
from sumo_grid.grid import GeneralReward
from sumo_grid.grid.true_general import TrueGeneralReward
from sumo_grid.integrity import ArtifactError
from sumo_grid.pipeline import StageContext, stage
from sumo_grid.policies.folder import load_policy
from sumo_grid.policies.team import LearnerMap
from sumo_grid.report.tables import publish_tables
from sumo_grid.rl import training
from sumo_grid.rl.general_reward_hook import GeneralRewardRelabel, TrueGeneralRelabel
from sumo_grid.rl.ppo_settings import generalist_settings
from sumo_grid.rl.resume import generalist_key
from sumo_grid.rollout import builtin_team
from sumo_grid.rollout.evaluation import env_spec, evaluate_run, team_of
from sumo_grid.stages.demonstrators import expert_label, expert_team
from sumo_grid.study import methods
from sumo_grid.study.layout import RunLayout

LEARNER = "generalist"
"""The learner's name inside every training folder (one policy for every vehicle)."""


@dataclass(frozen=True)
class Generalist:
    """One PPO learner of the stage: its method record and where its reward comes from."""

    method: str
    """Its ``study.methods`` record (policy folder, label)."""
    control: str | None = None
    """Its record's ``control``: ``true_general`` (the oracle), ``reference_model`` (a
    reference model folder of its name), None (GRID's model)."""

    def source(self, layout: RunLayout) -> Path:
        """The run's file or folder its reward is read from."""
        if self.control == "true_general":
            return layout.oracle_reward
        if self.control == "reference_model":
            return layout.reference_model(self.method)
        return layout.grid_model

    def hook(self, layout: RunLayout, reward_range: str) -> GeneralRewardRelabel:
        """Its relabelling hook, mapping onto ``reward_range``."""
        path = self.source(layout)
        if self.control == "true_general":
            return TrueGeneralRelabel(TrueGeneralReward.load(path, reward_range))
        return GeneralRewardRelabel(GeneralReward.from_file(path, reward_range=reward_range))


def generalists() -> list[Generalist]:
    """The GRID generalist, then its controls (``study.methods``' records with a
    ``control``; ``generalist.controls`` picks those trained)."""
    return [Generalist(name, methods.METHODS[name].control)
            for name in methods.generalist_methods()]


def label(name: str) -> str:
    """A generalist's name in the stage's table (GRID's: "GRID generalist")."""
    return "GRID generalist" if name == "generalist" else methods.label(name)


@stage("generalist", inputs=("scenario", "simulator", "backend", "seed", "ippo", "generalist",
                             "evaluate"), after=("ippo", "grid"))
def run(ctx: StageContext) -> dict[str, Any]:
    """Train the generalist on R_g and its controls, then evaluate them, the
    demonstrators and IDLE."""
    cfg, gcfg = ctx.cfg, ctx.cfg.generalist
    ppo = generalist_settings(cfg)
    n_envs = training.n_processes(cfg.ippo.n_envs)
    layout = RunLayout(ctx.run_dir)
    # Not among the inputs: the grid stage's fingerprint, upstream of this one, holds it.
    reward_range = str(cfg.grid.reward_range)
    every = generalists()
    chosen = [g for g in every if g.method == "generalist" or g.method in list(gcfg.controls)]
    for g in every:  # a control switched off leaves no policy for evaluate to find
        if g not in chosen:
            shutil.rmtree(layout.method_dir(g.method), ignore_errors=True)
    hooks = {}
    for g in chosen:
        try:
            hooks[g.method] = g.hook(layout, reward_range)
        except ArtifactError as err:
            raise ArtifactError(g.source(layout), f"{g.method} learns from it, but it does "
                                f"not load ({err.problem})",
                                "run the grid stage with grid.references=true, or leave "
                                f"{g.method} out of generalist.controls") from None
    grid_print = layout.fingerprint("grid").read_text().strip()
    summaries_of: dict[str, dict[str, Any]] = {}
    with EnvPool(env_spec(cfg, gcfg.duration), n_envs) as pool:
        agents = list(pool.possible_agents)
        for g in chosen:
            summaries_of[g.method] = training.train(
                ppo, pool, layout.training(g.method), seed=int(cfg.seed),
                key=generalist_key(cfg, grid_print, g.method),
                learners=LearnerMap.shared(agents, LEARNER),
                relabel=hooks[g.method], trainer="generalist", progress=bool(cfg.progress),
                policy_dirs={LEARNER: layout.policy(g.method)})
    policies = {g.method: load_policy(layout.policy(g.method)) for g in chosen}
    demos = expert_label(cfg)
    summaries, episodes, scenario, seeds = evaluate_run(cfg, lambda pool: {
        **{label(name): team_of(p, agents) for name, p in policies.items()},
        demos: expert_team(cfg, ctx.run_dir, pool.scenario),
        "IDLE": builtin_team("idle", pool.scenario)})
    summary = summaries_of["generalist"]
    controls = [g.method for g in chosen if g.method != "generalist"]
    caption = (f"GRID generalist{' and its controls' if controls else ''} vs the "
               f"{demos} and IDLE, {cfg.scenario} ({cfg.simulator}), {len(seeds)} "
               f"evaluation seeds, every controlled vehicle driven by the policy; return = "
               f"ground-truth general reward normalised to [0, 1] per step; mean ± s.e. "
               f"over vehicle-episodes; {summary['env_steps']} training env steps each; "
               f"rewards learnt from mapped onto {reward_range}")
    publish_tables(ctx.dir, summaries, episodes, scenario.lanes, caption)
    g, demo = summaries["GRID generalist"], summaries[demos]
    targets = {
        "entropy_at_least_1.9_bits": (g["entropy_bits"]["mean"] or 0.0) >= 1.9,
        "length_at_least_demonstrators": g["length"]["mean"] >= demo["length"]["mean"],
        "return_at_least_demonstrators": g["return"]["mean"] >= demo["return"]["mean"],
    }
    print("generalist targets: " + ", ".join(f"{k}={v}" for k, v in targets.items()))
    grid_hook = hooks["generalist"]
    return {"training": summary, "evaluation": summaries, "targets": targets,
            "eval_seeds": seeds, "grid_calls": grid_hook.calls, "grid_rows": grid_hook.rows,
            "policy": layout.relative(layout.policy("generalist")),
            "reward_range": reward_range,
            "controls": {name: {"label": label(name), "reward": layout.relative(
                                    next(g for g in chosen if g.method == name).source(layout)),
                                "training": summaries_of[name],
                                "relabel_calls": hooks[name].calls,
                                "relabel_rows": hooks[name].rows,
                                "policy": layout.relative(layout.policy(name))}
                         for name in controls},
            "simulator": str(cfg.simulator)}
