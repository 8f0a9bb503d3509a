"""The merge scenario: an on-ramp whose lane ends, meaning the same in SUMO and in the twin.

Both simulators are real. Agents are pinned to a lane and a spawn position on an empty
road (``density=0``) where only the two simulators' handling of the ramp can differ:
which lanes an agent may change to on the ramp, on the acceleration lane and after it,
the lane numbers (and so the lane reward) there, and the crash at the lane's end. The
PettingZoo checks run on ``merge`` with every shipped scenario (test_pettingzoo_checks).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import traces

import sumo_grid
from sumo_grid.envs.common import Action
from sumo_grid.scenario import ScenarioError, load_scenario
from sumo_grid.scenario.loader import NETWORKS_DIR

SIMULATORS = ("sumo", "highway")
L, K, R = Action.LANE_LEFT, Action.IDLE, Action.LANE_RIGHT  # K: keep (IDLE)


@pytest.fixture(scope="module")
def merge():
    return load_scenario("merge")


def pinned(scenario, lane: int, x: float, prefer: int = 1):
    """The scenario with agent_0 alone, in ``lane`` with its front at ``x`` m, preferring
    lane ``prefer``."""
    agent = dataclasses.replace(scenario.population.agents[0], start_lane=lane,
                                preferred_lane=prefer)
    pop = dataclasses.replace(scenario.population, agents=(agent,), spawn_min=x, spawn_max=x)
    return dataclasses.replace(scenario, population=pop)


def drive(scenario, sim: str, actions: list[int]) -> list[tuple]:
    """(lane, lane range, lane component, terminated) of agent_0 after each action (IDLE
    once the sequence is used up), until its episode ends."""

    def read(env, step):
        _, _, term, _, info = step
        info = info["agent_0"]
        alive = "agent_0" in env.agents
        return (info["lane"], env.vehicle_state("agent_0").lane_range if alive else None,
                info["rc_lane_preference"], term["agent_0"])

    return traces.drive(scenario, sim, actions, read)


def test_merge_network_numbers_the_approachs_lanes():
    net = sumo_grid.scenario.load_network(NETWORKS_DIR / "merge.net.xml")
    assert net.edges == {"approach": 4, "accel": 4, "mainline": 3}
    assert "on-ramp" in net.features[0] and not net.straight
    end = net.lane_end
    assert (end.edge, end.lanes, end.x, end.next) == ("accel", (0,), 700.0, "mainline")
    assert net.barriers == {"approach": (0,)}  # the ramp beside lanes 1-3
    route = ("approach", "accel", "mainline")
    assert net.route_lanes(route) == 4
    # Scenario lanes are the approach's: the mainline goes on in lanes 1-3.
    assert net.scenario_lanes("mainline") == (1, 4)
    assert [net.lane_range("approach", k) for k in range(4)] == [(0, 1), (1, 4), (1, 4), (1, 4)]
    assert net.lane_range("accel", 0) == (0, 4) and net.lane_range("mainline", 2) == (1, 4)
    assert net.lane_extent(route, 0) == (0.0, 700.0) and net.lane_extent(route, 1) == (0.0,
                                                                                       2000.0)


# (start lane, actions, lane after each decision): front at 410 m, 25 m/s; the front is on
# the approach for 3 decisions, on the acceleration lane for 8, then on the mainline.
CASES = {
    # IDLE on the ramp: into the lane's end at x = 700 (front at 685 + 15 m) -> crash.
    "ramp idle": (0, [], [0] * 12),
    # LANE_LEFT on the approach is a no-op (barrier); on the acceleration lane it merges.
    "ramp merges": (0, [L, L, L, K, L], [0, 0, 0, 0, 1] + [1] * 15),
    # From the highway into the acceleration lane, then stay: crash at its end too.
    "into the ramp lane": (1, [R, K, K, K, R], [1, 1, 1, 1, 0] + [0] * 7),
    # After the junction, LANE_RIGHT from lane 1 is a no-op (the mainline's lanes are 1-3).
    "mainline edge": (1, [K] * 12 + [R, R], [1] * 20),
}


@pytest.mark.parametrize("case", CASES)
def test_same_actions_same_lanes_and_crash_in_both(merge, case):
    start, actions, lanes = CASES[case]
    sc = pinned(merge, start, 410.0).with_overrides(duration=20)
    runs = {sim: drive(sc, sim, actions) for sim in SIMULATORS}
    assert runs["sumo"] == runs["highway"]
    assert [row[0] for row in runs["sumo"]] == lanes
    crashed = [row[3] for row in runs["sumo"]]
    assert crashed[-1] == (lanes[-1] == 0) and not any(crashed[:-1])


def test_lane_range_and_reward_on_the_ramp_and_after(merge):
    """The lanes an agent may change to: the ramp's own lane behind the barrier, all four
    on the acceleration lane, 1-3 after the junction; the lane component pays lane 1 on
    the acceleration lane and on the mainline alike."""
    sc = pinned(merge, 0, 410.0, prefer=1).with_overrides(duration=14)
    for sim in SIMULATORS:
        rows = drive(sc, sim, [K, K, K, K, L])
        # (the last decision ends the episode: no state to read)
        assert [r[1] for r in rows] == [(0, 1)] * 3 + [(0, 4)] * 8 + [(1, 4)] * 2 + [None], sim
        assert [r[2] for r in rows] == [0.0] * 4 + [1.0] * 10, sim


def test_lane_change_just_before_the_lane_end_saves_the_agent(merge):
    """A change commanded with the front 2.5 m before the end: SUMO (which changes lanes
    after moving) makes it at once, so both go on at speed in lane 1."""
    sc = pinned(merge, 0, 447.5).with_overrides(duration=14)
    for sim in SIMULATORS:
        rows = drive(sc, sim, [K] * 10 + [L])
        assert [r[0] for r in rows] == [0] * 10 + [1] * 4, sim
        assert not any(r[3] for r in rows), sim


def test_ego_x_is_measured_from_the_lane_end_in_both(merge):
    sc = pinned(merge, 1, 410.0).with_overrides(duration=6)
    xs = {}
    for sim in SIMULATORS:
        env = sumo_grid.make_env(sc, sim, seed=0, density=0)
        try:
            seen = [env.reset(seed=0)[0]["agent_0"][0, 1]]
            seen += [env.step({})[0]["agent_0"][0, 1] for _ in range(6)]
            xs[sim] = seen
        finally:
            env.close()
    assert xs["sumo"] == pytest.approx(xs["highway"], abs=1e-5)
    # Centre 407.5 m at the start, 25 m/s: (x - 700) / 200, clipped to [-1, 1].
    assert xs["sumo"] == pytest.approx(
        [max(-1.0, (407.5 + 25 * t - 700) / 200) for t in range(7)], abs=1e-4)


@pytest.mark.parametrize("sim", SIMULATORS)
def test_background_merges_from_the_ramp_in_traffic(merge, sim):
    """The laid-out background on the ramp leaves lane 0 on its own before its end (SUMO's
    strategic lane changes; the twin's MOBIL towards its planned lane), and the agents'
    episodes run in traffic with the shipped population."""
    env = sumo_grid.make_env(merge.with_overrides(duration=20), sim, seed=0)
    try:
        env.reset(seed=3)
        start = env.background_lanes()
        on_ramp = {v for v, lane in start.items() if lane == 0}
        assert on_ramp  # the layout puts traffic on the ramp
        while env.agents:
            env.step({a: int(K) for a in env.agents})
        now = env.background_lanes()
        merged = {v for v in on_ramp if now.get(v, 1) >= 1}
        assert len(merged) >= len(on_ramp) - 1, (sim, on_ramp, now)
    finally:
        env.close()


def test_same_seed_same_traffic_in_merge(merge):
    for sim in SIMULATORS:
        runs = []
        for _ in range(2):
            env = sumo_grid.make_env(merge.with_overrides(duration=6), sim, seed=0)
            try:
                env.reset(seed=5)
                obs = [env.step({a: int(L) for a in env.agents})[0] for _ in range(6)]
                runs.append(np.concatenate([np.ravel(o[a]) for o in obs for a in sorted(o)]))
            finally:
                env.close()
        assert np.array_equal(*runs), sim


def test_a_lane_that_ends_elsewhere_stays_refused(tmp_path):
    """Only the ramp's end is accepted: the rightmost lanes ending, the others going on in
    the lanes of their number. A middle lane that ends is refused at load, as before."""
    from sumo_grid.scenario.network_build import build_network

    (tmp_path / "n.nod.xml").write_text(
        '<nodes><node id="a" x="0" y="0"/><node id="b" x="500" y="0"/>'
        '<node id="c" x="1000" y="0"/></nodes>')
    (tmp_path / "n.edg.xml").write_text(
        '<edges><edge id="one" from="a" to="b" numLanes="3" width="4" speed="30"/>'
        '<edge id="two" from="b" to="c" numLanes="2" width="4" speed="30"/></edges>')
    (tmp_path / "n.con.xml").write_text(
        '<connections><connection from="one" to="two" fromLane="0" toLane="0"/>'
        '<connection from="one" to="two" fromLane="2" toLane="1"/></connections>')
    build_network(tmp_path / "n.nod.xml", tmp_path / "n.edg.xml", tmp_path / "n.net.xml",
                  connections=tmp_path / "n.con.xml")
    assert sumo_grid.scenario.load_network(tmp_path / "n.net.xml").lane_end is None
    (tmp_path / "s.xml").write_text(
        '<scenario name="s" version="1"><network file="n.net.xml"/>'
        '<timing step_length="0.1" decision_period="1" duration="10"/><traffic density="5"/>'
        '<population route="one two" spawn_max="400"><agent preferred_lane="0"/>'
        '</population></scenario>')
    with pytest.raises(ScenarioError, match="lane 1 of edge 'one' has no connection"):
        load_scenario(tmp_path / "s.xml")


@pytest.mark.parametrize("sim", SIMULATORS)
def test_scripted_merge_leaves_the_ramp_in_traffic_and_idle_runs_into_its_end(merge, sim):
    """The ramp's agents in the shipped traffic: IDLE keeps lane 0 into its end (a crash,
    every episode); with a driver that changes left as soon as the acceleration lane allows,
    ramp agents leave lane 0 before it."""
    ramp = ("agent_0", "agent_1")
    sc = merge.with_overrides(duration=20)
    for scripted in (False, True):
        env = sumo_grid.make_env(sc, sim, seed=0)
        try:
            for seed in range(2):
                env.reset(seed=seed)
                left_ramp = dict.fromkeys(ramp, False)
                ended_in_lane0 = dict.fromkeys(ramp, False)
                while env.agents:
                    actions = {}
                    for a in env.agents:
                        state = env.vehicle_state(a)
                        actions[a] = int(L if scripted and state.lane == 0
                                         and state.lane_range == (0, 4) else K)
                    _, _, term, _, info = env.step(actions)
                    for a in ramp:
                        if a in info:
                            left_ramp[a] |= info[a]["lane"] >= 1
                            ended_in_lane0[a] |= bool(term[a]) and info[a]["lane"] == 0
                if scripted:  # (a blind change may also end in a crash with traffic)
                    assert any(left_ramp.values()), (sim, seed, left_ramp)
                else:
                    assert all(ended_in_lane0.values()) and not any(left_ramp.values()), (
                        sim, seed, ended_in_lane0)
        finally:
            env.close()
