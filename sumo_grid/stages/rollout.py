"""Stage ``rollout``: built-in policies in the scenario, as a first look and a baseline."""

from __future__ import annotations

from typing import Any

import pandas as pd
from tqdm import tqdm

from sumo_grid.atomic import write_text_atomic
from sumo_grid.envs import make_env
from sumo_grid.pipeline import StageContext, stage
from sumo_grid.report.population import agent_table
from sumo_grid.rollout import builtin_team, metrics
from sumo_grid.rollout.evaluation import env_overrides, team_episodes
from sumo_grid.seeding import evaluation_seeds


@stage("rollout", inputs=("scenario", "simulator", "backend", "seed", "rollout"))
def run(ctx: StageContext) -> dict[str, Any]:
    """Roll out each built-in policy for ``rollout.episodes`` evaluation seeds."""
    cfg = ctx.cfg
    env = make_env(cfg.scenario, simulator=cfg.simulator,
                   **env_overrides(cfg, duration=cfg.rollout.duration))
    scenario = env.scenario
    seeds = evaluation_seeds(cfg.seed, cfg.rollout.episodes)
    policies = list(cfg.rollout.policies)
    tables = []
    try:
        bar = tqdm(total=len(policies) * len(seeds), desc="rollout", unit="ep",
                   disable=not cfg.progress)
        for name in policies:
            tables.append(team_episodes(env, builtin_team(name, scenario), seeds,
                                        deterministic=True, on_episode=bar.update
                                        ).assign(policy=name))
        bar.close()
    finally:
        env.close()
    frame = pd.concat(tables, ignore_index=True)
    frame.to_csv(ctx.dir / "episodes.csv", index=False)
    per_policy = {name: metrics.summarise_by(frame[frame["policy"] == name], scenario,
                                             ["agent"]) for name in policies}
    preferred = {a.name: a.preferred_lane if a.preferred_lane is not None else -1
                 for a in scenario.population.agents}
    table = agent_table(per_policy, preferred, scenario.lanes)
    write_text_atomic(ctx.dir / "table.md", table + "\n")
    print(table)
    return {"policies": {name: {"all": metrics.summarise(frame[frame["policy"] == name],
                                                        scenario),
                                "per_agent": per_policy[name]} for name in policies},
            "seeds": seeds, "simulator": cfg.simulator}
