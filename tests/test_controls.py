"""The generalist stage's controls (issue 18 §2) on the shared tiny study (``tiny_run``,
tests/conftest.py, real SUMO, highway-env and torch): oracle, ceiling and pooled trained
like the GRID generalist, the grid stage's reference folders loadable and reproducing its
numbers, and every control in the evaluate stage's results (both simulators), Table 1,
the lane table and the transfer matrix through its method record."""

from __future__ import annotations

import hashlib
import json
import shutil

import numpy as np
import pandas as pd
import pytest
from conftest import run_pipeline

import sumo_grid
from sumo_grid.grid import GeneralReward, GridDataset, load
from sumo_grid.grid.diagnostics import decompose, pearson
from sumo_grid.grid.reward_range import range_figures, speed_bands
from sumo_grid.grid.true_general import TrueGeneralReward
from sumo_grid.report.crosssim import build_report
from sumo_grid.study import methods
from sumo_grid.study.layout import RunLayout

CONTROLS = ("oracle", "ceiling", "pooled")


def metrics(out, stage):
    return json.loads((out / stage / "metrics.json").read_text())


def flat(figures: dict, prefix: str = "") -> dict:
    """A nested dict of figures as one level."""
    out = {}
    for key, value in figures.items():
        if isinstance(value, dict):
            out |= flat(value, f"{prefix}{key}/")
        else:
            out[f"{prefix}{key}"] = value
    return out


def same_figures(got: dict, saved: dict, rel: float) -> None:
    """The same keys, None at the same places, the numbers within ``rel``."""
    got, saved = flat(got), flat(saved)
    assert set(got) == set(saved)
    assert {k for k, v in got.items() if v is None} == {k for k, v in saved.items()
                                                         if v is None}
    numbers = [k for k, v in saved.items() if v is not None]
    assert [got[k] for k in numbers] == pytest.approx([saved[k] for k in numbers], rel=rel)


def test_controls_train_like_the_grid_generalist(tiny_run):
    out, _ = tiny_run
    layout = RunLayout(out)
    m = metrics(out, "generalist")
    grid = sumo_grid.load_policy(layout.policy("generalist"))
    assert m["reward_range"] == "paper" and set(m["controls"]) == set(CONTROLS)
    table = (out / "generalist" / "table.md").read_text()
    for name in CONTROLS:
        record = methods.METHODS[name]
        assert record.kind == "generalist" and record.stage == "generalist"
        assert not record.published
        c = m["controls"][name]
        policy = sumo_grid.load_policy(layout.policy(name))
        assert layout.policy(name) == out / "generalist" / name / "policy"
        assert (layout.training(name) / "resume.pt").is_file()  # its own training folder
        # Same budget, settings and architecture as GRID's; its own reward, once per update.
        assert c["training"]["env_steps"] == m["training"]["env_steps"]
        assert c["training"]["updates"] == m["training"]["updates"] == c["relabel_calls"]
        assert c["relabel_rows"] >= c["training"]["env_steps"]  # every vehicle's rows
        assert policy.meta["net_arch"] == grid.meta["net_arch"]
        assert policy.meta["trainer"] == "generalist"
        assert record.label in table and c["label"] in m["evaluation"]


def test_reference_folders_load_and_reproduce_the_grid_stage(tiny_run):
    out, _ = tiny_run
    layout = RunLayout(out)
    m = metrics(out, "grid")
    run = json.loads((out / "run.json").read_text())["config"]
    data = GridDataset.from_recordings(layout.recordings)
    split_seed = run["grid"]["split_seed"]
    _, held_rows = data.split(run["grid"]["held_out"],
                              run["seed"] if split_seed is None else split_seed)
    held = data.subset(held_rows)
    truth = held.rows["general_reward"].to_numpy(np.float64)
    scenario = sumo_grid.load_scenario("4lane")
    block = m["reward_range"]
    bands = speed_bands(scenario.reward.speed_min, scenario.reward.speed_max)
    for name in ("ceiling", "pooled"):
        folder = layout.reference_model(name)
        assert m["references"][name] == layout.relative(folder)
        fitted = load(folder)  # digests checked as for GRID's model
        assert fitted.rescaling.reward_range == "paper" and fitted.model.n_agents == 1
        assert fitted.extra["reference"] == name
        general = decompose(fitted.model, held)["general"]
        assert pearson(general, truth) == pytest.approx(m[f"{name}_pearson_general"],
                                                        rel=1e-6)
        reward = GeneralReward.from_file(folder)
        again = range_figures(reward(data.s, data.a), data.rows, bands, block["gamma"],
                              block["horizon"])
        same_figures(again, block["figures"][name], 1e-6)
        # Loaded onto the other range: the same map, (paper + 1) / 2.
        survival = GeneralReward.from_file(folder, reward_range="survival")
        np.testing.assert_allclose(survival(data.s, data.a), (reward(data.s, data.a) + 1) / 2,
                                   atol=1e-6)
    oracle = TrueGeneralReward.load(layout.oracle_reward)
    components = {k: data.rows[f"rc_{k}"].to_numpy(np.float64) for k in oracle.coefficients}
    np.testing.assert_array_equal(oracle.raw(components), data.rows["general_reward"])
    again = range_figures(oracle(components), data.rows, bands, block["gamma"],
                          block["horizon"])
    same_figures(again, block["figures"]["oracle"], 1e-9)
    assert "## The reward range: `paper`" in (out / "grid" / "diagnostics.md").read_text()


def test_controls_reach_results_table1_lanes_and_transfer(tiny_run, tmp_path):
    out, _ = tiny_run
    results = pd.read_parquet(RunLayout(out).results)
    for name in CONTROLS:
        rows = results[results["policy"] == name]
        assert set(rows["simulator"]) == {"sumo", "highway"}
        assert set(rows["n_vehicles"]) == {3, 1} and set(rows["trained_in"]) == {"sumo"}
    report = build_report([out], tmp_path / "report")
    table1 = pd.read_csv(report.parent / "table1_sumo.csv")
    lanes = pd.read_csv(report.parent / "lanes_sumo.csv")
    transfer = pd.read_csv(report.parent / "transfer.csv")
    for name in CONTROLS:
        label = methods.label(name)
        row = table1[table1["method"] == label]
        assert sorted(row["mode"]) == ["greedy", "sampled"]  # one row per evaluation mode
        assert row["generalist_return"].notna().all()
        assert (row["generalist_env_steps"] > 0).all()  # its training budget, read back
        # No published figures: blank in the paper's scenario, no paper columns elsewhere.
        assert row.get("paper_generalist_return", pd.Series(dtype=float)).isna().all()
        assert name in set(lanes["method"])
        assert {("sumo", "sumo"), ("sumo", "highway")} <= {
            (t, e) for t, e in zip(transfer.loc[transfer["method"] == name, "trained_in"],
                                   transfer.loc[transfer["method"] == name, "evaluated_in"],
                                   strict=True)}
        assert label in report.read_text()


def test_an_interrupted_stage_resumes_each_learner_on_its_own(tiny_run, tmp_path):
    """As if killed after the ceiling control: the finished learners resume past their
    last update, the pooled one trains afresh, and every policy is the original's."""
    source, _ = tiny_run
    run = tmp_path / "run"
    shutil.copytree(source, run)
    layout = RunLayout(run)
    shutil.rmtree(layout.method_dir("pooled"))
    (run / "generalist" / "metrics.json").unlink()
    proc = run_pipeline(run, "scenario=4lane", "budget=tiny", "stages=[generalist]")
    assert proc.returncode == 0, proc.stderr[-3000:]
    updates = metrics(source, "generalist")["training"]["updates"]
    resumed = f"resuming after update {updates} of {updates}"
    assert (proc.stdout + proc.stderr).count(resumed) == 3  # GRID, oracle, ceiling

    def digest(folder):
        return hashlib.sha256((folder / "policy.safetensors").read_bytes()).hexdigest()

    for name in ("generalist", *CONTROLS):
        assert digest(layout.policy(name)) == digest(RunLayout(source).policy(name)), name
