"""Recording schema version 3: the route columns and the headway component; shards of
older versions are refused (their general reward is not the scenarios' any more).

Rows come from real SUMO episodes. An old shard is a real recording rewritten the way its
version stored it (without the columns added since, its version in the metadata): no code
of today writes one, so that is the only way to have one.
"""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest
from conftest import exit_near_split

import sumo_grid
from sumo_grid.data import columns, plan_shards, read_recordings
from sumo_grid.data.schema import ADDED, METADATA_PREFIX, OLDEST_READABLE, SCHEMA_VERSION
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
    assert list(frame.columns) == columns() and SCHEMA_VERSION == 3
    assert "rc_headway" in frame.columns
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
    assert meta["schema_version"] == 3


def rewrite_as(recording, folder, version: int, drop: list[str]) -> None:
    """The recording's shards rewritten the way schema ``version`` stored them."""
    (folder / "shards").mkdir()
    for shard in sorted((recording / "shards").glob("*.parquet")):
        table = pq.read_table(shard).drop_columns(drop)
        meta = dict(table.schema.metadata)
        meta[f"{METADATA_PREFIX}schema_version".encode()] = str(version).encode()
        pq.write_table(table.replace_schema_metadata(meta), folder / "shards" / shard.name)


@pytest.mark.parametrize(("version", "drop"), [(1, ["rc_headway", *ROUTE_COLUMNS]),
                                               (2, ["rc_headway"])])
def test_recordings_before_the_headway_component_are_refused(exit_recording, tmp_path,
                                                             version, drop):
    rewrite_as(exit_recording, tmp_path, version, drop)
    with pytest.raises(ValueError, match=rf"schema version {version}, made before the "
                       r"headway reward component.*Fix: record them again"):
        read_recordings(tmp_path)
    with pytest.raises(ValueError, match="record them again"):
        GridDataset.from_recordings(tmp_path)
    assert OLDEST_READABLE == SCHEMA_VERSION == 3 and ADDED[2].keys() == set(ROUTE_COLUMNS)


def test_one_old_shard_among_new_ones_is_refused(exit_recording, tmp_path):
    (tmp_path / "shards").mkdir()
    files = sorted((exit_recording / "shards").glob("*.parquet"))
    old = pq.read_table(files[0]).drop_columns(["rc_headway"])
    meta = dict(old.schema.metadata)
    meta[f"{METADATA_PREFIX}schema_version".encode()] = b"2"
    pq.write_table(old.replace_schema_metadata(meta), tmp_path / "shards" / files[0].name)
    pq.write_table(pq.read_table(files[1]), tmp_path / "shards" / files[1].name)
    with pytest.raises(ValueError, match="schema version 2"):
        read_recordings(tmp_path)


def test_unknown_column_and_newer_version_are_refused(exit_recording, tmp_path):
    with pytest.raises(ValueError, match="no column"):
        read_recordings(exit_recording, columns=["lane_taken"])
    (tmp_path / "shards").mkdir()
    shard = next((exit_recording / "shards").glob("*.parquet"))
    table = pq.read_table(shard)
    meta = dict(table.schema.metadata)
    meta[f"{METADATA_PREFIX}schema_version".encode()] = b"4"
    pq.write_table(table.replace_schema_metadata(meta), tmp_path / "shards" / shard.name)
    with pytest.raises(ValueError, match="schema version 4"):
        read_recordings(tmp_path)
