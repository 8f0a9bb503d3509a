"""The method records (issue 20): a new baseline is one record and one trainer, and it
reaches the evaluate stage's results and the report's tables; a method without the
paper's figures is shown without them (no KeyError). The toy trainer writes an untrained
policy (real torch, real SB3 policy folder); the evaluation and the report are real."""

from __future__ import annotations

import shutil

import pandas as pd
import pytest
from omegaconf import OmegaConf

import sumo_grid
from sumo_grid.envs import common
from sumo_grid.pipeline import StageContext
from sumo_grid.policies.folder import save_policy
from sumo_grid.report.crosssim import build_report, table1_rows
from sumo_grid.rl.bc import build_policy
from sumo_grid.stages import evaluate as evaluate_stage
from sumo_grid.study import methods
from sumo_grid.study.layout import RunLayout
from sumo_grid.study.methods import METHODS, Method

TOY = Method("toy", "Toy baseline", "generalist", "toy/policy", "toy")


def train_toy(run_dir, scenario, simulator: str) -> None:
    """The toy baseline's trainer: an untrained [16] policy in its policy folder."""
    space = common.observation_space(scenario)
    policy = build_policy(space, len(common.Action), [16], seed=3)
    save_policy(RunLayout(run_dir).policy("toy"), policy, scenario=scenario,
                trained_in=simulator, trainer="toy")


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


def test_a_toy_method_reaches_results_and_report(tiny_run, tmp_path, toy_method,
                                                 monkeypatch):
    source, _ = tiny_run
    run = tmp_path / "run"
    shutil.copytree(source, run)
    cfg = OmegaConf.create(OmegaConf.to_container(OmegaConf.load(run / "run.json").config))
    scenario = sumo_grid.load_scenario(str(cfg.scenario))
    train_toy(run, scenario, str(cfg.simulator))
    assert toy_method.name in [m.name for m in methods.of_kind("generalist")]
    metrics = evaluate_stage.run(StageContext(cfg, run, run / "evaluate"))
    assert "toy" in metrics["evaluated"]
    results = pd.read_parquet(RunLayout(run).results)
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
    lanes = pd.read_csv(out.parent / f"lanes_{cfg.simulator}.csv")
    assert "toy" in set(lanes["method"])
    transfer = pd.read_csv(out.parent / "transfer.csv")
    assert "toy" in set(transfer["method"])
    assert "Toy baseline" in out.read_text()


def test_unknown_method_kind_is_refused():
    with pytest.raises(ValueError, match="kind"):
        methods.register(Method("bad", "Bad", "teacher"))
    assert "bad" not in METHODS


def test_a_simulator_the_report_does_not_know_is_shown(tiny_run, tmp_path):
    """A third simulator cannot be run here: its rows are the twin's, relabelled."""
    from sumo_grid.report.crosssim import simulators_in, transfer_display, transfer_matrix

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
    report = build_report([run], tmp_path / "report").read_text()
    assert "Simulator(s) carla: not in the simulator registry" in report
    assert "in carla" in (tmp_path / "report" / "transfer.md").read_text()
