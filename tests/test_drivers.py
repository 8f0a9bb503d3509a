"""The rule-based reference drivers: their decisions on observations built by the real
observation builder, and a careful lane keeper on real SUMO."""

from __future__ import annotations

import numpy as np
import pytest

from sumo_grid.envs.common import Action, KinematicsObserver
from sumo_grid.policies.builtin import builtin
from sumo_grid.policies.drivers import CarefulLaneKeeping, Overtaking
from sumo_grid.rollout import run_episodes


def observation(scenario, lane: int, others: list[tuple[float, int, float]], speed=25.0):
    """The ego in scenario ``lane`` at x = 500 m and ``speed``; ``others``: (dx, lane,
    speed) of the surrounding vehicles."""
    width, lanes = scenario.network.lane_width, scenario.lanes

    def y(k: int) -> float:  # common frame: leftmost lane centre at 0, y to the right
        return (lanes - 1 - k) * width

    ego = np.array([500.0, y(lane), speed, 0.0])
    rest = np.array([[500.0 + dx, y(k), v, 0.0] for dx, k, v in others]).reshape(-1, 4)
    return KinematicsObserver(scenario).observe(ego, rest)[None]


def test_careful_lane_keeping_paces_itself_on_the_headway(scenario):
    driver = CarefulLaneKeeping(2, scenario, faster_above=2.0, slower_below=1.0)
    act = lambda others: int(driver.act(observation(scenario, 2, others))[0])  # noqa: E731
    assert act([]) == Action.FASTER
    assert act([(60.0, 2, 22.0)]) == Action.FASTER   # (60 - 5) / 25 = 2.2 s
    assert act([(45.0, 2, 22.0)]) == Action.IDLE     # 1.6 s
    assert act([(20.0, 2, 22.0)]) == Action.SLOWER   # 0.6 s
    assert act([(20.0, 1, 22.0)]) == Action.FASTER   # a car in the next lane is no leader
    # Out of its lane it heads back first.
    assert int(driver.act(observation(scenario, 0, []))[0]) == Action.LANE_LEFT
    assert int(driver.act(observation(scenario, 3, []))[0]) == Action.LANE_RIGHT


def test_overtaking_uses_a_clear_lane_and_returns(scenario):
    driver = Overtaking(2, scenario, trigger=1.0, ahead=30.0, behind=8.0)
    act = lambda lane, others: int(driver.act(observation(scenario, lane, others))[0])  # noqa: E731
    slow = (15.0, 2, 20.0)  # 0.4 s ahead in lane 2
    assert act(2, [slow]) == Action.LANE_LEFT                       # left (lane 3) is clear
    assert act(2, [slow, (5.0, 3, 25.0)]) == Action.LANE_RIGHT      # left taken: right
    assert act(2, [slow, (5.0, 3, 25.0), (-5.0, 1, 25.0)]) == Action.SLOWER  # boxed in
    assert act(2, [(60.0, 2, 20.0)]) == Action.FASTER               # not blocked yet
    assert act(3, []) == Action.LANE_RIGHT                          # home is clear
    assert act(3, [(2.0, 2, 25.0)]) == Action.FASTER                # home taken: wait
    # Vectorised: the rows of one batch are decided independently.
    batch = np.concatenate([observation(scenario, 2, [slow]), observation(scenario, 3, [])])
    assert driver.act(batch).tolist() == [Action.LANE_LEFT, Action.LANE_RIGHT]


def test_bad_thresholds_are_refused(scenario):
    with pytest.raises(ValueError, match="slower_below"):
        CarefulLaneKeeping(2, scenario, faster_above=1.0, slower_below=2.0)


def test_careful_lane_keeper_reaches_and_holds_its_lane_in_sumo(empty_road):
    env = empty_road(0, 3)
    team = {a.name: CarefulLaneKeeping(a.preferred_lane, env.scenario)
            for a in env.scenario.population.agents}
    rows = [r for ep in run_episodes(env, team, [3], deterministic=True) for r in ep]
    for agent in team:
        lanes = [r["lane"] for r in rows if r["agent"] == agent]
        preferred = team[agent].preferred
        assert lanes[-1] == preferred
        assert np.mean(np.array(lanes) == preferred) > 0.8
        assert not any(r["crashed"] for r in rows if r["agent"] == agent)


def test_crawler_slows_to_the_lowest_target_speed_and_holds_its_lane_in_sumo(empty_road):
    # A ladder whose lowest speed lies 15 m/s below the agents' start (25 m/s).
    env = empty_road(0, 3, target_speeds=(10.0, 20.0, 30.0))
    crawler = builtin("crawler", env.scenario)
    team = dict.fromkeys(env.possible_agents, crawler)
    rows = [r for ep in run_episodes(env, team, [3], deterministic=True) for r in ep]
    lowest = min(env.scenario.target_speeds)
    for agent, start in zip(env.possible_agents, (0, 3), strict=False):
        mine = [r for r in rows if r["agent"] == agent]
        speeds = np.array([r["speed"] for r in mine])
        assert lowest == 10.0 and speeds[0] > lowest + 5  # it slows over seconds ...
        assert np.all(np.diff(speeds[:3]) < 0)
        assert np.all(np.abs(speeds[len(speeds) // 2:] - lowest) < 1.0)  # ... and settles
        assert {r["lane"] for r in mine} == {start}  # never changes lane
        assert not any(r["crashed"] for r in mine)
    # Its decisions: SLOWER above the lowest target speed, IDLE at it.
    scenario = env.scenario
    fast, slow = observation(scenario, 1, [], speed=17.0), observation(scenario, 1, [], 10.0)
    assert crawler.act(np.concatenate([fast, slow])).tolist() == [Action.SLOWER, Action.IDLE]
