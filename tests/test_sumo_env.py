"""The SUMO environment, on the real SUMO (libsumo): API contract, determinism, actions,
crashes, rewards, backends and resource use."""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test
from traces import assert_same, random_trace

import sumo_grid
from sumo_grid.envs import common
from sumo_grid.envs.common import Action
from sumo_grid.envs.sumo_connection import SimulatorFallbackWarning, SimulatorInUseError
from sumo_grid.scenario.loader import SCENARIOS_DIR

SHIPPED = sorted(p.stem for p in SCENARIOS_DIR.glob("*.xml") if "." not in p.stem)


@pytest.mark.parametrize("name", SHIPPED)
def test_parallel_api(name):
    env = sumo_grid.make_env(name, seed=0, duration=8)
    try:
        parallel_api_test(env, num_cycles=30)
    finally:
        env.close()


def test_same_seed_same_episode_over_many_steps():
    env = sumo_grid.make_env("4lane")
    try:
        first = random_trace(env, seed=7, steps=40)
        second = random_trace(env, seed=7, steps=40)
        other = random_trace(env, seed=8, steps=40)
    finally:
        env.close()
    assert len(first) > 10
    assert_same(first, second)
    assert not all(np.array_equal(first[1][0][a], other[1][0].get(a, 0))
                   for a in first[1][0])


def test_unseeded_reset_continues_deterministically():
    def two_episodes():
        env = sumo_grid.make_env("4lane", seed=3, duration=6)
        try:
            a = random_trace(env, seed=None, steps=6)
            b = random_trace(env, seed=None, steps=6)
        finally:
            env.close()
        return a + b

    assert_same(two_episodes(), two_episodes())


def test_observation_layout(scenario):
    env = sumo_grid.make_env("4lane", seed=0, duration=3)
    try:
        obs, infos = env.reset(seed=0)
        for agent, o in obs.items():
            assert o.shape == (5, 5) and o.dtype == np.float32
            assert env.observation_space(agent).contains(o)
            lane = infos[agent]["lane"]
            assert o[0, 0] == 1.0  # ego present
            # ego y is absolute: highway-env lane index * 4 m over the +-16 m range
            expected_y = common.to_highway_lane(lane, 4) * 4.0 / 16.0
            assert o[0, 2] == pytest.approx(expected_y, abs=1e-5)
            assert o[0, 3] == pytest.approx(25.0 / 80.0, abs=1e-5)
            others = o[1:][o[1:, 0] == 1.0]
            # the ego never observes itself: no other vehicle sits exactly on it
            assert not np.any(np.all(others[:, 1:] == 0.0, axis=1))
            assert np.all(np.diff(np.abs(others[:, 1])) >= -1e-6)  # sorted by distance
            assert np.all(others[:, 1] * 200.0 > -10.0 - 1e-3)  # nothing far behind
    finally:
        env.close()


def lanes_after(env, action, steps=1):
    _, infos = env.reset(seed=0)
    lanes = [infos["agent_0"]["lane"]]
    for _ in range(steps):
        _, _, _, _, infos = env.step({"agent_0": int(action)})
        lanes.append(infos["agent_0"]["lane"])
    return lanes


@pytest.mark.parametrize(("start", "action", "expected"), [
    (1, Action.LANE_LEFT, [1, 2, 3, 3, 3]),
    (2, Action.LANE_RIGHT, [2, 1, 0, 0, 0]),
    (0, Action.IDLE, [0, 0, 0, 0, 0]),
])
def test_lane_changes_move_one_lane_and_stay_on_road(empty_road, start, action, expected):
    env = empty_road(start)
    assert lanes_after(env, action, steps=4) == expected


def test_faster_and_slower_reach_ladder_speeds(empty_road):
    env = empty_road(1)
    env.reset(seed=0)
    speeds = []
    for action in [Action.FASTER, Action.IDLE, Action.SLOWER, Action.SLOWER, Action.IDLE,
                   Action.SLOWER, Action.IDLE]:
        _, _, _, _, infos = env.step({"agent_0": int(action)})
        speeds.append(infos["agent_0"]["speed"])
    # accel and decel are 5 m/s^2, so one 1 s decision covers a 5 m/s rung
    assert speeds == pytest.approx([30, 30, 25, 20, 20, 20, 20], abs=1e-6)


def add_blocker(env, lane, ahead, speed):
    """Put a background vehicle next to/ahead of agent_0 through SUMO itself (real SUMO:
    this only chooses where a vehicle starts)."""
    conn = env.sim.conn
    ego = env.vehicle_ids["agent_0"]
    x = conn.vehicle.getLanePosition(ego) + ahead
    conn.vehicle.add("blocker", "sumo_grid_agents", departLane=str(lane), departPos=f"{x:.2f}",
                     departSpeed=f"{speed:.2f}")
    conn.vehicle.setSpeedMode("blocker", 0)
    conn.vehicle.setLaneChangeMode("blocker", 0)
    conn.vehicle.setSpeed("blocker", speed)


def run_until_done(env, action, limit=15):
    for _ in range(limit):
        _, rewards, terms, truncs, infos = env.step({"agent_0": int(action)})
        if terms.get("agent_0") or truncs.get("agent_0"):
            return rewards, terms, truncs, infos
    raise AssertionError("agent_0 never terminated")


def test_forced_rear_end_crashes(empty_road):
    env = empty_road(1)
    env.reset(seed=0)
    add_blocker(env, lane=1, ahead=100.0, speed=10.0)  # far enough for SUMO to insert it
    rewards, terms, truncs, infos = run_until_done(env, Action.FASTER)
    info = infos["agent_0"]
    assert terms["agent_0"] and not truncs["agent_0"] and info["crashed"]
    assert info["rc_collision"] == 1.0
    assert info["rc_headway"] == 0.0  # a crash step pays only collision
    assert rewards["agent_0"] == pytest.approx(env.scenario.reward.collision)
    assert env.agents == []
    assert "blocker" not in env.sim.conn.vehicle.getIDList()  # both removed


def test_forced_cut_in_crashes(empty_road):
    env = empty_road(1)
    env.reset(seed=0)
    add_blocker(env, lane=2, ahead=1.0, speed=25.0)
    env.step({"agent_0": int(Action.IDLE)})  # the blocker is inserted alongside
    _, terms, _, infos = run_until_done(env, Action.LANE_LEFT, limit=1)
    assert terms["agent_0"] and infos["agent_0"]["rc_collision"] == 1.0


def test_safe_driving_does_not_crash(empty_road):
    env = empty_road(1)
    env.reset(seed=0)
    add_blocker(env, lane=2, ahead=1.0, speed=25.0)
    for _ in range(5):
        _, _, terms, _, infos = env.step({"agent_0": int(Action.IDLE)})
        assert not terms["agent_0"] and not infos["agent_0"]["crashed"]


def test_reward_components_and_split(empty_road):
    env = empty_road(3, 1)  # agent_0 starts in its preferred lane 3, agent_1 outside lane 2
    env.reset(seed=0)
    _, rewards, _, _, infos = env.step({"agent_0": int(Action.IDLE),
                                        "agent_1": int(Action.IDLE)})
    a0, a1 = infos["agent_0"], infos["agent_1"]
    assert a0["rc_lane_preference"] == 1.0
    assert a1["rc_lane_preference"] == 0.0
    assert a0["rc_high_speed"] == pytest.approx(0.5)  # 25 m/s in [20, 30]
    assert a0["rc_headway"] == 0.0  # agent_1 is beside, not ahead
    assert rewards["agent_0"] == pytest.approx(0.5 + env.scenario.reward.lane_preference)
    _, rewards, _, _, infos = env.step({"agent_0": int(Action.FASTER),
                                        "agent_1": int(Action.LANE_LEFT)})
    assert infos["agent_1"]["rc_lane_preference"] == 1.0
    assert infos["agent_0"]["rc_high_speed"] == pytest.approx(1.0)
    for info, reward in ((infos[a], rewards[a]) for a in rewards):
        assert info["general_reward"] + info["specific_reward"] == pytest.approx(reward)


@pytest.mark.parametrize(("speed", "expected"), [(15, 0.0), (20, 0.0), (22.5, 0.25), (30, 1.0),
                                                 (33, 1.0)])
def test_high_speed_is_clipped_linear(scenario, speed, expected):
    agent = scenario.population.agents[0]
    comps = common.reward_components(speed, 0, False, False, agent, scenario.reward)
    assert comps["high_speed"] == pytest.approx(expected)


def test_normalized_reward_keeps_split(scenario):
    cfg = scenario.with_overrides(reward_normalize=True).reward
    comps = {"high_speed": 1.0, "collision": 0.0, "lane_preference": 1.0,
             "route_preference": 0.0, "headway": 0.0}
    reward, general, specific = common.combine_reward(comps, cfg)
    assert reward == pytest.approx(1.0) and general + specific == pytest.approx(reward)
    crash = dict(comps, high_speed=0.0, collision=1.0, lane_preference=0.0)
    assert common.combine_reward(crash, cfg)[0] == pytest.approx(0.0)
    # The span is [collision, high_speed + lane]: 4lane's headway penalty (-3) is above
    # the crash (-7), so bumper to bumper at full speed in its lane maps to (2 - 3 + 7) / 9.
    close = dict(comps, headway=1.0)
    assert common.combine_reward(close, cfg)[0] == pytest.approx(6 / 9)


def test_reward_span_counts_a_negative_coefficient_at_its_worst(scenario):
    r = scenario.reward  # lane 1, speed 1, collision -7, headway -3
    assert common.reward_span(r) == (-7.0, 2.0)
    assert common.reward_span(r, common.GENERAL_COMPONENTS) == (-7.0, 1.0)
    assert common.reward_span(r, ("high_speed", "headway")) == (-3.0, 1.0)


def test_rewards_add_up_in_traffic():
    env = sumo_grid.make_env("4lane", seed=0, duration=15)
    try:
        trace = random_trace(env, seed=0, steps=15)
    finally:
        env.close()
    for _, rewards, _, _, infos in trace[1:]:
        for agent, reward in rewards.items():
            i = infos[agent]
            assert i["general_reward"] + i["specific_reward"] == pytest.approx(reward)
            assert {k for k in i if k.startswith("rc_")} == {
                f"rc_{k}" for k in common.REWARD_COMPONENTS}


def test_second_libsumo_simulation_is_refused():
    first = sumo_grid.make_env("4lane", seed=0, duration=2, warmup=0, backend="libsumo")
    second = sumo_grid.make_env("4lane", seed=0, duration=2, warmup=0, backend="libsumo")
    try:
        first.reset(seed=0)
        with pytest.raises(SimulatorInUseError, match="one simulation per process"):
            second.reset(seed=0)
        first.close()
        second.reset(seed=0)  # fine once the first is closed
    finally:
        first.close()
        second.close()


def test_default_backend_runs_a_second_simulation_over_traci_with_one_warning():
    first = sumo_grid.make_env("4lane", seed=0, duration=2, warmup=0)
    second = sumo_grid.make_env("4lane", seed=0, duration=2, warmup=0)
    try:
        first.reset(seed=0)
        with pytest.warns(SimulatorFallbackWarning, match="over TraCI") as caught:
            obs, _ = second.reset(seed=0)
            second.reset(seed=0)  # a reload of the same simulation: no second warning
        assert len(caught) == 1
        assert (first.sim.backend, second.sim.backend) == ("libsumo", "traci")
        np.testing.assert_array_equal(obs["agent_0"], first.reset(seed=0)[0]["agent_0"])
    finally:
        first.close()
        second.close()


def test_traci_backend_matches_libsumo():
    lib = sumo_grid.make_env("4lane", seed=0, duration=5, warmup=20)
    try:
        a = random_trace(lib, seed=5, steps=5)
    finally:
        lib.close()
    tra = sumo_grid.make_env("4lane", seed=0, duration=5, warmup=20, backend="traci")
    other = sumo_grid.make_env("4lane", seed=0, duration=5, warmup=20, backend="traci")
    try:
        b = random_trace(tra, seed=5, steps=5)
        other.reset(seed=1)  # several TraCI simulations in one process are fine
    finally:
        tra.close()
        other.close()
    assert_same(a, b)


def test_agents_never_change_lane_on_their_own():
    env = sumo_grid.make_env("4lane", seed=0, duration=15)
    steps = 0
    try:
        for seed in range(3):
            _, infos = env.reset(seed=seed)
            lanes = {a: i["lane"] for a, i in infos.items()}
            while env.agents:
                _, _, _, _, infos = env.step(dict.fromkeys(env.agents, int(Action.FASTER)))
                for agent, info in infos.items():
                    if not info["crashed"]:
                        assert info["lane"] == lanes[agent]  # lane-change mode 0 holds
                        steps += 1
    finally:
        env.close()
    assert steps > 30
