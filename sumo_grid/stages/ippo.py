"""Stage ``ippo``: train the heterogeneous population with Independent PPO on the scenario's
reward (the one the recordings carry and every table judges), then show how it drives next
to the random policy and IDLE (lane occupancy table and plot, crashes, speed, general
return).

Writes ``ippo/policies/<agent>/`` (each final learner, a policy folder for
``sumo_grid.load_policy``), ``ippo/checkpoints/update_NNNNNN/<agent>/`` (the kept
checkpoints, for the recordings), ``resume.pt``, ``updates.csv`` and ``tensorboard/``."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from typing import Any

import pandas as pd
from omegaconf import OmegaConf

from sumo_grid.atomic import write_text_atomic
from sumo_grid.envs.pool import EnvPool
from sumo_grid.pipeline import StageContext, stage
from sumo_grid.policies import RandomPolicy
from sumo_grid.policies.builtin import builtin_team
from sumo_grid.report.population import (
    agent_table,
    lane_counts_table,
    own_lane_margin,
    plot_agent_occupancy,
)
from sumo_grid.rl import training as lockstep
from sumo_grid.rollout import metrics
from sumo_grid.rollout.evaluation import env_spec, team_episodes, team_of
from sumo_grid.scenario import load_scenario
from sumo_grid.seeding import evaluation_seeds

# Settings that change what training does; ``updates`` and ``checkpoints`` are left out so
# that a longer run continues from a shorter one's ``resume.pt``.
_NOT_TRAINING = ("updates", "checkpoints", "eval_episodes", "eval_deterministic")


def training_key(cfg) -> str:
    """Identifies the inputs a resumed run must share with the interrupted one."""
    section = {k: v for k, v in OmegaConf.to_container(cfg.ippo, resolve=True).items()
               if k not in _NOT_TRAINING}
    section["n_envs"] = lockstep.n_processes(cfg.ippo.n_envs)
    # The reward trained on is the scenario's: a resumed run must share it.
    reward = dataclasses.asdict(load_scenario(str(cfg.scenario)).reward)
    blob = json.dumps({"scenario": cfg.scenario, "reward": reward, "simulator": cfg.simulator,
                       "backend": cfg.backend, "seed": cfg.seed, "ippo": section},
                      sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


@stage("ippo", inputs=("scenario", "simulator", "backend", "seed", "ippo"))
def run(ctx: StageContext) -> dict[str, Any]:
    """Train every learner for ``ippo.updates`` updates, evaluate against random."""
    cfg, icfg = ctx.cfg, ctx.cfg.ippo
    n_envs = lockstep.n_processes(icfg.n_envs)
    with EnvPool(env_spec(cfg, icfg.duration), n_envs) as pool:
        training = lockstep.train(icfg, pool, ctx.dir, seed=int(cfg.seed),
                                  key=training_key(cfg), trainer="ippo",
                                  progress=cfg.progress)
        training["reward"] = dataclasses.asdict(pool.scenario.reward)
        agents, scenario = list(pool.possible_agents), pool.scenario
        policies = lockstep.checkpoint_policies(ctx.dir, int(icfg.updates))
        teams = {"ippo": {a: policies[a] for a in agents},
                 "random": team_of(RandomPolicy(), agents),
                 "idle": builtin_team("idle", scenario)}
        seeds = evaluation_seeds(int(cfg.seed), int(icfg.eval_episodes))
        tables = {name: team_episodes(pool, team, seeds,
                                      deterministic=bool(icfg.eval_deterministic)
                                      ).assign(policy=name)
                  for name, team in teams.items()}
    lanes = scenario.lanes
    episodes = pd.concat(list(tables.values()), ignore_index=True)
    episodes.to_csv(ctx.dir / "evaluation.csv", index=False)
    summaries = {name: metrics.summarise_by(t, scenario, ["agent"]) for name, t in tables.items()}
    preferred = {a.name: a.preferred_lane if a.preferred_lane is not None else -1
                 for a in scenario.population.agents}
    table = agent_table(summaries, preferred, lanes)
    write_text_atomic(ctx.dir / "lane_occupancy.md", table + "\n")
    write_text_atomic(ctx.dir / "lane_counts.md",
                      lane_counts_table(tables["ippo"], preferred, lanes) + "\n")
    plot_agent_occupancy(summaries["ippo"], preferred, lanes, ctx.dir / "lane_occupancy.png",
                         f"IPPO lane occupancy, {cfg.scenario} ({cfg.simulator}), "
                         f"{icfg.updates} updates")
    print(table)
    ours, rnd, idle = summaries["ippo"], summaries["random"], summaries["idle"]
    checks = {
        "own_lane_most": all((own_lane_margin(m, preferred[a]) or 0) > 0
                             for a, m in ours.items()),
        "fewer_crashes_than_random": all(
            ours[a]["crash_rate"]["mean"] < rnd[a]["crash_rate"]["mean"] for a in ours),
        "faster_than_random": all((ours[a]["mean_speed"]["mean"] or 0)
                                  > (rnd[a]["mean_speed"]["mean"] or 0) for a in ours),
    }
    # The demonstrators' expert bar (metrics.EXPERT_BAR), every agent.
    bar = {a: metrics.expert_checks(m["lane_occupancy_sumo"][preferred[a]],
                                    m["crash_rate"]["mean"], m["mean_speed"]["mean"],
                                    rnd[a]["mean_speed"]["mean"]) for a, m in ours.items()}
    checks |= {
        f"own_lane_share_at_least_{metrics.EXPERT_BAR['own_lane']}":
            all(b["own_lane"] for b in bar.values()),
        f"crash_rate_at_most_{metrics.EXPERT_BAR['crash_rate']}":
            all(b["crash_rate"] for b in bar.values()),
    }
    # ... and the third: a general return (normalised, as every table computes it)
    # above IDLE's on the same reward.
    checks["general_return_above_idle"] = all(
        ours[a]["return"]["mean"] > idle[a]["return"]["mean"] for a in ours)
    checks["expert"] = all(b["expert"] for b in bar.values())
    print("population checks: " + ", ".join(f"{k}={v}" for k, v in checks.items()))
    return {"training": training, "evaluation": summaries, "checks": checks,
            "eval_seeds": seeds, "n_envs": n_envs, "training_key": training_key(cfg)}
