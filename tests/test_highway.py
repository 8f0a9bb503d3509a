"""The highway-env twin on the real highway-env: API contract, determinism, its speed-ups
against upstream's own road, refusal of what it cannot represent, rendering."""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest
from highway_env.road.road import Road, RoadNetwork
from pettingzoo.test import parallel_api_test
from traces import assert_same, random_trace

import sumo_grid
from sumo_grid.envs import common
from sumo_grid.envs.highway import HighwayEnv
from sumo_grid.envs.render import save_strip
from sumo_grid.scenario import ScenarioError


def make(scenario, **overrides) -> HighwayEnv:
    return sumo_grid.make_env(scenario, "highway", **{"seed": 0, "duration": 5, **overrides})


def test_parallel_api(scenario):
    env = make(scenario)
    try:
        parallel_api_test(env, num_cycles=25)
    finally:
        env.close()


def test_same_seed_same_episode_over_many_steps(scenario):
    env, twin = make(scenario, duration=12), make(scenario, duration=12)
    first = random_trace(env, seed=7, steps=12)
    again = random_trace(env, seed=7, steps=12)  # the same env, reset with the same seed
    fresh = random_trace(twin, seed=7, steps=12)  # a second env
    other = random_trace(env, seed=8, steps=12)
    assert len(first) > 3
    assert_same(first, again)
    assert_same(first, fresh)
    with pytest.raises(AssertionError):
        assert_same(first, other)


def test_unseeded_reset_continues_deterministically(scenario):
    runs = []
    for _ in range(2):
        env = make(scenario)
        env.reset(seed=3)
        runs.append([env.reset()[0] for _ in range(2)])
    for a, b in zip(*runs, strict=True):
        for agent in a:
            np.testing.assert_array_equal(a[agent], b[agent])


def test_infos_and_per_agent_rewards(scenario):
    env = make(scenario)
    obs, infos = env.reset(seed=0)
    assert set(obs) == set(env.possible_agents) == set(scenario.agent_names)
    obs, rewards, _, _, infos = env.step(dict.fromkeys(env.agents, int(common.Action.IDLE)))
    for agent, info in infos.items():
        for key in ("rc_high_speed", "general_reward", "specific_reward", "lane",
                    "speed", "crashed"):
            assert key in info
        assert rewards[agent] == pytest.approx(info["general_reward"] + info["specific_reward"])
        state = env._states[agent]
        comps = common.reward_components(state.forward_speed, state.lane, False, False,
                                         env._specs[agent], env.scenario.reward)
        assert common.components_of(info) == comps  # each agent's own, not agent_0's
        assert 0 <= info["lane"] < scenario.lanes


def test_twin_road_is_upstream_road_bit_for_bit(scenario):
    """The speed-ups (agent-only collision checks, neighbour bisection, closed-form closest
    lane) against upstream's Road and RoadNetwork over the same scene, 150 substeps with
    agents pushed to 30 m/s into traffic so that lane changes and crashes happen. With
    upstream's vehicles as the background (the batched one: tests/test_twin_traffic.py)."""
    env = make(scenario, traffic="upstream")
    env.reset(seed=5)
    for vehicle in env._vehicles.values():
        vehicle.target_speed = 30.0
    road = env.core.road
    plain = copy.deepcopy(road)
    plain.__class__, plain.network.__class__ = Road, RoadNetwork
    changes = 0
    for _ in range(150):
        for r in (road, plain):
            r.act()
            r.step(0.1)
        for a, b in zip(road.vehicles, plain.vehicles, strict=True):
            assert np.array_equal(a.position, b.position)
            assert (a.heading, a.speed, a.crashed, a.lane_index, a.target_lane_index) == (
                b.heading, b.speed, b.crashed, b.lane_index, b.target_lane_index)
            changes += a.lane_index != a.target_lane_index
    assert changes > 0
    env.close()


def test_crash_removes_both_vehicles_and_only_that_agent_leaves(scenario):
    from highway_env.vehicle.kinematics import Vehicle

    env = make(scenario, density=0)
    env.reset(seed=0)
    ego = env._vehicles["agent_0"]
    # A standing car 40 m ahead of agent_0 (a plain Vehicle: it never accelerates).
    wall = Vehicle(env.core.road, ego.position + np.array([40.0, 0.0]), 0.0, 0.0)
    wall.check_collisions = False
    env.core.road.vehicles.append(wall)
    for _ in range(4):
        _, rewards, terms, _, infos = env.step(dict.fromkeys(env.agents, 1))
        if terms.get("agent_0"):
            break
    assert terms["agent_0"] and infos["agent_0"]["crashed"]
    assert common.components_of(infos["agent_0"]) == {
        "high_speed": 0.0, "collision": 1.0, "lane_preference": 0.0, "route_preference": 0.0,
        "headway": 0.0}
    assert rewards["agent_0"] == scenario.reward.collision
    assert wall not in env.core.road.vehicles and ego not in env.core.road.vehicles
    assert "agent_0" not in env.agents and set(env.agents) == {"agent_1", "agent_2"}


def test_refuses_a_network_it_cannot_represent(scenario):
    net = dataclasses.replace(scenario.network, straight=False,
                              features=("2 edges (junctions or ramps)",))
    ramped = dataclasses.replace(scenario, network=net)
    with pytest.raises(ScenarioError, match=r"2 edges \(junctions or ramps\)"):
        sumo_grid.make_env(ramped, "highway")


@pytest.mark.parametrize("traffic", ["batched", "upstream"])
def test_background_and_timing_come_from_the_scenario(scenario, traffic):
    env = make(scenario, traffic=traffic)
    env.reset(seed=0)
    road = env.core.road
    background = [v for v in road.vehicles if v not in env._vehicles.values()]
    if traffic == "batched":
        assert not background  # all of it is in the batch
        assert len(road.traffic) == len(env.background()) == scenario.traffic.vehicles
        speeds = list(road.traffic.target_speed)
    else:
        assert len(background) == len(env.background()) == scenario.traffic.vehicles
        speeds = [v.target_speed for v in background]
    assert scenario.traffic.speed_min <= min(speeds) <= max(speeds) <= scenario.traffic.speed_max
    assert env.core.config["simulation_frequency"] == 10
    for vehicle in env._vehicles.values():
        assert vehicle.speed == scenario.population.initial_speed
        assert list(vehicle.target_speeds) == list(scenario.target_speeds)
        assert scenario.population.spawn_min <= vehicle.position[0] + 2.5 <= (
            scenario.population.spawn_max)
    assert not any(v.check_collisions for v in background)


def test_rgb_array_frames_and_strip(scenario, tmp_path):
    env = make(scenario, render_mode="rgb_array")
    env.reset(seed=0)
    frames = [env.render()]
    env.step(dict.fromkeys(env.agents, 1))
    frames.append(env.render())
    env.close()
    assert frames[0].ndim == 3 and frames[0].shape[2] == 3 and frames[0].dtype == np.uint8
    assert frames[0].std() > 0  # something was drawn
    assert not np.array_equal(frames[0], frames[1])
    path = save_strip(frames, tmp_path / "strip.png")
    assert path.stat().st_size > 0


def test_overrides_reach_the_twin(scenario):
    env = make(scenario, density=2, vehicles=7, agents=2)
    obs, _ = env.reset(seed=0)
    assert len(env.background()) == round(2 * 2.5 * 4)  # 2 vehicles/km/lane on 2.5 km, 4 lanes
    assert env.possible_agents == ["agent_0", "agent_1"]
    assert obs["agent_0"].shape == (7, 5) == env.observation_space("agent_0").shape
