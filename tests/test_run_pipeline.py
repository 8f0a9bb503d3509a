"""``python -m sumo_grid.run scenario=4lane budget=tiny``: the ippo and record stages in a
real subprocess, their artefacts (the session's tiny study's), caching, and identical
recordings from the same seed."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import subprocess
import sys

import numpy as np
import pandas as pd

import sumo_grid
from sumo_grid.data import read_recordings
from sumo_grid.envs.common import GENERAL_COMPONENTS, REWARD_COMPONENTS
from sumo_grid.run import compose


def run_cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "sumo_grid.run", *args], capture_output=True,
                          text=True, timeout=timeout, check=False)


def shard_hashes(out):
    return {f.name: hashlib.sha256(f.read_bytes()).hexdigest()
            for f in sorted((out / "record" / "shards").glob("*.parquet"))}


def test_ippo_and_record_stages(tiny_run, tmp_path):
    """The ippo and record stages of the session's tiny study (``tiny_run``, read only),
    then the two stages alone by the same configuration in another folder."""
    out, _ = tiny_run
    ippo = json.loads((out / "ippo" / "metrics.json").read_text())
    assert ippo["training"]["updates"] == 2 and ippo["training"]["checkpoints"] == [0, 1, 2]
    assert set(ippo["evaluation"]) == {"ippo", "random", "idle"}
    assert "general_return_above_idle" in ippo["checks"]
    for name in ("lane_occupancy.md", "lane_occupancy.png", "evaluation.csv"):
        assert (out / "ippo" / name).stat().st_size > 0
    assert list((out / "ippo" / "tensorboard").glob("events.*"))
    for agent in ("agent_0", "agent_1", "agent_2"):  # each final learner, loadable
        assert sumo_grid.load_policy(out / "ippo" / "policies" / agent).meta["trainer"] == "ippo"
    record = json.loads((out / "record" / "metrics.json").read_text())
    assert record["checkpoints"] == [0, 1, 2]
    frame = read_recordings(out / "record")
    assert sorted(frame["checkpoint"].unique()) == [0, 1, 2]
    assert np.allclose(frame["general_reward"] + frame["specific_reward"], frame["reward"])
    # One reward: the ippo stage trained on the scenario's coefficients, and every recorded
    # row's reward is those coefficients times its recorded components, general and
    # specific as the scenario splits them.
    reward = sumo_grid.load_scenario("4lane").reward
    assert ippo["training"]["reward"] == dataclasses.asdict(reward)
    coef = {k: getattr(reward, k) for k in REWARD_COMPONENTS}
    weighted = {k: coef[k] * frame[f"rc_{k}"].to_numpy() for k in REWARD_COMPONENTS}
    np.testing.assert_allclose(frame["reward"], sum(weighted.values()), atol=1e-9)
    np.testing.assert_allclose(frame["general_reward"],
                               sum(weighted[k] for k in GENERAL_COMPONENTS), atol=1e-9)
    assert frame["rc_headway"].gt(0).any() and coef["headway"] < 0  # the penalty is paid
    crash = frame["crashed"].to_numpy()
    assert (frame.loc[crash, "rc_headway"] == 0).all()
    assert len(pd.read_parquet(out / "record" / "shards")) == len(frame)
    manifest = json.loads((out / "record" / "manifest.json").read_text())
    assert manifest["complete"] and manifest["rows"] == len(frame)
    # The same seed and budget elsewhere gives byte-identical shards; cached on a rerun.
    args = ("scenario=4lane", "simulator=sumo", "budget=tiny", "stages=[ippo,record]",
            "progress=false")
    twin = tmp_path / "twin"
    proc = run_cli(*args, f"out={twin}")
    assert proc.returncode == 0, proc.stderr
    assert shard_hashes(out) == shard_hashes(twin) != {}
    again = run_cli(*args, f"out={twin}")
    assert again.returncode == 0 and "up to date" in again.stdout


def test_budgets_compose():
    for budget in ("default", "paper", "study", "tiny"):
        cfg = compose([f"budget={budget}"])
        assert cfg.ippo.updates >= 1 and cfg.record.episodes >= 1
    paper = compose(["budget=paper"])
    assert paper.ippo.n_steps == 2048 and paper.ippo.batch_size == 256
    assert compose(["ippo.learning_rate=1e-4"]).ippo.learning_rate == 1e-4
