"""The training log's episode statistics follow the metrics module's crash-step
convention (issue 20): the crash step counts in the last lane, so lane counts add up to
the episode length, as ``rollout.metrics.vehicle_episodes``' ``steps_lane_<k>`` do.
The infos are written by hand (the fields a step's info has): the bookkeeping is under
test, not a simulator."""

from __future__ import annotations

import pandas as pd

from sumo_grid.rl.episode_stats import EpisodeStats
from sumo_grid.rollout import metrics

COMPONENTS = {"high_speed": 0.5, "collision": 0.0, "lane_preference": 0.0,
              "route_preference": 0.0, "headway": 0.0}


def info(lane: int, crashed: bool = False) -> dict:
    comps = dict(COMPONENTS, collision=float(crashed), high_speed=0.0 if crashed else 0.5)
    return {**{f"rc_{k}": v for k, v in comps.items()}, "crashed": crashed, "lane": lane}


def test_crash_step_counts_in_its_lane_like_the_metrics(scenario):
    stats = EpisodeStats()
    steps = [(1, False), (2, False), (2, True)]
    for k, (lane, crashed) in enumerate(steps):
        stats.step(0.1, info(lane, crashed), done=k == len(steps) - 1)
    scalars = stats.scalars(scenario.lanes)
    occupancy = [scalars[f"lane_occupancy/lane_{k}"] for k in range(scenario.lanes)]
    assert stats.lengths == [3] and sum(stats.lanes.values()) == 3
    rows = pd.DataFrame([{"seed": 0, "episode": 0, "agent": "agent_0", "p": 0, "t": t,
                          "lane": lane, "crashed": crashed, "speed": 25.0, "reward": 0.1,
                          "general_reward": 0.0, "specific_reward": 0.0,
                          "preferred_lane": 1, "rc_high_speed": 0.0 if crashed else 0.5,
                          "rc_collision": float(crashed), "rc_headway": 0.0}
                         for t, (lane, crashed) in enumerate(steps)])
    episode = metrics.vehicle_episodes(rows, scenario)
    expected = [int(episode[f"steps_lane_{k}"].iloc[0]) / 3 for k in range(scenario.lanes)]
    assert occupancy == expected == [0.0, 1 / 3, 2 / 3, 0.0]
