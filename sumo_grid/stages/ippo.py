"""Stage ``ippo``: train the heterogeneous population with Independent PPO on the scenario's
reward (the one the recordings carry and every table judges), then show how it drives next
to the random policy and IDLE (lane occupancy table and plot, crashes, speed, general
return: ``stages.demonstrators.judge``). Off with ``record.demonstrators=drivers``.

Writes ``ippo/policies/<agent>/`` (each final learner, a policy folder for
``sumo_grid.load_policy``), ``ippo/checkpoints/update_NNNNNN/<agent>/`` (the kept
checkpoints, for the recordings), ``resume.pt``, ``updates.csv`` and ``tensorboard/``."""

from __future__ import annotations

import dataclasses
from typing import Any

from sumo_grid.envs.pool import EnvPool
from sumo_grid.pipeline import StageContext, stage
from sumo_grid.rl import training as lockstep
from sumo_grid.rl.resume import run_key
from sumo_grid.rollout.evaluation import env_spec
from sumo_grid.seeding import evaluation_seeds
from sumo_grid.stages import demonstrators


@stage("ippo", inputs=("scenario", "simulator", "backend", "seed", "ippo"),
       off_when=demonstrators.ippo_off)
def run(ctx: StageContext) -> dict[str, Any]:
    """Train every learner for ``ippo.updates`` updates, evaluate against random."""
    cfg, icfg = ctx.cfg, ctx.cfg.ippo
    n_envs = lockstep.n_processes(icfg.n_envs)
    with EnvPool(env_spec(cfg, icfg.duration), n_envs) as pool:
        training = lockstep.train(icfg, pool, ctx.dir, seed=int(cfg.seed),
                                  key=run_key(cfg, icfg), trainer="ippo",
                                  progress=cfg.progress)
        training["reward"] = dataclasses.asdict(pool.scenario.reward)
        policies = lockstep.checkpoint_policies(ctx.dir, int(icfg.updates))
        judged = demonstrators.judge(
            pool, "ippo", {a: policies[a] for a in pool.possible_agents},
            evaluation_seeds(int(cfg.seed), int(icfg.eval_episodes)),
            deterministic=bool(icfg.eval_deterministic), out=ctx.dir,
            title=f"IPPO lane occupancy, {cfg.scenario} ({cfg.simulator}), "
                  f"{icfg.updates} updates")
    return {"training": training, **judged, "n_envs": n_envs,
            "training_key": run_key(cfg, icfg)}
