"""Recording shards checked where they are read: the manifest records each shard's row
count and sha256, and the reader refuses a shard that differs, is missing, is not listed
or does not parse, with an ``ArtifactError`` naming the shard file. The recording is a
real one (short SUMO episodes of random drivers) written by the real writer."""

from __future__ import annotations

import json
import shutil

import pandas as pd
import pytest

import sumo_grid
from sumo_grid.data import plan_shards, read_recordings
from sumo_grid.data.writer import RecordingWriter
from sumo_grid.integrity import ArtifactError, sha256_file
from sumo_grid.policies import RandomPolicy
from sumo_grid.rollout import run_episodes


@pytest.fixture(scope="module")
def recording(tmp_path_factory, scenario):
    """Two shards of one short episode each."""
    root = tmp_path_factory.mktemp("rec") / "record"
    env = sumo_grid.make_env(scenario, "sumo", seed=0, duration=4, density=0, warmup=0)
    writer = RecordingWriter(root, {"run_id": "integrity", "simulator": "sumo",
                                    "scenario": scenario.name},
                             plan_shards([0], episodes=2, per_shard=1, seed=0))
    try:
        for shard in writer.pending():
            rows = []
            for ep in run_episodes(env, dict.fromkeys(env.possible_agents, RandomPolicy()),
                                   list(shard.seeds), deterministic=False, rng_salt=0):
                rows += ep
            for r in rows:
                r["episode"] = shard.episodes[r["episode"]]
            writer.write(shard, rows)
    finally:
        env.close()
    return root


@pytest.fixture
def copy(recording, tmp_path):
    """A copy of the recording to damage, and its first shard."""
    root = tmp_path / "record"
    shutil.copytree(recording, root)
    return root, sorted((root / "shards").glob("*.parquet"))[0]


def test_the_manifest_records_each_shards_rows_and_digest(recording):
    manifest = json.loads((recording / "manifest.json").read_text())
    frame = read_recordings(recording)
    assert len(manifest["shards"]) == 2
    for entry in manifest["shards"]:
        path = recording / entry["file"]
        assert entry["sha256"] == sha256_file(path)
        assert entry["rows"] == len(pd.read_parquet(path)) > 0
    assert manifest["rows"] == len(frame)


def test_a_corrupt_shard_is_named(copy):
    root, shard = copy
    data = bytearray(shard.read_bytes())
    data[len(data) // 2] ^= 0xFF  # one flipped byte in the middle of the data
    shard.write_bytes(bytes(data))
    with pytest.raises(ArtifactError, match=f"{shard.name}: its sha256 differs") as err:
        read_recordings(root)
    assert err.value.path == shard


def test_a_truncated_shard_is_named_even_without_a_manifest(copy):
    root, shard = copy
    (root / "manifest.json").unlink()  # plain Parquet folders are read unchecked
    shard.write_bytes(shard.read_bytes()[:200])
    with pytest.raises(ArtifactError, match=f"{shard.name}: not a readable Parquet shard"):
        read_recordings(root)


def test_row_counts_missing_and_unlisted_shards(copy):
    root, shard = copy
    manifest_path = root / "manifest.json"
    manifest = json.loads(manifest_path.read_text())
    wrong = json.loads(json.dumps(manifest))
    wrong["shards"][0]["rows"] += 1
    manifest_path.write_text(json.dumps(wrong))
    with pytest.raises(ArtifactError, match=f"{shard.name}: .* rows; manifest.json records"):
        read_recordings(root)
    manifest_path.write_text(json.dumps(manifest))
    stray = root / "shards" / "sumo-update000009-part0000.parquet"
    shutil.copy(shard, stray)
    with pytest.raises(ArtifactError, match=f"{stray.name}: a shard that manifest.json does "
                                            "not list"):
        read_recordings(root)
    stray.unlink()
    shard.unlink()
    with pytest.raises(ArtifactError, match=f"{shard.name}: is missing"):
        read_recordings(root)
