"""The grid stage and the road from recordings to GRID: round trip through real SUMO
recordings, episode-level held-out split, and recovery of a known split on a synthetic
driving-like recording (general = f(speed, crash), specific = lane indicator per agent)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from omegaconf import OmegaConf

from sumo_grid.conf.schema import RunConfig
from sumo_grid.data import plan_shards
from sumo_grid.data.writer import RecordingWriter
from sumo_grid.envs.common import REWARD_COMPONENTS
from sumo_grid.envs.pool import EnvPool, EnvSpec
from sumo_grid.grid import GeneralReward, GridDataset, fit, load, load_preset, save
from sumo_grid.grid.diagnostics import score_general, state_overlap
from sumo_grid.pipeline import StageContext
from sumo_grid.policies import RandomPolicy
from sumo_grid.rollout import run_episodes
from sumo_grid.stages import grid as grid_stage

META = {"run_id": "synthetic", "simulator": "sumo", "scenario": "4lane"}
SMALL = {"general": {"hidden": 64, "depth": 2}, "specific": {"hidden": 16, "depth": 2},
         "embedding_net": {"hidden": 16, "depth": 1}, "epochs": 40, "lr": 3e-3,
         "batch_size": 128, "patience": None, "val_fraction": 0.0, "threads": 1}


def synthetic_recording(root, episodes: int = 24, steps: int = 40, seed: int = 0) -> None:
    """A recording with the schema of the real ones and a known split: lanes are drawn
    independently of the agent (full overlap), general = (speed - 20) / 10 off crashes and
    -0.5 on them (a crash happens when the leader is within 12 m), specific = 0.5 when the
    agent is in its own lane (agent p prefers lane p)."""
    rng = np.random.default_rng(seed)
    plan = plan_shards([0, 5], episodes=episodes // 2, per_shard=episodes // 2, seed=seed)
    writer = RecordingWriter(root, META, plan)
    for shard in plan:
        rows = []
        for ep, s in zip(shard.episodes, shard.seeds, strict=True):
            for t in range(steps):
                for p in range(3):
                    lane = int(rng.integers(0, 4))
                    speed = float(rng.uniform(20, 30))
                    gap = float(rng.uniform(5, 60))
                    crashed = gap < 12
                    obs = np.zeros((5, 5), np.float32)
                    # Features scaled to about [-1, 1], so a small net learns them fast.
                    obs[0] = (1, rng.uniform(-1, 1), lane / 1.5 - 1, (speed - 25) / 5, 0)
                    obs[1] = (1, gap / 30 - 1, 0, -rng.uniform(0, 1), 0)
                    comp = {k: 0.0 for k in REWARD_COMPONENTS}
                    comp["lane_preference"] = float(lane == p)
                    if crashed:
                        comp["collision"], general = 1.0, -0.5
                    else:
                        comp["high_speed"] = (speed - 20) / 10
                        general = comp["high_speed"]
                    specific = 0.5 * comp["lane_preference"]
                    rows.append({
                        "seed": s, "episode": ep, "t": t, "agent": f"agent_{p}", "p": p,
                        "obs": obs.ravel(), "action": int(rng.integers(0, 5)),
                        "reward": general + specific, "general_reward": general,
                        "specific_reward": specific,
                        **{f"rc_{k}": v for k, v in comp.items()}, "lane": lane,
                        "preferred_lane": p, "speed": speed, "crashed": crashed,
                        "terminated": crashed, "truncated": False})
        writer.write(shard, rows)


def run_grid_stage(tmp_path, **grid):
    run_dir = tmp_path / "run"
    synthetic_recording(run_dir / "record")
    cfg = OmegaConf.merge(OmegaConf.structured(RunConfig),
                          {"out": str(run_dir), "progress": False, "grid": grid})
    (run_dir / "grid").mkdir(parents=True)
    metrics = grid_stage.run(StageContext(cfg, run_dir, run_dir / "grid"))
    return run_dir, metrics


def test_split_holds_out_whole_episodes(tmp_path):
    synthetic_recording(tmp_path / "rec", episodes=10, steps=5)
    data = GridDataset.from_recordings(tmp_path / "rec")
    assert len(np.unique(data.groups)) == 10
    fit_rows, held_rows = data.split(0.2, seed=3)
    assert len(fit_rows) + len(held_rows) == len(data)
    assert not set(data.groups[fit_rows]) & set(data.groups[held_rows])
    assert len(set(data.groups[held_rows])) == 2
    again = data.split(0.2, seed=3)
    assert np.array_equal(again[1], held_rows)  # seeded
    assert not np.array_equal(data.split(0.2, seed=4)[1], held_rows)
    with pytest.raises(ValueError, match="episodes"):
        data.split(0.01, seed=0)


def test_grid_stage_recovers_a_known_split(tmp_path):
    run_dir, m = run_grid_stage(tmp_path, seeds=[0],
                                overrides=SMALL)
    # The stage's own held-out figures, on the synthetic ground truth.
    assert m["pearson_general"] >= 0.9, m
    assert m["pearson_specific"] >= 0.9, m
    assert m["lane_bias"] < 0.5 * m["pooled_lane_bias"], m
    assert m["collision_gap"] < 0, m
    split = json.loads((run_dir / "grid" / "split.json").read_text())
    held = {(e["checkpoint"], e["episode"]) for e in split["held_out_episodes"]}
    assert split["held_out_episodes_n"] == len(held) == round(0.2 * 24)
    for key in ("pearson_general", "ceiling_pearson_general", "pearson_reconstruction",
                "pearson_specific", "per_agent", "lane_bias", "pooled_lane_bias",
                "collision_gap", "collision_gap_truth", "collision_gap_ceiling",
                "headway_gap", "headway_gap_truth",
                "state_overlap", "presets"):
        assert key in m, key
    assert set(m["state_overlap"]) == {"0", "5"}
    assert (run_dir / "grid" / "diagnostics.md").is_file()
    assert {p.name for p in (run_dir / "grid").glob("*.png")} == {
        "general_vs_speed.png", "general_at_collisions.png", "specific_by_lane.png"}
    # The saved model is the kept seed, usable as a reward and scorable on any recording.
    reward = GeneralReward.from_file(run_dir / "grid" / "model")
    data = GridDataset.from_recordings(run_dir / "record")
    out = reward(data.s[:7], data.a[:7])
    assert out.shape == (7,) and np.all(np.abs(out) <= 1.0)
    scored = score_general(run_dir / "grid" / "model", run_dir / "record")
    assert scored["rows"] == len(data) and scored["pearson_general"] > 0.9


def test_round_trip_from_sumo_recordings(tmp_path):
    """Real SUMO episodes -> recordings -> dataset -> fit -> save -> from_file."""
    plan = plan_shards([0, 1], episodes=2, per_shard=2, seed=0)
    writer = RecordingWriter(tmp_path / "rec", META, plan)
    with EnvPool(EnvSpec("4lane", "sumo", {"duration": 4}), 1) as pool:
        actors = dict.fromkeys(pool.possible_agents, RandomPolicy())
        for shard in plan:
            rows = [r for ep in run_episodes(pool, actors, list(shard.seeds),
                                             deterministic=False, rng_salt=shard.checkpoint)
                    for r in ep]
            writer.write(shard, rows)
    data = GridDataset.from_recordings(tmp_path / "rec")
    assert data.agents == ("agent_0", "agent_1", "agent_2") and data.n_actions == 5
    assert data.s.shape == (len(data), 25)
    assert len(np.unique(data.groups)) == 4
    assert set(GridDataset.from_recordings(tmp_path / "rec", checkpoints=[1]).rows[
        "checkpoint"]) == {1}
    fitted = fit(data, load_preset("driving", {**SMALL, "epochs": 2}))
    folder = save(fitted, tmp_path / "model")
    reward = GeneralReward.from_file(folder)
    assert np.array_equal(reward(data.s, data.a), GeneralReward(fitted)(data.s, data.a))
    assert load(folder).history == fitted.history
    overlap = state_overlap(data)
    assert set(overlap) == {0, 1} and all(0.0 <= v <= 1.0 for v in overlap.values())


def test_relabelled_lane_coefficient_keeps_the_split_exact(tmp_path):
    """The sensitivity study's relabelling: R_p = general + c * lane indicator."""
    from sumo_grid.analysis.grid_sensitivity import preference_share, relabel_lane

    synthetic_recording(tmp_path / "rec", episodes=4, steps=5)
    data = GridDataset.from_recordings(tmp_path / "rec")
    strong = relabel_lane(data, 1.0)
    lane = data.rows["rc_lane_preference"].to_numpy()
    assert np.allclose(strong.rows["specific_reward"], lane)
    assert np.allclose(strong.r, data.rows["general_reward"] + lane, atol=1e-6)
    assert np.allclose(data.r, data.rows["general_reward"] + 0.5 * lane, atol=1e-6)  # untouched
    assert preference_share(data, 0.1) < preference_share(data, 1.0)
