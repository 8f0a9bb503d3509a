"""Where vehicles start: agents always placed, in real gaps, the same in both simulators.

The shipped ``dense`` scenario (3 lanes, 6 agents, 12 vehicles/km/lane) is the case that
used to fail: real SUMO and the real twin reset on it for 100 seeds without a failure.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import sumo_grid
from sumo_grid.envs import placement
from sumo_grid.scenario import ScenarioError
from sumo_grid.scenario.loader import SCENARIOS_DIR


@pytest.fixture(scope="module")
def dense():
    return sumo_grid.load_scenario("dense")


def test_free_stretches_keep_clearance():
    assert placement._free(0, 100, [50], 10) == [(0, 40), (60, 100)]
    assert placement._free(0, 100, [5, 95], 10) == [(15, 85)]
    assert placement._free(0, 100, [10, 30, 50, 70, 90], 10) == []
    assert placement._free(40, 40, [0], 10) == [(40, 40)]  # a point window, free
    assert placement._free(40, 40, [35], 10) == []


def test_agents_go_into_gaps_of_the_traffic(dense):
    rng = np.random.default_rng(0)
    pop = dense.population
    clearance = pop.spacing + pop.vtype.length
    for _ in range(200):
        taken = {k: [(float(x), (k, i)) for i, x in enumerate(
            rng.uniform(0, 1000, rng.integers(0, 12)))] for k in range(dense.lanes)}
        spots, cleared = placement.place_agents(dense, rng, taken)
        assert set(spots) == set(dense.agent_names)
        gone = set(cleared)
        for name, (lane, x) in spots.items():
            assert pop.spawn_min <= x <= pop.spawn_max
            others = [f for f, h in taken[lane] if h not in gone]
            others += [ox for a, (ol, ox) in spots.items() if a != name and ol == lane]
            assert all(abs(x - f) >= clearance - 1e-9 for f in others)


def test_packed_traffic_makes_room_instead_of_failing(dense):
    # Cars every 10 m in every lane: no gap anywhere, yet every agent gets a spot.
    taken = {k: [(float(x), (k, int(x))) for x in np.arange(0, 1000, 10.0)]
             for k in range(dense.lanes)}
    spots, cleared = placement.place_agents(dense, np.random.default_rng(1), taken)
    assert len(spots) == 6 and cleared
    clearance = dense.population.spacing + dense.population.vtype.length
    for lane, x in spots.values():  # exactly the cars within clearance of a spot went
        near = {h for f, h in taken[lane] if abs(f - x) < clearance}
        assert near <= set(cleared)


def test_same_draws_same_spots(dense):
    taken = {0: [(400.0, "a")], 1: [], 2: [(300.0, "b")]}
    a = placement.place_agents(dense, np.random.default_rng(5), taken)
    b = placement.place_agents(dense, np.random.default_rng(5), taken)
    assert a == b


@pytest.mark.parametrize("simulator", ["sumo", "highway"])
def test_dense_scenario_resets_for_100_seeds(dense, simulator):
    env = sumo_grid.make_env(dense, simulator, seed=0)
    try:
        for seed in range(100):
            obs, infos = env.reset(seed=seed)
            assert sorted(obs) == sorted(dense.agent_names) == sorted(env.agents)
            assert all(not i["crashed"] for i in infos.values())
    finally:
        env.close()


def test_dense_scenario_continues_for_many_episodes_in_sumo(dense):
    env = sumo_grid.make_env(dense, seed=0, duration=2)
    try:
        env.reset(seed=0)
        for _ in range(60):
            while env.agents:
                env.step(dict.fromkeys(env.agents, 3))  # FASTER: crashes and gaps alike
            obs, _ = env.reset()
            assert len(obs) == 6
    finally:
        env.close()


def test_both_simulators_start_the_agents_at_the_same_spots(scenario):
    starts = {}
    for simulator in ("sumo", "highway"):
        env = sumo_grid.make_env(scenario, simulator, seed=0)
        try:
            starts[simulator] = []
            for seed in range(5):
                env.reset(seed=seed)
                starts[simulator].append({a: (s.lane, float(s.ego[0]))
                                          for a, s in env._states.items()})
        finally:
            env.close()
    for sumo, twin in zip(starts["sumo"], starts["highway"], strict=True):
        assert {a: v[0] for a, v in sumo.items()} == {a: v[0] for a, v in twin.items()}
        for a, (_, x) in sumo.items():  # SUMO takes positions to the millimetre
            assert x == pytest.approx(twin[a][1], abs=1e-3)


def write_scenario(tmp_path, old: str, new: str):
    text = (SCENARIOS_DIR / "4lane.xml").read_text()
    assert old in text
    (tmp_path / "4lane.rou.xml").write_text((SCENARIOS_DIR / "4lane.rou.xml").read_text())
    path = tmp_path / "s.xml"
    path.write_text(text.replace(old, new))
    return path


def test_impossible_capacity_is_refused_at_load(tmp_path):
    path = write_scenario(tmp_path, '<agent preferred_lane="1"/>',
                          '<group count="30" preferred_lane="1"/>')
    with pytest.raises(ScenarioError, match=r"32 agents need \(32 - 1\) x 2 x \(spacing 30 "
                       r"\+ length 5\) = 2170 m of spawn range, but 4 lanes x 400 m = 1600 m"):
        sumo_grid.load_scenario(path)


def test_too_many_agents_in_one_start_lane_is_refused_at_load(tmp_path):
    path = write_scenario(tmp_path, '<agent preferred_lane="1"/>',
                          '<group count="7" start_lane="1"/>')
    with pytest.raises(ScenarioError, match=r"7 agents start in lane 1.*420 m of spawn range"):
        sumo_grid.load_scenario(path)


def test_a_population_that_just_fits_always_places(tmp_path):
    path = write_scenario(tmp_path, '<agent preferred_lane="1"/>',
                          '<group count="6" start_lane="1"/>')
    s = sumo_grid.load_scenario(path)
    s = dataclasses.replace(s, traffic=dataclasses.replace(s.traffic, vehicles=200))
    env = sumo_grid.make_env(s, "highway", seed=0)
    try:
        for seed in range(10):
            obs, _ = env.reset(seed=seed)
            assert len(obs) == 8
    finally:
        env.close()


@pytest.mark.parametrize("simulator", ["sumo", "highway"])
def test_a_warm_up_before_the_agents_still_places_them(dense, simulator):
    env = sumo_grid.make_env(dense, simulator, seed=0, warmup=2)
    try:
        for seed in range(5):
            obs, _ = env.reset(seed=seed)
            assert len(obs) == 6
    finally:
        env.close()
