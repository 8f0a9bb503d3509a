"""GRID's route figures and the route metrics on real exit recordings.

The recordings are real (SUMO, random policy, agents starting 100 m before the split). The
"fits" are the ground truth itself and the truth with the route component moved from R_s
to R_g: the figures must tell the two apart, which no trained model is needed for.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import exit_near_split

import sumo_grid
from sumo_grid.data import plan_shards, read_recordings
from sumo_grid.data.writer import RecordingWriter
from sumo_grid.grid import GridDataset
from sumo_grid.grid.assessment import summarise_route
from sumo_grid.grid.diagnostics import route_figures
from sumo_grid.policies import RandomPolicy
from sumo_grid.rollout import run_episodes
from sumo_grid.rollout.metrics import summarise, vehicle_episodes


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    sc = exit_near_split()
    root = tmp_path_factory.mktemp("exit-grid")
    env = sumo_grid.make_env(sc, "sumo", seed=0, duration=10, density=0)
    try:
        plan = plan_shards([0], episodes=4, per_shard=4, seed=0)
        w = RecordingWriter(root, {"run_id": "r", "simulator": "sumo", "scenario": "exit"},
                            plan)
        rows = []
        for ep in run_episodes(env, dict.fromkeys(env.possible_agents, RandomPolicy()),
                               list(plan[0].seeds), deterministic=False, rng_salt=0):
            rows += ep
        w.write(plan[0], rows)
    finally:
        env.close()
    return root


@pytest.fixture(scope="module")
def data(recording) -> GridDataset:
    return GridDataset.from_recordings(recording)


def test_route_figures_tell_r_s_from_r_g(data):
    rows = data.rows
    truth_g = rows["general_reward"].to_numpy(np.float64)
    truth_s = rows["specific_reward"].to_numpy(np.float64)
    coef = sumo_grid.load_scenario("exit").reward.route_preference
    route = coef * rows["rc_route_preference"].to_numpy(np.float64)

    right = route_figures(truth_g, truth_s, data)
    assert set(right) == {"agent_0", "agent_1", "agent_2", "agent_3"}
    measured = [a for a, v in right.items() if v["rows_on"] and v["rows_off"]]
    assert measured  # random lane changes put some agents on each branch
    for a in measured:
        v = right[a]
        assert v["route_gap_specific"] == pytest.approx(v["route_gap_specific_truth"])
        assert v["route_gap_general"] == pytest.approx(v["route_gap_general_truth"])
        # The lane preference shares R_s, so the route component is part of it only.
        assert v["pearson_route_specific"] > 0

    leaked = route_figures(truth_g + route, truth_s - route, data)
    for a in measured:
        v, truth = leaked[a], right[a]
        assert v["route_gap_general"] == pytest.approx(truth["route_gap_general_truth"] + coef)
        assert v["route_gap_specific"] == pytest.approx(truth["route_gap_specific_truth"] - coef)
    # Over seeds: the mean of each fitted figure; the truth's are kept as they are.
    summary = summarise_route([right, leaked])
    a = measured[0]
    assert summary[a]["route_gap_general"] == pytest.approx(
        right[a]["route_gap_general_truth"] + coef / 2)
    assert summary[a]["route_gap_general_truth"] == right[a]["route_gap_general_truth"]


def test_no_route_figures_without_route_preferences(data):
    rows = data.rows.copy()
    rows["preferred_route"] = ""
    plain = dataclasses.replace(data, rows=rows)
    assert route_figures(np.zeros(len(data)), np.zeros(len(data)), plain) == {}


def test_route_metrics_per_vehicle_episode(recording):
    scenario = sumo_grid.load_scenario("exit")
    rows = read_recordings(recording)
    episodes = vehicle_episodes(rows, scenario)
    last = rows[rows["route"] != ""].groupby(["seed", "agent"])["route"].last()
    for _, ep in episodes.iterrows():
        taken = last.get((ep["seed"], ep["agent"]), "")
        assert ep["route_taken"] == taken
        if taken:
            assert ep["took_preferred"] == float(taken == ep["preferred_route"])
        else:
            assert np.isnan(ep["took_preferred"])
    summary = summarise(episodes, scenario)
    known = episodes["took_preferred"].dropna()
    assert summary["preferred_route_taken"]["mean"] == pytest.approx(known.mean())
    assert sum(summary["route_share"].values()) == pytest.approx(1.0)
    # A straight road's summary has no route figures.
    plain = summarise(vehicle_episodes(rows, sumo_grid.load_scenario("4lane")),
                      sumo_grid.load_scenario("4lane"))
    assert "preferred_route_taken" not in plain
