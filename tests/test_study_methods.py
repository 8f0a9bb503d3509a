"""The method records (issues 20 and 30): a new baseline is one record and one trainer.
The toy baseline here is exactly that: its record names the baselines stage and its
trainer; the real pipeline (``run_stages``, fingerprints and upstream checks included)
trains it beside BC and AIRL, the evaluate stage waits for it and evaluates it, and the
report shows it in Table 1 (with its budget columns from the record), the lane table, the
transfer matrix and the claims. A method without the paper's figures is shown without
them. The toy trainer writes an untrained policy (real torch, real SB3 policy folder);
the pipeline, the evaluation and the report are real."""

from __future__ import annotations

import json
import shutil

import pandas as pd
import pytest
from omegaconf import OmegaConf

import sumo_grid
from sumo_grid.envs import common
from sumo_grid.pipeline import run_stages
from sumo_grid.policies.folder import save_policy
from sumo_grid.report.crosssim import build_report
from sumo_grid.report.paper_tables import table1_rows
from sumo_grid.rl.bc import build_policy
from sumo_grid.stages import STUDY  # noqa: F401  (registers the stages)
from sumo_grid.stages.baselines import Demonstrations
from sumo_grid.study import methods
from sumo_grid.study.layout import RunLayout
from sumo_grid.study.methods import METHODS, Method

TOY = Method("toy", "Toy baseline", "generalist", "baselines/toy/policy", stage="baselines",
             trainer=f"{__name__}:train_toy", demonstrations="expert")


def train_toy(d: Demonstrations) -> dict:
    """The toy baseline's trainer: an untrained [16] policy in its policy folder."""
    space = common.observation_space(d.scenario)
    policy = build_policy(space, len(common.Action), [16], seed=3)
    save_policy(d.layout.policy("toy"), policy, scenario=d.scenario,
                trained_in=str(d.ctx.cfg.simulator), trainer="toy")
    return {"rows_seen": len(d.frame)}


@pytest.fixture
def toy_method():
    methods.register(TOY)
    yield TOY
    methods.unregister(TOY.name)


def test_records_pair_generalists_with_their_fine_tuned_selves():
    pairs = [(g and g.name, t and t.name) for g, t in table1_rows()]
    assert pairs == [("generalist", "finetune/grid"), ("bc", "finetune/bc"),
                     ("airl", "finetune/airl"), ("oracle", None), ("ceiling", None),
                     ("pooled", None), (None, "finetune/right"), (None, "finetune/wrong")]
    assert methods.label("finetune/grid", qualified=True) == "GRID (fine-tuned)"
    assert methods.label("finetune/right", qualified=True) == "Right Specialist"
    assert methods.label("no-such-method") == "no-such-method"


def test_the_lists_derive_from_the_records(toy_method):
    from sumo_grid.conf.schema import baseline_methods, finetune_policies, generalist_controls
    from sumo_grid.pipeline import STAGES
    from sumo_grid.study.layout import reference_models

    assert baseline_methods() == ["bc", "airl", "toy"]
    assert generalist_controls() == ["oracle", "ceiling", "pooled"]
    assert reference_models() == ("ceiling", "pooled")
    assert finetune_policies() == ["grid", "bc", "airl", "wrong", "right"]
    assert set(STAGES["evaluate"].upstream()) == {"ippo", "generalist", "baselines",
                                                  "finetune"}


def test_a_toy_baseline_runs_through_the_pipeline_into_the_report(tiny_run, tmp_path,
                                                                   toy_method, monkeypatch):
    source, _ = tiny_run
    run = tmp_path / "run"
    shutil.copytree(source, run)
    layout = RunLayout(run)
    cfg = OmegaConf.create(OmegaConf.to_container(OmegaConf.load(layout.run_json).config))
    scenario = sumo_grid.load_scenario(str(cfg.scenario))
    before = {s: layout.fingerprint(s).read_text() for s in ("baselines", "evaluate")}
    bc_weights = (layout.policy("bc") / "policy.safetensors").read_bytes()
    cfg.baselines.methods = ["bc", "airl", "toy"]  # the default once the record exists
    logs: list[str] = []
    run_stages(cfg, run, ["baselines", "finetune", "evaluate"], log=logs.append)
    assert "[baselines] running" in logs[0] and any("[evaluate] running" in x for x in logs)
    for s, old in before.items():  # a new input: new fingerprints
        assert layout.fingerprint(s).read_text() != old
    assert json.loads(layout.metrics("baselines").read_text())["toy"] == {
        "rows_seen": json.loads(layout.metrics("baselines").read_text())["expert_rows"]}
    # BC, trained again beside the toy, is the same BC (one seed, same weights).
    assert (layout.policy("bc") / "policy.safetensors").read_bytes() == bc_weights
    # Run again: every stage is up to date (the fingerprints are stable).
    logs.clear()
    run_stages(cfg, run, ["baselines", "finetune", "evaluate"], log=logs.append)
    assert all("up to date" in line for line in logs), logs
    metrics = json.loads(layout.metrics("evaluate").read_text())
    assert "toy" in metrics["evaluated"]
    results = pd.read_parquet(layout.results)
    toy = results[results["policy"] == "toy"]
    assert set(toy["simulator"]) == set(cfg.evaluate.simulators)
    assert set(toy["n_vehicles"]) == {len(scenario.agent_names), 1}  # the team, and alone
    assert (toy["kind"] == "generalist").all()
    # Pairs and order of the others are untouched by the new record.
    assert [t for g, t in table1_rows() if g is not None and g.name == "toy"] == [None]
    # The paper's columns (shown for the paper's scenario: 4lane stands in for 4lane_paper).
    monkeypatch.setattr(methods, "PAPER_SCENARIO", str(cfg.scenario))
    out = build_report([run], tmp_path / "report")
    table1 = pd.read_csv(out.parent / f"table1_{cfg.simulator}.csv")
    row = table1[table1["method"] == "Toy baseline"]
    assert list(row["mode"]) == ["greedy", "sampled"]  # one row per evaluation mode
    assert row["generalist_return"].notna().all()
    assert row["paper_generalist_return"].isna().all()  # no published figures: blank
    # The budget columns, from the record: no env steps, the expert demonstrations (BC's).
    expert = json.loads(layout.metrics("record").read_text())["expert"]["episodes"]
    assert expert > 0 and (row["generalist_demonstrations"] == expert).all()
    assert (row["generalist_env_steps"] == 0).all()
    bc = table1[table1["method"] == "BC"]
    assert (bc["generalist_demonstrations"] == expert).all()
    lanes = pd.read_csv(out.parent / f"lanes_{cfg.simulator}.csv")
    assert "toy" in set(lanes["method"])
    transfer = pd.read_csv(out.parent / "transfer.csv")
    assert "toy" in set(transfer["method"])
    report = out.read_text()
    assert "Toy baseline" in report
    assert "GRID's episodes are longer than Toy baseline's" in report  # the claims


def test_unknown_method_kind_is_refused():
    with pytest.raises(ValueError, match="kind"):
        methods.register(Method("bad", "Bad", "teacher"))
    assert "bad" not in METHODS


def test_a_simulator_the_report_does_not_know_is_shown(tiny_run, tmp_path):
    """A third simulator cannot be run here: its rows are the twin's, relabelled."""
    from sumo_grid.report.runs import simulators_in
    from sumo_grid.report.transfer import transfer_display, transfer_matrix

    source, _ = tiny_run
    frame = pd.read_parquet(RunLayout(source).results).assign(run="run")
    third = frame[frame["simulator"] == "highway"].assign(simulator="carla")
    frame = pd.concat([frame, third], ignore_index=True)
    assert simulators_in(frame) == ["sumo", "highway", "carla"]
    scenario = sumo_grid.load_scenario("4lane")
    matrix = transfer_matrix(frame, scenario)
    assert "carla" in set(matrix["evaluated_in"])
    assert "in carla" in transfer_display(matrix).columns
    run = tmp_path / "run"
    shutil.copytree(source, run)
    frame.drop(columns="run").to_parquet(RunLayout(run).results, index=False)
    # The report reads a run through its bundle, rewritten only when a stage ran again:
    # drop the copied one so it is made from the relabelled rows.
    shutil.rmtree(run / "bundle", ignore_errors=True)
    report = build_report([run], tmp_path / "report").read_text()
    assert "Simulator(s) carla: not in the simulator registry" in report
    assert "in carla" in (tmp_path / "report" / "transfer.md").read_text()
