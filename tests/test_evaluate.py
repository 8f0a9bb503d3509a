"""The evaluate stage on the shared tiny study (real SUMO and highway-env): every policy
the run produced, in both simulators, seeds apart from training and recording."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from sumo_grid.conf.schema import EvaluateConfig
from sumo_grid.data.writer import record_seeds
from sumo_grid.rollout.catalogue import discover
from sumo_grid.scenario import load_scenario
from sumo_grid.seeding import EVALUATION_OFFSET, evaluation_seeds, training_seed

COLUMNS = ["policy", "trained_in", "simulator", "mode", "seed", "vehicle", "n_vehicles", "scenario",
           "scenario_version", "return", "raw_return", "length", "crashed", "mean_speed",
           "held_out_abs", "steps_lane_0", "steps_lane_3"]


def test_evaluation_seeds_are_disjoint_from_training_and_recording_seeds():
    for seed in (0, 1, 2, 7, 41):
        evaluation = set(evaluation_seeds(seed, 50))
        training = {training_seed(seed, w, e) for w in range(16) for e in range(2000)}
        recorded = set(record_seeds(seed, 1000))
        assert not evaluation & training and not evaluation & recorded
        assert min(evaluation) >= EVALUATION_OFFSET > max(training)
    # Runs of different seeds do not share evaluation seeds either.
    assert not set(evaluation_seeds(0, 50)) & set(evaluation_seeds(1, 50))


def test_every_policy_in_both_simulators(tiny_run):
    run, _ = tiny_run
    results = pd.read_parquet(run / "evaluate" / "results.parquet")
    assert all(c in results.columns for c in COLUMNS)
    metrics = json.loads((run / "evaluate" / "metrics.json").read_text())
    references = EvaluateConfig().references  # the crawler among them
    found, skipped = discover(run, ["agent_0", "agent_1", "agent_2"], "sumo", references)
    # Exactly the policies discovered, nothing skipped that exists, each in both simulators.
    assert set(results["policy"]) == {e.name for e in found}
    assert {"random", "idle", "ippo/agent_0", "ippo/agent_2"} <= set(results["policy"])
    for _, g in results.groupby("policy"):
        assert set(g["simulator"]) == {"sumo", "highway"}
    learned = results[results["trained_in"] != "none"]
    assert set(learned["trained_in"]) == {"sumo"}
    assert set(results.loc[results["trained_in"] == "none", "policy"]) == set(references)
    # Each expert drives only its own vehicle; shared policies drive all three.
    experts = results[results["policy"].str.startswith("ippo/")]
    assert (experts["vehicle"] == experts["policy"].str.removeprefix("ippo/")).all()
    assert set(results.loc[results["policy"] == "random", "vehicle"]) == {
        "agent_0", "agent_1", "agent_2"}
    # Generalists also alone (one vehicle), where they exist.
    for name in ("generalist", "bc", "airl"):
        if name in set(results["policy"]):
            assert set(results.loc[results["policy"] == name, "n_vehicles"]) == {1, 3}
    # Seeds: the ones reported, none of them a training or recording seed.
    seeds = {s for v in metrics["seeds"].values() for s in v}
    assert set(results["seed"]) == seeds and min(seeds) >= EVALUATION_OFFSET
    manifest = json.loads((run / "record" / "manifest.json").read_text())
    recorded = {s for shard in manifest["shards"] for s in shard["seeds"]}
    assert not seeds & recorded
    version = load_scenario("4lane").version
    assert (results["scenario"] == "4lane").all()
    assert (results["scenario_version"] == version).all()
    assert metrics["policies"]["random"]["greedy"]["sumo"]["3"]["vehicle_episodes"] == (
        3 * len(metrics["seeds"]["sumo"]))
    # The same number of seeds in both simulators.
    assert len(metrics["seeds"]["sumo"]) == len(metrics["seeds"]["highway"])
    # What is absent is skipped and said (nothing failed to load).
    assert metrics["skipped"] == skipped


def test_both_modes_for_every_policy(tiny_run):
    """Each policy in both modes on the same seeds; the learned ones differ between them
    somewhere (a sampled policy is not its argmax), the built-ins' rows are shared."""
    run, _ = tiny_run
    results = pd.read_parquet(run / "evaluate" / "results.parquet")
    metrics = json.loads((run / "evaluate" / "metrics.json").read_text())
    assert metrics["modes"] == ["greedy", "sampled"]
    keys = ["policy", "simulator", "n_vehicles", "seed", "vehicle"]
    for _, g in results.groupby(["policy", "simulator", "n_vehicles"]):
        assert set(g["mode"]) == {"greedy", "sampled"}
        greedy, sampled = (g[g["mode"] == m].sort_values(keys) for m in ("greedy", "sampled"))
        assert greedy[keys].to_numpy().tolist() == sampled[keys].to_numpy().tolist()
    refs = results[results["trained_in"] == "none"].sort_values(keys)
    figures = ["return", "length", "mean_speed"]
    greedy, sampled = (refs[refs["mode"] == m] for m in ("greedy", "sampled"))
    assert np.allclose(greedy[figures].to_numpy(float), sampled[figures].to_numpy(float),
                       equal_nan=True)
    learned = results[results["trained_in"] != "none"].sort_values(keys)
    greedy, sampled = (learned[learned["mode"] == m] for m in ("greedy", "sampled"))
    assert not np.allclose(greedy[figures].to_numpy(float), sampled[figures].to_numpy(float),
                           equal_nan=True)


@pytest.mark.parametrize("modes", ["[]", "[greedy,greedy]", "[argmax]"])
def test_bad_evaluation_modes_are_refused_with_the_remedy(modes):
    from sumo_grid.run import UsageError, check, compose

    with pytest.raises(UsageError, match=r"evaluate.modes.*Fix: evaluate.modes=\[greedy,sampled\]"):
        check(compose([f"evaluate.modes={modes}"]))


def test_missing_policies_are_skipped_and_named(tmp_path):
    found, skipped = discover(tmp_path, ["agent_0"], "sumo", ["random"])
    assert [e.name for e in found] == ["random"]
    assert any("ippo experts" in s for s in skipped) and any("generalist" in s for s in skipped)


def test_the_study_ends_with_its_headline_and_report(tiny_run):
    run, proc = tiny_run
    assert "Table 1 (sumo" in proc.stdout and "Transfer" in proc.stdout
    report = run / "report" / "report.md"
    assert f"report: {report}" in proc.stdout and report.is_file()
    stages = ["rollout", "ippo", "record", "evaluate"]
    for name in stages:  # every stage says how long it took
        timing = json.loads((run / name / "timing.json").read_text())
        assert timing["wall_s"] > 0 and timing["cpu_s"] > 0



def test_the_run_report_is_rebuilt_only_when_a_stage_ran_again(tiny_run, tmp_path):
    import shutil

    from sumo_grid.report.run_report import REPORT_INPUTS, finish_run

    run = tmp_path / "run"
    shutil.copytree(tiny_run[0], run)
    report = run / "report" / "report.md"
    assert (run / "report" / REPORT_INPUTS).is_file()
    before = report.stat().st_mtime_ns
    assert "(up to date" in finish_run(run) and report.stat().st_mtime_ns == before
    timing = run / "evaluate" / "timing.json"  # as if evaluate had run again
    timing.write_text(json.dumps(json.loads(timing.read_text()) | {"finished": "later"}))
    assert "(up to date" not in finish_run(run) and report.stat().st_mtime_ns != before
    assert "(up to date" in finish_run(run)
