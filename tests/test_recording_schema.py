"""Recording schema version 2: the route columns, and version-1 shards still readable.

Rows come from real SUMO episodes. The version-1 shard is a real recording rewritten the
way version 1 stored it (without the route columns, version 1 in the metadata): no code of
today writes one, so that is the only way to have one.
"""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest
from conftest import exit_near_split

import sumo_grid
from sumo_grid.data import columns, plan_shards, read_recordings
from sumo_grid.data.schema import ADDED, METADATA_PREFIX, SCHEMA_VERSION
from sumo_grid.data.writer import RecordingWriter
from sumo_grid.grid import GridDataset
from sumo_grid.policies import RandomPolicy
from sumo_grid.rollout import run_episodes

ROUTE_COLUMNS = ["preferred_route", "route", "on_preferred_route"]


def record(env, root, scenario_name: str) -> RecordingWriter:
    meta = {"run_id": "schema-test", "simulator": env.simulator, "scenario": scenario_name}
    plan = plan_shards([0], episodes=2, per_shard=1, seed=0)
    w = RecordingWriter(root, meta, plan)
    actors = dict.fromkeys(env.possible_agents, RandomPolicy())
    for shard in w.pending():
        rows = []
        for ep_rows in run_episodes(env, actors, list(shard.seeds), deterministic=False,
                                    rng_salt=0):
            rows += ep_rows
        for r in rows:
            r["episode"] = shard.episodes[r["episode"]]
        w.write(shard, rows)
    return w


@pytest.fixture(scope="module")
def exit_recording(tmp_path_factory):
    """Two short exit episodes with the agents' fronts 900 m along, 100 m before the split."""
    sc = exit_near_split()
    root = tmp_path_factory.mktemp("exit-rec")
    env = sumo_grid.make_env(sc, "sumo", seed=0, duration=8, density=0)
    try:
        record(env, root, "exit")
    finally:
        env.close()
    return root


def test_exit_recordings_carry_the_route_columns(exit_recording):
    frame = read_recordings(exit_recording)
    assert list(frame.columns) == columns() and SCHEMA_VERSION == 2
    prefs = frame.groupby("agent")["preferred_route"].first().to_dict()
    assert prefs == {"agent_0": "ramp", "agent_1": "ramp", "agent_2": "mainline",
                     "agent_3": "mainline"}
    assert set(frame["route"]) >= {"", "ramp", "mainline"}
    on = frame["on_preferred_route"].to_numpy()
    assert np.array_equal(on, (frame["route"] != "") & (frame["route"] == frame[
        "preferred_route"]))
    alive = ~frame["crashed"].to_numpy()
    assert np.array_equal(frame["rc_route_preference"].to_numpy()[alive], on[alive])
    meta = json.loads((exit_recording / "manifest.json").read_text())
    assert meta["schema_version"] == 2


def test_version_1_shards_are_read_with_the_route_columns_filled(exit_recording, tmp_path):
    (tmp_path / "shards").mkdir()
    new = read_recordings(exit_recording)
    for shard in sorted((exit_recording / "shards").glob("*.parquet")):
        table = pq.read_table(shard).drop_columns(ROUTE_COLUMNS)
        meta = dict(table.schema.metadata)
        meta[f"{METADATA_PREFIX}schema_version".encode()] = b"1"
        pq.write_table(table.replace_schema_metadata(meta), tmp_path / "shards" / shard.name)
    assert "route" not in pq.read_schema(next((tmp_path / "shards").iterdir())).names
    old = read_recordings(tmp_path)
    assert list(old.columns) == [c for c in columns() if c not in ROUTE_COLUMNS] + \
        ROUTE_COLUMNS
    assert (old["route"] == "").all() and (old["preferred_route"] == "").all()
    assert not old["on_preferred_route"].any()
    assert old["on_preferred_route"].dtype == bool
    shared = [c for c in columns() if c not in ROUTE_COLUMNS and c != "obs"]
    assert old[shared].equals(new[shared])
    # Asking for a route column of an old recording gives its filled-in value too.
    picked = read_recordings(tmp_path, columns=["route", "reward"], agents=["agent_1"])
    assert set(picked["route"]) == {""} and len(picked) == (new["agent"] == "agent_1").sum()
    # GRID reads old recordings as before.
    assert len(GridDataset.from_recordings(tmp_path).p) == len(new)
    assert ADDED[2].keys() == set(ROUTE_COLUMNS)


def test_a_mixed_folder_reads_each_shard_by_its_version(exit_recording, tmp_path):
    (tmp_path / "shards").mkdir()
    files = sorted((exit_recording / "shards").glob("*.parquet"))
    first = pq.read_table(files[0]).drop_columns(ROUTE_COLUMNS)
    pq.write_table(first, tmp_path / "shards" / files[0].name)
    pq.write_table(pq.read_table(files[1]), tmp_path / "shards" / files[1].name)
    frame = read_recordings(tmp_path)
    new = read_recordings(exit_recording)
    ep1 = frame["episode"] == 1
    assert frame.loc[ep1, "route"].tolist() == new.loc[new["episode"] == 1, "route"].tolist()
    assert (frame.loc[~ep1, "route"] == "").all()


def test_unknown_column_and_newer_version_are_refused(exit_recording, tmp_path):
    with pytest.raises(ValueError, match="no column"):
        read_recordings(exit_recording, columns=["lane_taken"])
    (tmp_path / "shards").mkdir()
    shard = next((exit_recording / "shards").glob("*.parquet"))
    table = pq.read_table(shard)
    meta = dict(table.schema.metadata)
    meta[f"{METADATA_PREFIX}schema_version".encode()] = b"3"
    pq.write_table(table.replace_schema_metadata(meta), tmp_path / "shards" / shard.name)
    with pytest.raises(ValueError, match="schema version 3"):
        read_recordings(tmp_path)
