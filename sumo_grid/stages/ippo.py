"""Stage ``ippo``: train the heterogeneous population with Independent PPO on the scenario's
reward (the one the recordings carry and every table judges), then show how it drives next
to the random policy and IDLE (lane occupancy table and plot, crashes, speed, general
return: ``stages.demonstrators.judge``). Off with ``record.demonstrators=drivers``.

Writes ``ippo/policies/<agent>/`` (each final learner, a policy folder for
``sumo_grid.load_policy``), ``ippo/checkpoints/update_NNNNNN/<agent>/`` (the kept
checkpoints, for the recordings), ``resume.pt``, ``updates.csv`` and ``tensorboard/``."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from typing import Any

from omegaconf import OmegaConf

from sumo_grid.envs.pool import EnvPool
from sumo_grid.pipeline import StageContext, stage
from sumo_grid.rl import training as lockstep
from sumo_grid.rollout.evaluation import env_spec
from sumo_grid.scenario import load_scenario
from sumo_grid.seeding import evaluation_seeds
from sumo_grid.stages import demonstrators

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


@stage("ippo", inputs=("scenario", "simulator", "backend", "seed", "ippo"),
       off_when=demonstrators.ippo_off)
def run(ctx: StageContext) -> dict[str, Any]:
    """Train every learner for ``ippo.updates`` updates, evaluate against random."""
    cfg, icfg = ctx.cfg, ctx.cfg.ippo
    n_envs = lockstep.n_processes(icfg.n_envs)
    with EnvPool(env_spec(cfg, icfg.duration), n_envs) as pool:
        training = lockstep.train(icfg, pool, ctx.dir, seed=int(cfg.seed),
                                  key=training_key(cfg), trainer="ippo",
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
            "training_key": training_key(cfg)}
