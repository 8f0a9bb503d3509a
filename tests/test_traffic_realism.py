"""sumo_grid/analysis/traffic_realism.py on tiny runs of both real simulators: the statistics
it reports are consistent with each other and with the background it reads, and the table
cites highD's published totals."""

from __future__ import annotations

import numpy as np
import pytest

from sumo_grid.analysis import traffic_realism as realism


def test_highd_rate_is_the_published_totals():
    assert realism.highd_rate() == pytest.approx(5600 / 45000)
    assert round(realism.highd_rate(), 2) == 0.12


@pytest.fixture(scope="module")
def tiny():
    return realism.study("4lane", range(1), duration=6)


def test_statistics_of_both_simulators(tiny):
    for sim in realism.SIMULATORS:
        r = tiny[sim]
        assert r["decisions"] == 6  # IDLE agents drive the whole (short) episode
        # About 60 background vehicles at about 22 m/s for 6 s: some 8 vehicle-km.
        assert 2 < r["vehicle_km"] < 20
        assert r["per_km"] == pytest.approx(r["lane_changes"] / r["vehicle_km"])
        assert r["per_minute"] == pytest.approx(r["lane_changes"] / r["vehicle_minutes"])
        assert r["thw"] == sorted(r["thw"]) and r["thw"][0] > 0
        assert 0 <= r["thw_below_1s"] <= 1
        assert set(r["speed_by_lane"]) <= {0, 1, 2, 3} and len(r["speed_by_lane"]) >= 2
        for mean, *q in r["speed_by_lane"].values():
            assert 0 <= q[0] <= q[1] <= q[2] <= 40 and q[0] <= mean <= q[2]
        assert sum(r["share_by_lane"].values()) == pytest.approx(1.0)


def test_table_cites_highd_beside_both(tiny):
    text = realism.table(tiny, "4lane", range(1))
    assert "Krajewski" in text and "doi:10.1109/ITSC.2018.8569552" in text
    assert "| lane changes per vehicle-km | 0.124 |" in text
    for sim in realism.SIMULATORS:
        assert f"{tiny[sim]['per_km']:.3f}" in text
    assert np.isfinite(tiny["sumo"]["vehicle_km"])


def test_highd_profile_sets_lc2013_on_every_vehicle_type(tmp_path):
    """The profile's LC2013 attributes land on every vType of a copy of the route file;
    the original is untouched."""
    from lxml import etree

    from sumo_grid.envs.sumo import with_lane_changes
    from sumo_grid.scenario.lane_changes import profile
    from sumo_grid.scenario.loader import SCENARIOS_DIR

    lc2013 = profile("highd").lc2013
    out = with_lane_changes(SCENARIOS_DIR / "4lane.rou.xml", lc2013, tmp_path / "lc.rou.xml")
    vtypes = etree.parse(str(out)).getroot().findall("vType")
    assert vtypes and all(v.get(k) == x for v in vtypes for k, x in lc2013.items())
    assert 'lcSpeedGain="0.1"' in (SCENARIOS_DIR / "4lane.rou.xml").read_text()


def test_highd_profile_changes_lanes_less_in_both_simulators():
    """Two full 4lane episodes (IDLE agents) per simulator and profile: ``highd`` changes
    lanes less often than the default in both, at most 1.5x highD's rate."""
    seeds = range(2)
    default = realism.study("4lane", seeds)
    highd = realism.study("4lane", seeds, lane_changes="highd")
    for sim in realism.SIMULATORS:
        assert highd[sim]["per_km"] < default[sim]["per_km"], sim
        assert highd[sim]["per_km"] <= 1.5 * realism.highd_rate(), (sim, highd[sim]["per_km"])


def test_default_profile_is_upstreams_mobil():
    from highway_env.vehicle.behavior import IDMVehicle

    from sumo_grid.scenario.lane_changes import PROFILES, UPSTREAM_MIN_GAIN

    assert UPSTREAM_MIN_GAIN == IDMVehicle.LANE_CHANGE_MIN_ACC_GAIN
    assert PROFILES["highway-env"].lc2013 == {}  # the route file's own LC2013 settings
