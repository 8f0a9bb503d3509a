"""The demonstrators' headway shaping reads the leader's gap from real observations."""

from __future__ import annotations

import numpy as np
import pytest

from sumo_grid.envs.common import KinematicsObserver
from sumo_grid.rl.shaping import HeadwayShaping


def test_headway_from_the_observation(scenario):
    observe = KinematicsObserver(scenario).observe
    lane = scenario.network.lane_width
    ego = np.array([500.0, lane, 25.0, 0.0])  # (x, y, vx, vy), common frame
    obs = np.stack([
        # leader 30 m ahead in the same lane (25 m bumper gap at 25 m/s: 1 s), a car
        # beside it in the next lane and one behind (neither counts)
        observe(ego, np.array([[530.0, lane, 22.0, 0.0], [510.0, 2 * lane, 22.0, 0.0],
                               [480.0, lane, 30.0, 0.0]])),
        observe(ego, np.array([[520.0, 2 * lane, 22.0, 0.0]])),  # no leader
        observe(ego, np.array([[504.0, lane, 22.0, 0.0]])),  # touching: headway 0
    ])
    hook = HeadwayShaping(scenario, coef=2.0, min_headway=1.5)
    np.testing.assert_allclose(hook.headway(obs), [1.0, np.inf, 0.0], atol=1e-5)
    np.testing.assert_allclose(hook.penalty(obs), [1 / 3, 0.0, 1.0], atol=1e-5)
    with pytest.raises(ValueError, match="min_headway > 0"):
        HeadwayShaping(scenario, coef=1.0, min_headway=0.0)
