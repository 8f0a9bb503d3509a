"""The study stages (generalist, baselines, finetune) in the shared tiny pipeline run by the
real CLI (``tiny_run``, tests/conftest.py): artefacts, loadable policies, metrics, tables."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd

import sumo_grid
from sumo_grid.data import read_recordings
from sumo_grid.rl.airl import load_reward


def metrics(out, stage):
    return json.loads((out / stage / "metrics.json").read_text())


def test_expert_demonstrations_are_a_separate_set_of_the_final_population(tiny_run):
    out, _ = tiny_run
    record = metrics(out, "record")
    experts = read_recordings(out / "record" / "expert")
    assert record["expert"]["rows"] == len(experts) > 0
    final = record["checkpoints"][-1]
    assert set(experts["checkpoint"]) == {final}
    grid_rows = read_recordings(out / "record")
    # GRID's recordings are untouched by the expert set, and the traffic differs.
    assert len(grid_rows) == record["rows"]
    assert not set(experts["seed"]) & set(grid_rows["seed"])


def test_the_recorded_reward_is_the_trained_reward(tiny_run):
    """Issue 18: one reward. The ippo stage trained on the scenario's coefficients, and
    every recorded row (GRID's and the expert set) is paid those coefficients times its
    components; GRID's dataset reads the same general reward."""
    import dataclasses

    from sumo_grid.envs.common import GENERAL_COMPONENTS, REWARD_COMPONENTS
    from sumo_grid.grid import GridDataset

    out, _ = tiny_run
    reward = sumo_grid.load_scenario("4lane").reward
    assert metrics(out, "ippo")["training"]["reward"] == dataclasses.asdict(reward)
    coef = {k: getattr(reward, k) for k in REWARD_COMPONENTS}
    for folder in (out / "record", out / "record" / "expert"):
        rows = read_recordings(folder)
        weighted = {k: coef[k] * rows[f"rc_{k}"].to_numpy() for k in REWARD_COMPONENTS}
        np.testing.assert_allclose(rows["reward"], sum(weighted.values()), atol=1e-9)
        np.testing.assert_allclose(rows["general_reward"],
                                   sum(weighted[k] for k in GENERAL_COMPONENTS), atol=1e-9)
    data = GridDataset.from_recordings(out / "record")
    np.testing.assert_allclose(data.rows["general_reward"].to_numpy(),
                               sum(coef[k] * data.rows[f"rc_{k}"].to_numpy()
                                   for k in GENERAL_COMPONENTS), atol=1e-9)
    assert data.rows["rc_headway"].gt(0).any()


def test_generalist_trains_on_grid_only_and_reports_next_to_the_demonstrators(tiny_run):
    out, _ = tiny_run
    m = metrics(out, "generalist")
    policy = sumo_grid.load_policy(out / "generalist" / "policy")
    assert policy.meta["trainer"] == "generalist"
    assert policy.meta["extra"]["agents"] == ["agent_0", "agent_1", "agent_2"]
    # One GRID call per update, every transition of every vehicle relabelled.
    assert m["grid_calls"] == m["training"]["updates"] == 2
    assert m["grid_rows"] >= m["training"]["env_steps"]
    assert set(m["evaluation"]) == {"GRID generalist", "IPPO demonstrators", "IDLE",
                                    *(c["label"] for c in m["controls"].values())}
    for s in m["evaluation"].values():
        assert s["vehicle_episodes"] == 3 * len(m["eval_seeds"])
        assert 0.0 <= s["entropy_bits"]["mean"] <= 2.0
    assert set(m["targets"]) == {"entropy_at_least_1.9_bits", "length_at_least_demonstrators",
                                 "return_at_least_demonstrators"}
    assert "GRID generalist" in (out / "generalist" / "table.md").read_text()


def test_baselines_save_bc_airl_and_airls_reward(tiny_run):
    out, _ = tiny_run
    m = metrics(out, "baselines")
    obs = np.zeros((4, 5, 5), np.float32)
    for name in ("bc", "airl"):
        p = sumo_grid.load_policy(out / "baselines" / name / "policy")
        assert p.meta["trainer"] == name and p.meta["net_arch"] == [256, 256]
        assert p.act(obs).shape == (4,)
    reward = load_reward(out / "baselines" / "airl" / "reward")
    assert reward.hidden == [32, 32]
    assert m["bc"]["epochs_run"] >= 1 and m["expert_rows"] > 0
    assert {"BC", "AIRL", "IPPO demonstrators"} == set(m["evaluation"])
    assert "airl/disc_loss" in m["airl"]["discriminator"]


def test_finetune_trains_all_five_with_one_budget_and_writes_curves(tiny_run):
    out, _ = tiny_run
    m = metrics(out, "finetune")
    assert set(m["policies"]) == {"grid", "bc", "airl", "wrong", "right"}
    steps = {v["env_steps"] for v in m["policies"].values()}
    assert steps == {m["env_steps_each"]}
    assert m["policies"]["grid"]["beta"] == 0.05 and m["policies"]["right"]["beta"] == 0.0
    for name in m["policies"]:
        assert sumo_grid.load_policy(out / "finetune" / name / "policy").meta["trainer"] \
            == "finetune"
    curves = pd.read_csv(out / "finetune" / "curves.csv")
    assert set(curves["policy"]) == set(m["policies"])
    # Priors get a point before fine-tuning (update 0); every policy one per update here.
    assert set(curves[curves["policy"] == "grid"]["update"]) == {0, 1, 2}
    assert curves["held_out_abs"].between(0, 1).all()
    assert (out / "finetune" / "curves.png").stat().st_size > 0
    assert m["held_out_lane"] == 0 and len(m["ranking_by_held_out_abs"]) == 5
    assert "held-out lane abs." in (out / "finetune" / "table.md").read_text()
    assert "trained" in m["wrong_prior"]
