"""Stage ``rollout``: built-in policies in the scenario, as a first look and a baseline."""

from __future__ import annotations

from typing import Any

import pandas as pd
from tqdm import tqdm

from sumo_grid.envs import make_env
from sumo_grid.eval.policies import builtin
from sumo_grid.eval.rollout import rollout_episode, summarise
from sumo_grid.pipeline import StageContext, stage
from sumo_grid.seeding import evaluation_seeds


@stage("rollout", inputs=("scenario", "simulator", "backend", "seed", "rollout"))
def run(ctx: StageContext) -> dict[str, Any]:
    """Roll out each built-in policy for ``rollout.episodes`` evaluation seeds."""
    cfg = ctx.cfg
    overrides: dict[str, Any] = {}
    if cfg.rollout.duration is not None:
        overrides["duration"] = cfg.rollout.duration
    if cfg.simulator == "sumo":
        overrides["backend"] = cfg.backend
    env = make_env(cfg.scenario, simulator=cfg.simulator, **overrides)
    lanes = env.scenario.lanes
    seeds = evaluation_seeds(cfg.seed, cfg.rollout.episodes)
    rows = []
    policies = list(cfg.rollout.policies)
    try:
        bar = tqdm(total=len(policies) * len(seeds), desc="rollout", unit="ep",
                   disable=not cfg.progress)
        for name in policies:
            policy = builtin(name)
            for seed in seeds:
                for rec in rollout_episode(env, policy, seed):
                    rows.append({"policy": name, **rec.row(lanes)})
                bar.update()
        bar.close()
    finally:
        env.close()
    frame = pd.DataFrame(rows)
    frame.to_csv(ctx.dir / "episodes.csv", index=False)
    metrics = {name: summarise([r for r in rows if r["policy"] == name], lanes)
               for name in policies}
    table = summary_table(metrics, lanes)
    (ctx.dir / "table.md").write_text(table + "\n")
    print(table)
    return {"policies": metrics, "seeds": seeds, "simulator": cfg.simulator}


def summary_table(metrics: dict[str, dict[str, dict[str, Any]]], lanes: int) -> str:
    """Markdown table: one row per (policy, agent), return ± s.e., length, crashes, lanes."""
    rows = []
    for policy, agents in metrics.items():
        for agent, m in agents.items():
            rows.append({
                "policy": policy, "agent": agent,
                "return": f"{m['return']:.2f} ± {m['return_se']:.2f}",
                "length": f"{m['length']:.1f}", "crash rate": f"{m['crashed']:.2f}",
                "mean speed": f"{m['mean_speed']:.1f}",
                **{f"lane {k}": f"{m['lane_occupancy'][k]:.2f}" for k in range(lanes)},
            })
    return pd.DataFrame(rows).to_markdown(index=False)
