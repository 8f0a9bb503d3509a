"""The rule-based demonstrator population (``record.demonstrators=drivers``): the epsilon
mix's draws and shares, the ippo stage turned off, and the whole tiny study recorded from
the drivers in a real SUMO subprocess (manifest, BC's demonstrations, evaluation)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from omegaconf import OmegaConf

from sumo_grid import pipeline
from sumo_grid.data import read_recordings
from sumo_grid.envs.common import Action
from sumo_grid.pipeline import run_stages
from sumo_grid.policies.drivers import EpsilonMix, Overtaking, check_demonstrators, driver_team
from sumo_grid.policies.protocol import sample_actions
from tests.test_drivers import observation


def batch(scenario, n=4000):
    """``n`` rows of real observations: the ego blocked, free, and out of its lane."""
    rows = [observation(scenario, 2, [(15.0, 2, 20.0)]), observation(scenario, 2, []),
            observation(scenario, 3, [])]
    return np.concatenate([rows[i % 3] for i in range(n)])


def test_epsilon_mix_keeps_the_drivers_choice_at_zero_and_in_greedy_mode(scenario):
    obs = batch(scenario, 300)
    driver = Overtaking(2, scenario)
    chosen = driver.act(obs)
    assert set(chosen.tolist()) == {Action.LANE_LEFT, Action.FASTER, Action.LANE_RIGHT}
    rng = np.random.default_rng(0)
    np.testing.assert_array_equal(EpsilonMix(driver, 0.0).act(obs, deterministic=False,
                                                               rng=rng), chosen)
    np.testing.assert_array_equal(EpsilonMix(driver, 0.7).act(obs, deterministic=True), chosen)


def test_epsilon_mix_replaces_the_stated_share_with_uniform_actions(scenario):
    obs = batch(scenario)
    driver = Overtaking(2, scenario)
    chosen = driver.act(obs)
    for eps in (0.1, 0.5, 1.0):
        acts = EpsilonMix(driver, eps).act(obs, deterministic=False,
                                           rng=np.random.default_rng(1))
        # A random action differs from the driver's with probability 4/5.
        changed = float(np.mean(acts != chosen))
        assert abs(changed - eps * 4 / 5) < 0.03, (eps, changed)
    counts = np.bincount(EpsilonMix(driver, 1.0).act(obs, deterministic=False,
                                                     rng=np.random.default_rng(2)),
                         minlength=len(Action))
    assert np.all(np.abs(counts / len(obs) - 0.2) < 0.03), counts


def test_epsilon_mix_draws_once_per_row_like_every_policy(scenario):
    obs = batch(scenario, 50)
    a, b = np.random.default_rng(3), np.random.default_rng(3)
    EpsilonMix(Overtaking(2, scenario), 0.3).act(obs, deterministic=False, rng=a)
    sample_actions(np.full((50, len(Action)), 0.2), deterministic=False, rng=b)
    assert a.random() == b.random()  # both generators are at the same point


def test_the_way_back_asks_for_a_shorter_gap_than_leaving(scenario):
    def act(driver, others):
        return int(driver.act(observation(scenario, 3, others))[0])  # out of lane 2

    driver = Overtaking(2, scenario)  # leaves with 30 m clear ahead, returns with 20 m
    assert act(driver, [(25.0, 2, 25.0)]) == Action.LANE_RIGHT
    assert act(driver, [(15.0, 2, 25.0)]) == Action.FASTER  # waits
    assert act(driver, [(-5.0, 2, 25.0)]) == Action.FASTER  # a car close behind: waits
    assert act(Overtaking(2, scenario, return_ahead=None), [(25.0, 2, 25.0)]) == Action.FASTER
    assert act(Overtaking(2, scenario, return_ahead=12.0, return_behind=4.0),
               [(15.0, 2, 25.0), (-5.0, 2, 25.0)]) == Action.LANE_RIGHT


def test_driver_team_drives_each_agent_towards_its_own_lane(scenario):
    team = driver_team(scenario, 0.0)
    for agent in scenario.population.agents:
        lane = agent.preferred_lane
        away = 0 if lane != 0 else scenario.lanes - 1
        action = team[agent.name].act(observation(scenario, away, []))[0]
        assert action == (Action.LANE_LEFT if away < lane else Action.LANE_RIGHT)


@pytest.mark.parametrize(("demonstrators", "epsilons", "match"), [
    ("experts", [0.0], "record.demonstrators=experts: not a population"),
    ("drivers", [], r"record.epsilons=\[\]"),
    ("drivers", [0.5, 1.5], r"record.epsilons=\[0.5, 1.5\]: .* each in \[0, 1\]"),
])
def test_bad_demonstrator_settings_are_refused(demonstrators, epsilons, match):
    with pytest.raises(ValueError, match=match):
        check_demonstrators(demonstrators, epsilons)


def test_a_stage_the_configuration_turns_off_is_passed_over(tmp_path, monkeypatch):
    """The pipeline rule the ippo stage uses: an off stage does not run, and the stages
    after it run without its folder."""
    monkeypatch.setattr(pipeline, "STAGES", {})
    ran = []
    pipeline.stage("make", inputs=("x",), off_when=lambda c: "x is 1" if c.x == 1 else None
                   )(lambda ctx: ran.append("make") or {})
    pipeline.stage("use", inputs=("x",), after=("make",))(lambda ctx: ran.append("use") or {})
    lines = []
    run_stages(OmegaConf.create({"x": 1}), tmp_path, [], log=lines.append)
    assert ran == ["use"] and not (tmp_path / "make").exists()
    assert "[make] not run: x is 1" in lines
    run_stages(OmegaConf.create({"x": 0}), tmp_path, [], log=lines.append)
    assert ran == ["use", "make", "use"]  # on again: make runs, use runs on its output


def test_the_tiny_study_recorded_from_the_drivers(tiny_drivers_run):
    out, proc = tiny_drivers_run
    assert "[ippo] not run: record.demonstrators=drivers" in proc.stdout
    assert not (out / "ippo").exists()
    manifest = json.loads((out / "record" / "manifest.json").read_text())
    assert manifest["demonstrators"] == "drivers"
    assert manifest["epsilons"] == [1.0, 0.0] and manifest["checkpoints"] == [0, 1]
    frame = read_recordings(out / "record")
    assert sorted(frame["checkpoint"].unique()) == [0, 1]
    record = json.loads((out / "record" / "metrics.json").read_text())
    assert set(record["drivers"]["evaluation"]) == {"drivers", "random", "idle"}
    assert "expert" in record["drivers"]["checks"]
    assert (out / "record" / "drivers" / "lane_occupancy.md").stat().st_size > 0
    # The expert demonstrations are the drivers at the last level (epsilon 0): every
    # recorded action is the deterministic driver's on its recorded observation.
    expert = json.loads((out / "record" / "expert" / "manifest.json").read_text())
    assert expert["tag"] == "expert" and expert["checkpoints"] == [1]
    baselines = json.loads((out / "baselines" / "metrics.json").read_text())
    assert "rule-based drivers" in baselines["evaluation"]
    generalist = json.loads((out / "generalist" / "metrics.json").read_text())
    assert "rule-based drivers" in generalist["evaluation"]
    finetune = json.loads((out / "finetune" / "metrics.json").read_text())
    assert finetune["wrong_prior"]["trained"] is True
    evaluate = json.loads((out / "evaluate" / "metrics.json").read_text())
    assert any("record.demonstrators=drivers" in line for line in evaluate["skipped"])
    assert "overtaking" in evaluate["evaluated"]
    assert (out / "report" / "report.md").stat().st_size > 0


def test_the_populations_page_sets_both_studies_side_by_side(tiny_run, tiny_drivers_run,
                                                              tmp_path):
    from sumo_grid.analysis.demonstrator_populations import main

    page = tmp_path / "populations.md"
    assert main([str(tiny_run[0]), str(tiny_drivers_run[0]), "--out", str(page)]) == 0
    text = page.read_text()
    assert "python -m sumo_grid.analysis.demonstrator_populations" in text
    assert "### Across populations" in text
    header = next(ln for ln in text.splitlines() if ln.startswith("| claim"))
    assert "ippo, sumo" in header and "drivers, sumo" in header
    bar = [ln for ln in text.splitlines() if ln.startswith("| ippo ") or
           ln.startswith("| drivers ")]
    assert len(bar) == 6  # three agents of each population against the bar
    assert "## Demonstrators: drivers" in text and "## Demonstrators: ippo" in text


def test_the_populations_page_refuses_an_unfinished_run(tmp_path, capsys):
    from sumo_grid.analysis.demonstrator_populations import main

    assert main([str(tmp_path)]) == 2
    assert "no evaluate/results.parquet" in capsys.readouterr().err
