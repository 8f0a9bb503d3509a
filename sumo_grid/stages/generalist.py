"""Stage ``generalist``: PPO on GRID's rescaled general reward R_g only, one policy shared
by every controlled vehicle (parameter sharing), without access to the true rewards.

Rewards: the learner-side relabelling hook (``sumo_grid.rl.general_reward_hook``) evaluates
``GeneralReward.from_file(DIR/grid/model)`` once per update for all the transitions of
all vehicles. The run's simulator decides where it trains and which recordings GRID was
fitted on (``simulator=highway``: the twin, from the twin's recordings).

Writes ``generalist/policy/`` (``sumo_grid.load_policy``), the training folder (resume,
TensorBoard with env steps on the x-axis, ``updates.csv``) and ``table.md``: the
generalist next to the IPPO demonstrators and IDLE on the evaluation seeds, all scored on
the ground-truth general reward.
"""

from __future__ import annotations

from typing import Any

from sumo_grid.envs.pool import EnvPool
from sumo_grid.grid import GeneralReward
from sumo_grid.pipeline import StageContext, stage
from sumo_grid.policies.folder import load_policy
from sumo_grid.policies.team import LearnerMap, load_team
from sumo_grid.report.tables import publish_tables
from sumo_grid.rl import training
from sumo_grid.rl.general_reward_hook import GeneralRewardRelabel
from sumo_grid.rl.ppo_settings import ppo_settings
from sumo_grid.rollout import builtin_team
from sumo_grid.rollout.evaluation import env_spec, evaluate_run, team_of
from sumo_grid.stages.resume import run_key
from sumo_grid.study.layout import RunLayout

LEARNER = "generalist"


@stage("generalist", inputs=("scenario", "simulator", "backend", "seed", "ippo", "generalist",
                             "evaluate"), after=("ippo", "grid"))
def run(ctx: StageContext) -> dict[str, Any]:
    """Train the generalist on R_g, then evaluate it, the demonstrators and IDLE."""
    cfg, gcfg = ctx.cfg, ctx.cfg.generalist
    ppo = ppo_settings(cfg.ippo, gcfg.ppo, learners="shared")
    n_envs = training.n_processes(cfg.ippo.n_envs)
    layout = RunLayout(ctx.run_dir)
    relabel = GeneralRewardRelabel(GeneralReward.from_file(layout.grid_model))
    grid_print = layout.fingerprint("grid").read_text().strip()
    with EnvPool(env_spec(cfg, gcfg.duration), n_envs) as pool:
        agents = list(pool.possible_agents)
        summary = training.train(ppo, pool, ctx.dir / "training", seed=int(cfg.seed),
                                 key=run_key(cfg, ppo, grid_print),
                                 learners=LearnerMap.shared(agents, LEARNER),
                                 relabel=relabel, trainer="generalist",
                                 progress=bool(cfg.progress),
                                 policy_dirs={LEARNER: layout.policy("generalist")})
    generalist = load_policy(layout.policy("generalist"))
    summaries, episodes, scenario, seeds = evaluate_run(cfg, lambda pool: {
        "GRID generalist": team_of(generalist, agents),
        "IPPO demonstrators": load_team(ctx.run_dir),
        "IDLE": builtin_team("idle", pool.scenario)})
    caption = (f"GRID generalist vs the IPPO demonstrators and IDLE, {cfg.scenario} "
               f"({cfg.simulator}), {len(seeds)} evaluation seeds, every controlled vehicle "
               f"driven by the policy; return = ground-truth general reward normalised to "
               f"[0, 1] per step; mean ± s.e. over vehicle-episodes; {summary['env_steps']} "
               f"training env steps")
    publish_tables(ctx.dir, summaries, episodes, scenario.lanes, caption)
    g, demo = summaries["GRID generalist"], summaries["IPPO demonstrators"]
    targets = {
        "entropy_at_least_1.9_bits": (g["entropy_bits"]["mean"] or 0.0) >= 1.9,
        "length_at_least_demonstrators": g["length"]["mean"] >= demo["length"]["mean"],
        "return_at_least_demonstrators": g["return"]["mean"] >= demo["return"]["mean"],
    }
    print("generalist targets: " + ", ".join(f"{k}={v}" for k, v in targets.items()))
    return {"training": summary, "evaluation": summaries, "targets": targets,
            "eval_seeds": seeds, "grid_calls": relabel.calls, "grid_rows": relabel.rows,
            "policy": layout.relative(layout.policy("generalist")),
            "simulator": str(cfg.simulator)}
