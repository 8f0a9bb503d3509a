"""SUMO and its highway-env twin agree: spaces, observations, rewards, actions, lanes,
crashes, and a policy moves between them without an adapter.

Both simulators are real. Hand-placed situations use each env's simulator handle, which
is test-only by nature: ``env.sim.conn`` (libsumo) in SUMO and ``env.core.road`` in
highway-env. The road is empty (``density=0``, ``warmup=0``), agents are pinned to a lane
and a spawn position (``spawn_min == spawn_max``), and extra vehicles drive at constant
speed (SUMO: ``setSpeed``; highway-env: an IDM vehicle at its desired speed with nobody
ahead), so that nothing but the two simulators' bookkeeping can differ. After a placement
each simulator advances one substep (SUMO inserts a vehicle only on a step, where it
does not move) and the state is read again through the env's own ``_snapshot``.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import place
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.kinematics import Vehicle

import sumo_grid
from sumo_grid.envs import common
from sumo_grid.envs.common import Action
from sumo_grid.envs.sumo import AGENT_ROUTE, AGENT_TYPE
from sumo_grid.envs.twin_network import NODES

SIMULATORS = ("sumo", "highway")
TAU = 0.6
"""highway-env's speed controller time constant (ControlledVehicle.TAU_ACC)."""


def pinned(scenario, *lanes: int, x: float = 300.0):
    """``scenario`` with agents in ``lanes`` whose front bumpers start at ``x`` (m)."""
    s = place(scenario, *lanes)
    return dataclasses.replace(s, population=dataclasses.replace(
        s.population, spawn_min=x, spawn_max=x))


@pytest.fixture
def pair(scenario):
    """Factory: one env per simulator on the same pinned scenario, closed afterwards."""
    made = []

    def build(*lanes: int, x: float = 300.0, **overrides):
        sc = pinned(scenario, *lanes, x=x)
        overrides = {"density": 0, "warmup": 0, "duration": 20, **overrides}
        envs = {}
        for sim in SIMULATORS:
            if made and sim == "sumo":  # libsumo runs one simulation per process
                for old in made:
                    old.close()
            envs[sim] = sumo_grid.make_env(sc, sim, seed=0, **overrides)
            made.append(envs[sim])
        return envs

    yield build
    for env in made:
        env.close()


def add_vehicle(env, lane: int, ahead: float, speed: float) -> object:
    """A constant-speed vehicle whose centre is ``ahead`` m in front of agent_0's after the
    next substep, in scenario lane ``lane``; returns its simulator handle."""
    ego = env._states["agent_0"].ego
    dt = env.scenario.timing.step_length
    half = env.scenario.population.vtype.length / 2
    if env.simulator == "sumo":
        conn = env.sim.conn
        vid = f"placed{len(conn.vehicle.getIDList())}"
        # The agent moves one substep while SUMO inserts (and does not move) the new car.
        front = ego[0] + env._states["agent_0"].speed * dt + ahead + half
        conn.vehicle.add(vid, AGENT_ROUTE, typeID=AGENT_TYPE, depart="now",
                         departLane=str(lane), departPos=f"{front:.6f}",
                         departSpeed=f"{speed:.6f}")
        conn.vehicle.setSpeed(vid, speed)
        return vid
    road = env.core.road
    y = env.network.get_lane((*NODES, common.to_highway_lane(lane, env.scenario.lanes))).start[1]
    cls = IDMVehicle if speed > 0 else Vehicle  # an IDM car at 0 m/s would pull away
    # Both move during the substep, each at its own speed.
    x = ego[0] + ahead + (env._states["agent_0"].speed - speed) * dt
    vehicle = cls(road, [x, y], 0.0, speed)
    if isinstance(vehicle, IDMVehicle):
        vehicle.target_speed = speed
    vehicle.check_collisions = False  # background, as the twin builds it
    road.vehicles.append(vehicle)
    return vehicle


def settle(env) -> dict[str, np.ndarray]:
    """Advance one substep and return every live agent's observation of the new state."""
    dt = env.scenario.timing.step_length
    if env.simulator == "sumo":
        env.sim.conn.simulationStep(env.sim.conn.simulation.getTime() + dt)
    else:
        road = env.core.road
        road.act()
        road.step(dt)
        env._sweep(road)
    env._states.update(env._snapshot(env.agents))
    return {a: env._observe(a) for a in env.agents}


def compare(envs, obs) -> None:
    """Assert the two observation matrices of agent_0 agree."""
    np.testing.assert_allclose(obs["sumo"]["agent_0"], obs["highway"]["agent_0"], atol=1e-5)


def situation(pair, extra, step_reward: float, lane: int = 1, specific: float = 0.0):
    """Build both sims, place ``extra`` vehicles (lane, ahead, speed), compare."""
    envs = pair(lane, agents=1)
    obs = {}
    for sim, env in envs.items():
        env.reset(seed=0)
        for spec in extra:
            add_vehicle(env, *spec)
        obs[sim] = settle(env)
    # The reward of the next decision, everything at constant speed and in lane centres.
    infos = {sim: env.step({"agent_0": int(Action.IDLE)})[4]["agent_0"]
             for sim, env in envs.items()}
    assert common.components_of(infos["sumo"]) == common.components_of(infos["highway"])
    assert infos["sumo"]["general_reward"] == infos["highway"]["general_reward"]
    assert infos["sumo"]["specific_reward"] == infos["highway"]["specific_reward"]
    assert infos["sumo"]["general_reward"] == pytest.approx(step_reward, abs=1e-6)
    assert infos["sumo"]["specific_reward"] == pytest.approx(specific)
    after = {sim: env._observe("agent_0") for sim, env in envs.items()}
    return envs, obs, after


def test_spaces_agents_and_info_keys_are_the_same(pair):
    envs = pair(1, 2, 3)
    resets = {sim: env.reset(seed=0) for sim, env in envs.items()}
    sumo, hw = envs["sumo"], envs["highway"]
    assert sumo.possible_agents == hw.possible_agents
    for agent in sumo.possible_agents:
        assert sumo.observation_space(agent) == hw.observation_space(agent)
        assert sumo.action_space(agent) == hw.action_space(agent)
        assert resets["sumo"][1][agent].keys() == resets["highway"][1][agent].keys()
        for sim in SIMULATORS:
            assert resets[sim][0][agent] in sumo.observation_space(agent)


def test_ego_alone(pair):
    envs, obs, after = situation(pair, [], step_reward=0.5)
    compare(envs, obs)
    assert obs["highway"]["agent_0"][1:].sum() == 0  # nobody else
    compare(envs, {sim: {"agent_0": after[sim]} for sim in SIMULATORS})


def test_leader_30_m_ahead_in_the_same_lane(pair):
    # 25 m bumper gap at 25 m/s: a 1 s headway, 1/3 of 4lane's headway penalty of 3.
    envs, obs, after = situation(pair, [(1, 30.0, 25.0)], step_reward=0.5 - 3.0 / 3)
    compare(envs, obs)
    row = obs["highway"]["agent_0"][1]
    assert row[0] == 1 and row[1] == pytest.approx(30.0 / 200) and row[2] == 0
    compare(envs, {sim: {"agent_0": after[sim]} for sim in SIMULATORS})


def test_vehicle_in_the_left_lane(pair):
    envs, obs, _ = situation(pair, [(2, 10.0, 25.0)], step_reward=0.5)
    compare(envs, obs)
    row = obs["highway"]["agent_0"][1]
    # y points to the driver's right, so the left lane is 4 m at negative y (range +-16 m).
    assert row[1] == pytest.approx(10.0 / 200) and row[2] == pytest.approx(-4.0 / 16)


def test_preferred_lane_reward_agrees(pair):
    # agent_0 prefers lane 3: driving there adds the lane-preference component (1.0).
    envs, obs, _ = situation(pair, [], step_reward=0.5, lane=3, specific=1.0)
    compare(envs, obs)


def test_action_sequence_same_lanes_and_ladder_speeds(pair):
    """Lanes match exactly. Speeds: SUMO reaches a 5 m/s ladder step within one decision
    (accel = decel = 5 m/s^2); highway-env's speed controller closes the gap by a factor
    (1 - dt / tau) per substep, so k decisions after a step the difference is at most
    (5 + lag) (1 - 0.1 / 0.6)^(10 k): 0.81 m/s after one, 0.13 after two."""
    seq = [Action.LANE_LEFT, Action.IDLE, Action.FASTER, Action.IDLE, Action.IDLE,
           Action.LANE_LEFT, Action.LANE_LEFT, Action.LANE_RIGHT, Action.SLOWER, Action.IDLE,
           Action.SLOWER, Action.IDLE, Action.IDLE, Action.LANE_RIGHT, Action.LANE_RIGHT,
           Action.LANE_RIGHT, Action.FASTER, Action.IDLE]
    envs = pair(1, agents=1)
    for env in envs.values():
        env.reset(seed=0)
    ladder = common.SpeedLadder(envs["sumo"].scenario.target_speeds)
    dt, substeps = 0.1, 10
    since, gap, diff = 99, 0.0, 0.0
    lanes = []
    for action in seq:
        if action in (Action.FASTER, Action.SLOWER):
            # One ladder step plus whatever highway-env still lagged behind the last one.
            since, gap = 0, 5 + diff
        since += 1
        infos = {sim: env.step({"agent_0": int(action)})[4]["agent_0"]
                 for sim, env in envs.items()}
        lane_s, lane_h = infos["sumo"]["lane"], infos["highway"]["lane"]
        assert lane_s == lane_h
        lanes.append(lane_s)
        v_s, v_h = infos["sumo"]["speed"], infos["highway"]["speed"]
        assert ladder.index_of(v_s) == ladder.index_of(v_h)
        diff = abs(v_s - v_h)
        assert diff <= gap * (1 - dt / TAU) ** (substeps * since) + 1e-6
    assert lanes == [2, 2, 2, 2, 2, 3, 3, 2, 2, 2, 2, 2, 2, 1, 0, 0, 0, 0]
    assert ladder.index_of(infos["sumo"]["speed"]) == 1  # 25 -> 30 -> 25 -> 20 -> 25


@pytest.mark.parametrize("lane", range(4))
def test_lane_numbering(pair, lane):
    envs = pair(lane, agents=1)
    y = {}
    for sim, env in envs.items():
        _, infos = env.reset(seed=0)
        assert infos["agent_0"]["lane"] == lane
        obs, _, _, _, infos = env.step({"agent_0": int(Action.IDLE)})
        assert infos["agent_0"]["lane"] == lane
        y[sim] = obs["agent_0"][0, 2]
    # highway-env's y of lane k is (lanes - 1 - k) * width, normalised by +-16 m.
    assert y["sumo"] == pytest.approx(y["highway"]) == pytest.approx((3 - lane) * 4.0 / 16)


def test_crash_removes_both_vehicles_in_both(pair):
    envs = pair(1, 2, agents=2)
    crash_step, walls = {}, {}
    for sim, env in envs.items():
        env.reset(seed=0)
        walls[sim] = add_vehicle(env, 1, 100.0, 0.0)  # a standing car in agent_0's lane
        settle(env)
        for k in range(1, 8):
            _, rewards, terms, _, infos = env.step(dict.fromkeys(env.agents, 1))
            if terms.get("agent_0"):
                crash_step[sim] = k
                break
        assert infos["agent_0"]["crashed"] and rewards["agent_0"] == env.scenario.reward.collision
        assert env.agents == ["agent_1"]  # the other agent drives on
    assert walls["sumo"] not in envs["sumo"].sim.conn.vehicle.getIDList()
    assert walls["highway"] not in envs["highway"].core.road.vehicles
    assert crash_step["sumo"] == crash_step["highway"]


def test_leaving_the_road_truncates_in_both(pair):
    envs = pair(1, agents=1, x=2490.0)
    for env in envs.values():
        env.reset(seed=0)
        _, _, terms, truncs, infos = env.step({"agent_0": int(Action.IDLE)})
        assert truncs["agent_0"] and not terms["agent_0"] and infos["agent_0"]["left"]
        assert env.agents == []


class LinearPolicy:
    """A policy that knows only the spaces it was fitted on: a least-squares linear map
    from the flattened observation to one-hot actions."""

    def __init__(self, observation_space, action_space) -> None:
        self.observation_space, self.action_space = observation_space, action_space
        self.weights = np.zeros((int(np.prod(observation_space.shape)) + 1, action_space.n))

    def fit(self, observations: list[np.ndarray], actions: list[int]) -> LinearPolicy:
        x = np.array([np.append(o.ravel(), 1.0) for o in observations])
        y = np.eye(self.action_space.n)[actions]
        self.weights = np.linalg.lstsq(x, y, rcond=None)[0]
        return self

    def __call__(self, observation: np.ndarray) -> int:
        assert observation in self.observation_space
        return int(np.argmax(np.append(observation.ravel(), 1.0) @ self.weights))


def keep_lane_rule(obs: np.ndarray) -> int:
    """FASTER unless a car is close ahead in the ego's lane, then SLOWER."""
    ahead = [r for r in obs[1:] if r[0] and 0 < r[1] < 0.2 and abs(r[2]) < 0.1]
    return int(Action.SLOWER if ahead else Action.FASTER)


def test_policy_fitted_on_sumo_steps_highway_without_adapter(scenario):
    sumo_env = sumo_grid.make_env(scenario, "sumo", seed=0, duration=6, warmup=30)
    observations, actions = [], []
    try:
        obs, _ = sumo_env.reset(seed=0)
        while sumo_env.agents:
            act = {a: keep_lane_rule(obs[a]) for a in sumo_env.agents}
            observations += [obs[a] for a in sumo_env.agents]
            actions += list(act.values())
            obs, *_ = sumo_env.step(act)
        agent = sumo_env.possible_agents[0]
        policy = LinearPolicy(sumo_env.observation_space(agent),
                              sumo_env.action_space(agent)).fit(observations, actions)
    finally:
        sumo_env.close()
    hw = sumo_grid.make_env(scenario, "highway", seed=0, duration=6)
    obs, _ = hw.reset(seed=0)
    steps = 0
    while hw.agents:
        act = {a: policy(obs[a]) for a in hw.agents}
        assert all(hw.action_space(a).contains(v) for a, v in act.items())
        obs, *_ = hw.step(act)
        steps += 1
    assert steps > 0
    hw.close()


# --- the headway component: one function, both simulators ---------------------------------

def headway_by_hand(obs: np.ndarray, scenario) -> float:
    """``clip(1 - h / min_headway, 0, 1)`` from one Kinematics observation, written out:
    the columns are presence, x, y, vx, vy, normalised from [-200, 200] m (x), [-16, 16] m
    (y) and [-80, 80] m/s (vx); the leader is the nearest present row ahead within half a
    lane (2 m) of the ego's y."""
    ego_speed = max(obs[0, 3] * 80.0, 1.0)
    gaps = [row[1] * 200.0 - scenario.population.vtype.length for row in obs[1:]
            if row[0] > 0.5 and row[1] > 0 and abs(row[2] * 16.0) < 2.0]
    if not gaps:
        return 0.0
    h = max(min(gaps), 0.0) / ego_speed
    return min(max(1.0 - h / scenario.reward.min_headway, 0.0), 1.0)


def test_headway_reader_on_built_observations(scenario):
    observe = common.KinematicsObserver(scenario).observe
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
    h = common.HeadwayReader(scenario).headway_s(obs)
    np.testing.assert_allclose(h, [1.0, np.inf, 0.0], atol=1e-5)
    np.testing.assert_allclose(common.headway_component(h, 1.5), [1 / 3, 0.0, 1.0], atol=1e-5)
    assert [headway_by_hand(o, scenario) for o in obs] == pytest.approx([1 / 3, 0.0, 1.0],
                                                                        abs=1e-5)


def test_headway_component_up_to_a_crash_in_both(pair):
    """Driving at 25 m/s onto a standing car: the component grows from the returned
    observation as the gap closes, and the crash step pays only the collision."""
    envs = pair(1, 2, agents=2)
    paid = {}
    for sim, env in envs.items():
        sc = env.scenario
        assert sc.reward.headway < 0 and sc.reward.min_headway == 1.5  # 4lane's penalty
        env.reset(seed=0)
        add_vehicle(env, 1, 100.0, 0.0)
        settle(env)
        paid[sim] = []
        for _ in range(8):
            obs, rewards, terms, _, infos = env.step(dict.fromkeys(env.agents, 1))
            info = infos["agent_0"]
            comps = common.components_of(info)
            if terms.get("agent_0"):
                assert info["crashed"] and comps["headway"] == 0.0
                assert rewards["agent_0"] == sc.reward.collision
                break
            assert comps["headway"] == pytest.approx(headway_by_hand(obs["agent_0"], sc),
                                                     abs=1e-6)
            assert info["general_reward"] == pytest.approx(
                sc.reward.high_speed * comps["high_speed"] + sc.reward.headway * comps["headway"])
            paid[sim].append(comps["headway"])
        else:
            raise AssertionError(f"{sim}: agent_0 never reached the standing car")
        assert max(paid[sim]) > 0.3  # the approach was paid


@pytest.mark.parametrize("sim", SIMULATORS)
def test_headway_component_in_traffic_matches_the_observation(sim):
    env = sumo_grid.make_env("4lane", sim, seed=0, duration=15)
    try:
        env.reset(seed=0)
        seen = []
        while env.agents:
            obs, _, terms, _, infos = env.step(dict.fromkeys(env.agents, int(Action.FASTER)))
            for agent, info in infos.items():
                expected = 0.0 if terms[agent] else headway_by_hand(obs[agent], env.scenario)
                assert info["rc_headway"] == pytest.approx(expected, abs=1e-6)
                seen.append(expected)
        assert max(seen) > 0  # someone followed closely
    finally:
        env.close()
