"""The exit scenario: a choice of route that means the same in SUMO and in the twin.

Both simulators are real. Agents are pinned to a lane and a spawn position on an empty
road (``density=0``), so that nothing but the two simulators' handling of the split can
differ: which branch the lane leads onto, when the vehicle is on it, what the route
component pays and which lanes the branch offers.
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
from sumo_grid.scenario.network_build import build_network

SIMULATORS = ("sumo", "highway")
L, K, R = Action.LANE_LEFT, Action.IDLE, Action.LANE_RIGHT  # K: keep (IDLE)


@pytest.fixture(scope="module")
def exit_scenario():
    return load_scenario("exit")


def pinned(scenario, lanes: list[int], x: float, prefs: list[str] | None = None):
    """The scenario with agents in ``lanes`` whose fronts start at ``x`` m, preferring the
    branches ``prefs`` (default: the shipped agents' preferences)."""
    agents = []
    for k, lane in enumerate(lanes):
        spec = dataclasses.replace(scenario.population.agents[k], start_lane=lane)
        if prefs is not None:
            spec = dataclasses.replace(spec, preferred_route=(prefs[k],))
        agents.append(spec)
    pop = dataclasses.replace(scenario.population, agents=tuple(agents), spawn_min=x,
                              spawn_max=x)
    return dataclasses.replace(scenario, population=pop)


def named(env, info: dict) -> dict:
    """``info`` with its route codes read back as branch names (``env.route_names``)."""
    return info | {k: env.route_names[info[k]] for k in ("route", "preferred_route")}


def drive(scenario, sim: str, actions: list[int], **overrides) -> list[dict]:
    """agent_0's info after each action (IDLE once the sequence is used up, to the end)."""
    return traces.drive(scenario, sim, actions,
                        lambda env, step: named(env, step[4]["agent_0"]), **overrides)


def both(scenario, actions, **overrides) -> dict[str, list[dict]]:
    return {sim: drive(scenario, sim, actions, **overrides) for sim in SIMULATORS}


def trace(infos: list[dict]) -> list[tuple]:
    return [(i["lane"], i["route"], i["rc_route_preference"])
            for i in infos]


# --- the network ---------------------------------------------------------------------------

def test_exit_network_divides_by_lane():
    net = sumo_grid.scenario.load_network(NETWORKS_DIR / "exit.net.xml")
    assert net.edges == {"approach": 4, "mainline": 3, "ramp": 1}
    assert not net.straight and "off-ramp" in net.features[0]
    split = net.split
    assert split.trunk == "approach" and split.x == 1000.0
    assert split.branches == {"ramp": (0,), "mainline": (1, 2, 3)}
    # Scenario lanes are the approach's: the mainline goes on in lanes 1-3.
    assert net.scenario_lanes("mainline") == (1, 4) and net.scenario_lanes("ramp") == (0, 1)
    assert net.edge_lengths == {"approach": 1000.0, "mainline": 1000.0, "ramp": 1000.0}


# --- parity: same actions, same route ----------------------------------------------------

@pytest.mark.parametrize(("start", "actions", "branch"), [
    (3, [R, R, R], "ramp"),            # the scripted exit from the left lane
    (3, [], "mainline"),               # IDLE from the left lane misses it
    (0, [], "ramp"),                   # IDLE in the exit lane takes it: no routing by SUMO
    (0, [K] * 10 + [L], "mainline"),   # leaves the exit lane late, still in time
    (1, [R, K, K, K, K, K, L, L], "mainline"),
])
def test_same_actions_reach_the_same_route_in_both(exit_scenario, start, actions, branch):
    sc = pinned(exit_scenario, [start], x=710.0, prefs=["ramp"]).with_overrides(duration=20)
    runs = both(sc, actions)
    assert trace(runs["sumo"]) == trace(runs["highway"])
    assert runs["sumo"][-1]["route"] == branch
    passed = [i["step"] for i in runs["sumo"] if i["route"]]
    # Front at 710 m, 25 m/s: the split (1000 m) is passed during decision 12.
    assert passed[0] == 12


def test_ego_x_is_measured_from_the_split_in_both(exit_scenario):
    """As exit-v0's ExitObservation: the ego row's x counts from the split (x range
    +-200 m), so the exit lane (before) and the ramp (after) read differently."""
    sc = pinned(exit_scenario, [0], x=910.0).with_overrides(duration=8)
    xs = {}
    for sim in SIMULATORS:
        env = sumo_grid.make_env(sc, sim, seed=0, density=0)
        try:
            obs, _ = env.reset(seed=0)
            seen = [obs["agent_0"][0, 1]]
            for _ in range(8):
                seen.append(env.step({})[0]["agent_0"][0, 1])
            xs[sim] = seen
        finally:
            env.close()
    assert xs["sumo"] == pytest.approx(xs["highway"], abs=1e-5)
    # Centre 907.5 m at the start, 25 m/s: (x - 1000) / 200.
    assert xs["sumo"] == pytest.approx([(907.5 + 25 * t - 1000) / 200 for t in range(9)],
                                       abs=1e-4)


def test_lane_change_just_before_the_split_takes_the_new_lanes_branch(exit_scenario):
    """A change commanded with the front 1 m before the split: SUMO (which changes lanes
    after moving) makes it at once, so both go on at speed onto the new lane's branch."""
    for start, action, branch in ((1, R, "ramp"), (0, L, "mainline")):
        sc = pinned(exit_scenario, [start], x=999.0).with_overrides(duration=4)
        runs = both(sc, [action])
        for infos in runs.values():
            assert [i["route"] for i in infos] == [branch] * 4
            assert min(i["speed"] for i in infos) > 24.9


def test_branches_offer_their_own_lanes_only(exit_scenario):
    """After the split the mainline has lanes 1-3 and the ramp lane 0, in both."""
    main = pinned(exit_scenario, [1], x=980.0).with_overrides(duration=6)
    ramp = pinned(exit_scenario, [0], x=980.0).with_overrides(duration=6)
    for sc, actions, lanes in ((main, [K, R, R, L, L, L], [1, 1, 1, 2, 3, 3]),
                               (ramp, [K, L, L, R, K, K], [0] * 6)):
        runs = both(sc, actions)
        for infos in runs.values():
            assert [i["lane"] for i in infos] == lanes


# --- the route component ---------------------------------------------------------------

@pytest.mark.parametrize("sim", SIMULATORS)
def test_route_component_paid_on_the_preferred_branch_only(exit_scenario, sim):
    """Two agents take the ramp, two the mainline; agents 0 and 2 are on their preferred
    branch. Nothing is paid before the split, nor on the other branch."""
    sc = pinned(exit_scenario, [0, 0, 2, 2], x=850.0, prefs=["ramp", "mainline", "mainline",
                                                               "ramp"])
    sc = dataclasses.replace(sc, population=dataclasses.replace(
        sc.population, spawn_min=700.0, spawn_max=900.0)).with_overrides(duration=15)
    env = sumo_grid.make_env(sc, sim, seed=0, density=0)
    try:
        env.reset(seed=0)
        paid = {a: [] for a in env.agents}
        seen = {a: set() for a in env.agents}
        for _ in range(15):
            infos = env.step({})[4]
            for a, info in infos.items():
                info = named(env, info)
                rc = info["rc_route_preference"]
                paid[a].append(rc)
                seen[a].add(info["route"])
                assert rc == float(info["on_preferred_route"])
                assert rc == float(info["route"] != "" and info["route"] ==
                                   info["preferred_route"])
                if info["route"] == "":
                    assert rc == 0.0
        assert all(seen[a] == {"", "ramp"} for a in ("agent_0", "agent_1"))
        assert all(seen[a] == {"", "mainline"} for a in ("agent_2", "agent_3"))
        assert sum(paid["agent_0"]) > 0 and sum(paid["agent_2"]) > 0
        assert sum(paid["agent_1"]) == 0 and sum(paid["agent_3"]) == 0
        # The specific reward carries it, with the scenario's coefficient.
        assert info["specific_reward"] >= 0.0
    finally:
        env.close()


def careful(env, change: bool) -> int:
    """Keep 30 m to the car ahead (SLOWER below it); with ``change``, move one lane to the
    right whenever 20 m around the spot there are clear."""
    state = env.vehicle_state("agent_0")
    gap = env.gap_m("agent_0")
    if gap is not None and gap < 30.0:
        return int(Action.SLOWER)
    if change and state.lane > 0:
        width = env.scenario.network.lane_width
        y_right = state.ego[1] + width  # the common frame's y runs to the driver's right
        rel = state.others - state.ego
        beside = (abs(state.others[:, 1] - y_right) < width / 2) & (abs(rel[:, 0]) < 20.0)
        if not beside.any():
            return int(R)
    return int(K)


@pytest.mark.parametrize("sim", SIMULATORS)
def test_scripted_exit_reaches_the_ramp_in_traffic_and_idle_misses_it(exit_scenario, sim):
    """In the shipped traffic, from the left lane 600 m before the split: changing right
    whenever the lane is clear reaches the ramp; keeping the lane ends on the mainline."""
    def run(change: bool) -> list[str]:
        sc = pinned(exit_scenario, [3], x=400.0, prefs=["ramp"])
        env = sumo_grid.make_env(sc, sim, seed=1)
        try:
            env.reset(seed=1)
            routes = []
            while env.agents:
                infos = env.step({"agent_0": careful(env, change)})[4]
                routes.append(named(env, infos["agent_0"])["route"])
                assert not infos["agent_0"]["crashed"]
            return routes
        finally:
            env.close()

    taken = run(change=True)
    assert taken[-1] == "ramp" and taken.count("ramp") >= 5
    assert run(change=False)[-1] == "mainline"


# --- bad input ---------------------------------------------------------------------------

def _scenario_file(tmp_path, agent: str, network: str = 'name="exit"',
                   population: str = 'route="approach"'):
    text = (load_scenario("exit").path.read_text()
            .replace('<network name="exit"/>', f"<network {network}/>")
            .replace('population route="approach"', f"population {population}")
            .replace('<agent preferred_route="ramp" preferred_lane="3"/>', agent))
    path = tmp_path / "bad.xml"
    path.write_text(text)
    (tmp_path / "exit.rou.xml").write_text(
        (load_scenario("exit").path.parent / "exit.rou.xml").read_text())
    return path


@pytest.mark.parametrize(("agent", "match"), [
    ('<agent preferred_route="offramp"/>', "'offramp' is not in exit.net.xml"),
    ('<agent preferred_route="approach"/>', "is not a branch of the split"),
    ('<agent preferred_route="ramp mainline"/>', "is not a branch of the split"),
])
def test_bad_preferred_route_is_refused_at_load(tmp_path, agent, match):
    path = _scenario_file(tmp_path, agent)
    with pytest.raises(ScenarioError, match=match) as err:
        load_scenario(path)
    assert err.value.file == str(path) and err.value.line is not None
    assert "ramp" in str(err.value)  # the remedy names the edges to use


def test_route_preference_on_a_straight_network_is_refused(tmp_path):
    text = load_scenario("4lane").path.read_text().replace(
        '<agent preferred_lane="3"/>', '<agent preferred_lane="3" preferred_route="highway"/>')
    path = tmp_path / "straight.xml"
    path.write_text(text)
    (tmp_path / "4lane.rou.xml").write_text(
        (load_scenario("4lane").path.parent / "4lane.rou.xml").read_text())
    with pytest.raises(ScenarioError, match="no choice of route") as err:
        load_scenario(path)
    assert err.value.line == text[: text.index("preferred_route")].count("\n") + 1


def test_population_route_beyond_the_split_is_refused(tmp_path):
    path = _scenario_file(tmp_path, '<agent preferred_route="ramp"/>',
                          population='route="approach mainline"')
    with pytest.raises(ScenarioError, match="must end with 'approach'"):
        load_scenario(path)


def test_twin_refuses_a_ramp_that_does_not_continue_its_lane(tmp_path):
    """A ramp shifted one lane width to the right of approach lane 0: SUMO drives it (its
    junction makes the jog), highway-env's straight lanes would not continue it."""
    for suffix in (".nod.xml", ".con.xml", ".netccfg"):
        (tmp_path / f"jog{suffix}").write_text((NETWORKS_DIR / f"exit{suffix}").read_text())
    (tmp_path / "jog.edg.xml").write_text((NETWORKS_DIR / "exit.edg.xml").read_text()
                                          .replace("1000.0,-12.0 2000.0,-12.0",
                                                   "1000.0,-16.0 2000.0,-16.0"))
    build_network(tmp_path / "jog.nod.xml", tmp_path / "jog.edg.xml", tmp_path / "jog.net.xml",
                  connections=tmp_path / "jog.con.xml", options=tmp_path / "jog.netccfg")
    path = _scenario_file(tmp_path, '<agent preferred_route="ramp"/>',
                          network='file="jog.net.xml"')
    scenario = load_scenario(path)
    sumo_grid.make_env(scenario, "sumo").close()
    with pytest.raises(ScenarioError, match="trunk lane 0 leading onto 'ramp' but not going "
                       "on in a straight line"):
        sumo_grid.make_env(scenario, "highway")


@pytest.mark.parametrize("sim", SIMULATORS)
def test_same_seed_same_routes_in_traffic(exit_scenario, sim):
    """Seeded: the same actions in the shipped traffic give the same lanes, routes and
    rewards twice over."""
    def run():
        env = sumo_grid.make_env(exit_scenario, sim, seed=5)
        rng = np.random.default_rng(0)
        try:
            env.reset(seed=5)
            out = []
            while env.agents:
                acts = {a: int(rng.integers(0, 3)) for a in env.agents}
                _, rewards, _, _, infos = env.step(acts)
                out.append(sorted((a, i["lane"], i["route"], rewards[a])
                                  for a, i in infos.items()))
            return out
        finally:
            env.close()

    first = run()
    assert first == run()
    assert any(route for step in first for _, _, route, _ in step)  # the split is reached
