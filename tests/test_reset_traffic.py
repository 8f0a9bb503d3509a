"""A seeded reset lays the background out at t = 0: its traffic against the old reset's
(an empty road filled by the flows for 120 s), real SUMO and the real twin.

Compared over 5 seeds: vehicles on the road (within 10%), density per lane (within 2 per
km) and the mean speed (within 2 m/s: laid-out cars start at their desired speeds, so the
mean is higher and the spread narrower than in the platoons a long warm-up forms; see
docs/results/reset_traffic.md).
"""

from __future__ import annotations

import numpy as np
import pytest

from sumo_grid.analysis import reset_traffic


@pytest.fixture(scope="module")
def stats(scenario):
    seeds = range(5)
    return {setup: reset_traffic.statistics(
        reset_traffic.snapshots(scenario, setup, seeds, 120.0)[0], scenario)
        for setup in reset_traffic.SETUPS}


def test_layout_keeps_the_warmed_up_traffic(stats, scenario):
    ref, new = stats["warmed-up"], stats["layout"]
    assert new["vehicles"] == pytest.approx(ref["vehicles"], rel=0.10)
    for k in range(scenario.lanes):
        assert abs(new[f"lane_{k}"] - ref[f"lane_{k}"]) <= 2.0, (k, new, ref)
    assert abs(new["speed_mean"] - ref["speed_mean"]) <= 2.0


def test_both_simulators_lay_out_the_same_traffic(stats):
    assert stats["layout"] == pytest.approx(stats["twin"], abs=1e-3)


def test_statistics_of_a_known_road(scenario):
    rows = [np.array([[0, 10.0, 20.0], [1, 50.0, 22.0], [1, 90.0, 24.0]])]
    s = reset_traffic.statistics(rows, scenario)
    assert s["vehicles"] == 3 and s["lane_1"] == pytest.approx(2 / 2.5)
    assert s["speed_mean"] == pytest.approx(22.0)
