"""Recordings: schema, round trip, atomic shards under a simulated crash, resume without
duplicates. Rows come from real SUMO episodes (random policy, short episodes)."""

from __future__ import annotations

import hashlib

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from sumo_grid.data import columns, plan_shards, read_recordings
from sumo_grid.data import writer as writer_mod
from sumo_grid.data.schema import SCHEMA_VERSION
from sumo_grid.data.writer import RecordingWriter
from sumo_grid.envs.common import REWARD_COMPONENTS
from sumo_grid.envs.pool import EnvPool, EnvSpec
from sumo_grid.grid import GridDataset
from sumo_grid.policies import RandomPolicy
from sumo_grid.rollout import run_episodes

META = {"run_id": "test-run", "simulator": "sumo", "scenario": "4lane"}
REQUIRED = ["run_id", "simulator", "scenario", "checkpoint", "seed", "episode", "t", "agent",
            "p", "obs", "action", "reward", "general_reward", "specific_reward",
            *[f"rc_{k}" for k in REWARD_COMPONENTS], "lane", "preferred_lane", "speed",
            "crashed", "terminated", "truncated"]


@pytest.fixture(scope="module")
def pool():
    with EnvPool(EnvSpec("4lane", "sumo", {"duration": 6}), 1) as p:
        yield p


def record(pool, root, plan, fail_on=None):
    """Write every pending shard of ``plan``; ``fail_on`` = shard index to crash inside."""
    w = RecordingWriter(root, META, plan)
    actors = dict.fromkeys(pool.possible_agents, RandomPolicy())
    for i, shard in enumerate(w.pending()):
        if fail_on is not None and i == fail_on:
            raise KeyboardInterrupt("simulated kill")
        rows = []
        for ep_rows in run_episodes(pool, actors, list(shard.seeds), deterministic=False,
                                    rng_salt=shard.checkpoint):
            rows += ep_rows
        for r in rows:  # run_episodes numbers episodes within the shard
            r["episode"] = shard.episodes[r["episode"]]
        w.write(shard, rows)
    return w


def test_round_trip_schema_and_arrays(pool, tmp_path):
    plan = plan_shards([0, 3], episodes=2, per_shard=1, seed=0)
    record(pool, tmp_path, plan)
    frame = read_recordings(tmp_path)
    assert all(c in frame.columns for c in REQUIRED)
    assert list(frame.columns) == columns()
    assert set(frame["checkpoint"]) == {0, 3}
    assert np.allclose(frame["general_reward"] + frame["specific_reward"], frame["reward"])
    assert not frame.duplicated(["checkpoint", "episode", "t", "p"]).any()
    # Plain pandas reads it without our code, with the same rows.
    plain = pd.read_parquet(tmp_path / "shards")
    assert len(plain) == len(frame)
    meta = pq.read_schema(next((tmp_path / "shards").glob("*.parquet"))).metadata
    assert int(meta[b"sumo_grid.schema_version"]) == SCHEMA_VERSION
    manifest = (tmp_path / "manifest.json").read_text()
    assert '"complete": true' in manifest
    one = read_recordings(tmp_path, checkpoints=[3], agents=["agent_1"])
    assert set(one["p"]) == {1} and set(one["checkpoint"]) == {3}
    # GRID's view of the same rows: one way from recordings to a dataset.
    data = GridDataset.from_recordings(tmp_path, checkpoints=[3])
    assert data.s.shape[1] == 25 and data.s.dtype == np.float32
    assert len(data) == len(read_recordings(tmp_path, checkpoints=[3]))
    assert np.array_equal(data.r, frame.loc[frame["checkpoint"] == 3, "reward"].astype(np.float32))
    assert data.n_actions == 5 and len(np.unique(data.groups)) == 2  # 2 episodes
    assert len(read_recordings(tmp_path, simulators=["highway"])) == 0


def test_kill_loses_at_most_one_shard_and_rerun_completes(pool, tmp_path, monkeypatch):
    plan = plan_shards([0], episodes=3, per_shard=1, seed=1)
    record(pool, tmp_path / "whole", plan)
    real_write = writer_mod.pq.write_table
    calls = {"n": 0}

    def crash_mid_write(table, where, **kw):
        calls["n"] += 1
        if calls["n"] == 2:  # the second shard dies half-written
            real_write(table.slice(0, len(table) // 2), where, **kw)
            raise KeyboardInterrupt("simulated kill during the write")
        return real_write(table, where, **kw)

    monkeypatch.setattr(writer_mod.pq, "write_table", crash_mid_write)
    with pytest.raises(KeyboardInterrupt):
        record(pool, tmp_path / "killed", plan)
    monkeypatch.setattr(writer_mod.pq, "write_table", real_write)
    shard_dir = tmp_path / "killed" / "shards"
    visible = sorted(p.name for p in shard_dir.glob("*.parquet"))
    assert len(visible) == 1  # the finished shard; the half-written one is not visible
    assert not list(shard_dir.glob(".*"))  # and its temporary file is gone
    assert len(read_recordings(tmp_path / "killed")) > 0  # what is there reads fine
    # A kill between shards, then a rerun: completes, no duplicates, same bytes.
    record(pool, tmp_path / "killed", plan)
    again = read_recordings(tmp_path / "killed")
    whole = read_recordings(tmp_path / "whole")
    assert not again.duplicated(["checkpoint", "episode", "t", "p"]).any()
    pd.testing.assert_frame_equal(again, whole)
    for f in (tmp_path / "whole" / "shards").glob("*.parquet"):
        other = tmp_path / "killed" / "shards" / f.name
        assert hashlib.sha256(f.read_bytes()).digest() == \
            hashlib.sha256(other.read_bytes()).digest()


def test_rerun_after_kill_between_shards(pool, tmp_path):
    plan = plan_shards([0, 1], episodes=1, per_shard=1, seed=2)
    with pytest.raises(KeyboardInterrupt):
        record(pool, tmp_path, plan, fail_on=1)
    assert len(list((tmp_path / "shards").glob("*.parquet"))) == 1
    w = record(pool, tmp_path, plan)
    assert not w.pending()
    frame = read_recordings(tmp_path)
    assert set(frame["checkpoint"]) == {0, 1}
    assert not frame.duplicated(["checkpoint", "episode", "t", "p"]).any()


def test_a_different_plan_replaces_old_shards(pool, tmp_path):
    record(pool, tmp_path, plan_shards([0], episodes=1, per_shard=1, seed=0))
    record(pool, tmp_path, plan_shards([5], episodes=1, per_shard=1, seed=0))
    assert set(read_recordings(tmp_path)["checkpoint"]) == {5}


def test_plan_is_validated():
    with pytest.raises(ValueError, match="episodes"):
        plan_shards([0], episodes=0, per_shard=1, seed=0)
    plan = plan_shards([10, 0], episodes=5, per_shard=2, seed=0)
    assert [(s.checkpoint, s.episodes) for s in plan] == [
        (0, (0, 1)), (0, (2, 3)), (0, (4,)), (10, (0, 1)), (10, (2, 3)), (10, (4,))]
    assert plan[0].seeds == plan[3].seeds[:2] or plan[0].seeds == plan[3].seeds
