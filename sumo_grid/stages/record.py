"""Stage ``record``: roll out the demonstrators (``record.demonstrators``: the ippo
stage's checkpoints or the rule-based drivers, ``stages.demonstrators``) and write the
recordings GRID learns from, as Parquet shards under ``out/record/`` (layout:
``sumo_grid.data.writer``); with the drivers, also their expert bar (``judge``)."""

from __future__ import annotations

import hashlib
from typing import Any

import numpy as np
import pandas as pd
from tqdm import tqdm

from sumo_grid.data import RecordingWriter, plan_shards, read_recordings
from sumo_grid.envs.pool import EnvPool
from sumo_grid.pipeline import StageContext, stage
from sumo_grid.rl import training as lockstep
from sumo_grid.rollout import run_episodes
from sumo_grid.rollout.evaluation import env_spec
from sumo_grid.scenario import load_scenario
from sumo_grid.seeding import evaluation_seeds
from sumo_grid.stages import demonstrators
from sumo_grid.stages.demonstrators import Demonstrators
from sumo_grid.study.layout import RunLayout


@stage("record", inputs=("scenario", "simulator", "backend", "seed", "ippo", "record"),
       after=("ippo",))
def run(ctx: StageContext) -> dict[str, Any]:
    """Record ``record.episodes`` episodes from each demonstrator level (resumable)."""
    cfg, rcfg = ctx.cfg, ctx.cfg.record
    source = demonstrators.of_run(cfg, ctx.run_dir)
    meta = {"run_id": f"{cfg.scenario}-{cfg.simulator}-seed{cfg.seed}-{source.ident}",
            "simulator": str(cfg.simulator), "scenario": str(cfg.scenario),
            "scenario_version": load_scenario(cfg.scenario).version,
            "checkpoints": source.levels, "episodes_per_checkpoint": int(rcfg.episodes),
            "deterministic": bool(rcfg.deterministic)} | source.manifest()
    plan = plan_shards(source.levels, int(rcfg.episodes), int(rcfg.episodes_per_shard),
                       int(cfg.seed))
    writer = RecordingWriter(ctx.dir, meta, plan)
    pending = writer.pending()
    if pending:
        with EnvPool(env_spec(cfg, rcfg.duration), lockstep.n_processes(cfg.ippo.n_envs)) as pool:
            loaded: dict[int, dict[str, Any]] = {}
            for shard in tqdm(pending, desc="record", unit="shard", disable=not cfg.progress):
                if shard.checkpoint not in loaded:
                    loaded = {shard.checkpoint: source.team(shard.checkpoint, pool.scenario)}
                rows = []
                for ep_rows in run_episodes(pool, loaded[shard.checkpoint], list(shard.seeds),
                                            deterministic=bool(rcfg.deterministic),
                                            rng_salt=shard.checkpoint):
                    rows += ep_rows
                for r in rows:  # run_episodes numbers the shard's episodes from 0
                    r["episode"] = shard.episodes[r["episode"]]
                writer.write(shard, rows)
    frame = read_recordings(ctx.dir)
    lanes = load_scenario(cfg.scenario).lanes
    sum_error = float(np.abs(frame["general_reward"] + frame["specific_reward"]
                             - frame["reward"]).max())
    occupancy = _occupancy_by_checkpoint(frame, lanes)
    (ctx.dir / "lane_occupancy_by_checkpoint.md").write_text(
        occupancy.to_markdown(index=False, floatfmt=".2f") + "\n")
    digest = hashlib.sha256()
    for f in sorted((ctx.dir / "shards").glob("*.parquet")):
        digest.update(f.read_bytes())
    experts = record_experts(ctx, meta, source)
    out = {"rows": len(frame), "shards": len(plan), "checkpoints": source.levels,
           "rows_per_checkpoint": {int(k): int(v) for k, v in
                                   frame.groupby("checkpoint").size().items()},
           "episodes_per_checkpoint": int(rcfg.episodes),
           "max_abs_general_plus_specific_minus_reward": sum_error,
           "run_id": meta["run_id"], "sha256": digest.hexdigest(),
           "folder": "record/shards", "expert": experts} | source.manifest()
    if source.kind == "drivers":  # the ippo stage, which judges IPPO, is off
        out["drivers"] = judge_drivers(ctx, source)
    return out


def judge_drivers(ctx: StageContext, source: Demonstrators) -> dict[str, Any]:
    """The drivers at the expert demonstrations' level against the expert bar, on the
    ippo stage's evaluation seeds and mode (``ippo.eval_episodes``); the tables in
    ``record/drivers/``."""
    cfg = ctx.cfg
    out = ctx.dir / "drivers"
    out.mkdir(exist_ok=True)
    with EnvPool(env_spec(cfg, cfg.ippo.duration), lockstep.n_processes(cfg.ippo.n_envs)
                 ) as pool:
        return demonstrators.judge(
            pool, "drivers", source.team(source.final, pool.scenario),
            evaluation_seeds(int(cfg.seed), int(cfg.ippo.eval_episodes)),
            deterministic=bool(cfg.ippo.eval_deterministic), out=out,
            title=f"Rule-based drivers' lane occupancy, {cfg.scenario} ({cfg.simulator}), "
                  f"epsilon {source.epsilons[source.final]:g}")


def _occupancy_by_checkpoint(frame: pd.DataFrame, lanes: int) -> pd.DataFrame:
    """Share of on-road steps in each lane, per (checkpoint, agent): where agents overlap."""
    on_road = frame[~frame["crashed"]]
    counts = on_road.groupby(["checkpoint", "agent", "lane"]).size().unstack(fill_value=0)
    counts = counts.reindex(columns=range(lanes), fill_value=0)
    shares = counts.div(counts.sum(axis=1), axis=0)
    shares.columns = [f"lane {k}" for k in shares.columns]
    return shares.reset_index()


EXPERT_SEED_SHIFT = 5_000
"""Expert episodes use the record seeds of run ``seed + 5000``: traffic apart from the
recordings GRID learns from (and from every other run seed below 5000)."""


def record_experts(ctx: StageContext, meta: dict[str, Any], source: Demonstrators
                   ) -> dict[str, Any]:
    """The separate, tagged set of expert demonstrations for BC and AIRL: episodes of the
    FINAL level (``record.expert_episodes``), in ``record/expert/`` with its own
    manifest, so the level mix under ``record/shards`` that GRID reads is unchanged."""
    cfg, rcfg = ctx.cfg, ctx.cfg.record
    episodes = int(rcfg.expert_episodes)
    if episodes < 1:
        return {"episodes": 0}
    final = source.final
    folder = RunLayout(ctx.run_dir).expert_demonstrations
    plan = plan_shards([final], episodes, int(rcfg.episodes_per_shard),
                       int(cfg.seed) + EXPERT_SEED_SHIFT)
    writer = RecordingWriter(folder, meta | {"tag": "expert", "checkpoints": [final],
                                             "episodes_per_checkpoint": episodes}, plan)
    pending = writer.pending()
    if pending:
        with EnvPool(env_spec(cfg, rcfg.duration), lockstep.n_processes(cfg.ippo.n_envs)) as pool:
            team = source.team(final, pool.scenario)
            for shard in tqdm(pending, desc="record experts", unit="shard",
                              disable=not cfg.progress):
                rows = [r for ep in run_episodes(pool, team, list(shard.seeds),
                                                 deterministic=bool(rcfg.deterministic),
                                                 rng_salt=EXPERT_SEED_SHIFT)
                        for r in ep]
                for r in rows:
                    r["episode"] = shard.episodes[r["episode"]]
                writer.write(shard, rows)
    frame = read_recordings(folder)
    return {"episodes": episodes, "rows": len(frame), "checkpoint": final,
            "folder": "record/expert/shards"}
