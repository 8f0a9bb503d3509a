"""The twin's batched background (envs/twin_traffic.py) against highway-env's own vehicles
(the compiled one: test_twin_kernel.py):
IDM and MOBIL decision for decision on constructed states, trajectories, statistics,
determinism, collisions with agents, and the option that selects it. All real highway-env."""

from __future__ import annotations

import numpy as np
import pytest
from highway_env.road.road import Road
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.controller import MDPVehicle
from traces import assert_same, random_trace

import sumo_grid
from sumo_grid.analysis import twin_traffic as study
from sumo_grid.envs.twin_network import NODES, StraightRoadNetwork
from sumo_grid.envs.twin_traffic import BatchedTraffic, Scene


def scene_pair(lanes: int, n: int, seed: int, spread: float = 150.0):
    """``n`` IDM vehicles at random states on ``lanes`` straight lanes (some off-centre and
    turning, as during a lane change) and one agent: as upstream objects on upstream's
    ``Road``, and as a batched traffic on a second road holding only the agent. Returns
    (upstream road, its background vehicles, batched traffic, scene)."""
    rng = np.random.default_rng(seed)
    net = StraightRoadNetwork(lanes, 4.0, 3000.0)
    up = Road(network=net, np_random=np.random.default_rng(0))
    ours = Road(network=net, np_random=np.random.default_rng(0))
    traffic = BatchedTraffic(net.graph[NODES[0]][NODES[1]])
    lane = rng.integers(0, lanes, n)
    s = np.sort(rng.uniform(100, 100 + spread, n))
    speed = rng.uniform(0, 32, n)
    target = rng.choice([0.0, 15.0, 25.0, 30.0, 35.0], n)  # 35: above the speed limit
    traffic.add(lane, s, speed, target)
    # Off-centre and turning vehicles, half of them changing lane towards a neighbour.
    traffic.y += rng.normal(0, 0.8, n)
    traffic.heading += rng.normal(0, 0.05, n)
    traffic.lane = traffic.closest_lane(traffic.x, traffic.y, traffic.heading)
    change = rng.random(n) < 0.5
    traffic.target_lane = np.where(change, np.clip(traffic.lane + rng.choice([-1, 1], n), 0,
                                                   lanes - 1), traffic.lane)
    background = []
    for i in range(n):
        v = IDMVehicle(up, [traffic.x[i], traffic.y[i]], float(traffic.heading[i]),
                       float(traffic.speed[i]), target_speed=float(traffic.target_speed[i]))
        v.target_lane_index = (*NODES, int(traffic.target_lane[i]))
        v.timer = float(traffic.timer[i])
        background.append(v)
        assert v.lane_index[2] == traffic.lane[i]
    k = int(rng.integers(0, lanes))
    position = [100 + spread * rng.random(), k * 4.0]
    for road in (up, ours):
        agent = MDPVehicle(road, list(position), 0.0, 27.0, target_lane_index=(*NODES, k),
                           target_speed=30.0)
        road.vehicles.append(agent)
    up.vehicles.extend(background)
    return up, background, traffic, Scene(traffic, ours)


def test_idm_acceleration_matches_upstream():
    """IDMVehicle.acceleration for every (follower, leader) pair, agents included."""
    checked = 0
    for seed in range(5):
        up, background, _traffic, scene = scene_pair(4, 12, seed)
        agent = up.vehicles[0]
        objects = [*background, agent]  # scene rows: background, then road.vehicles
        n = len(objects)
        ego, front = np.divmod(np.arange(n * n), n)
        got = scene.idm(ego, front)
        for e, f, value in zip(ego, front, got, strict=True):
            if e == f:
                continue
            want = background[0].acceleration(objects[e], objects[f])
            assert value == pytest.approx(want, rel=1e-12, abs=1e-12)
            checked += 1
        free = scene.idm(np.arange(n), np.full(n, -1))  # no leader
        for e in range(n):
            assert free[e] == pytest.approx(background[0].acceleration(objects[e], None),
                                            rel=1e-12, abs=1e-12)
        assert scene.idm(np.array([-1]), np.array([0]))[0] == 0.0  # no follower: 0
    assert checked > 500


def test_neighbours_match_upstream_road():
    for seed in range(5):
        up, background, _traffic, scene = scene_pair(3, 15, seed, spread=80.0)
        objects = [*background, up.vehicles[0]]
        for lane in range(3):
            who = np.arange(len(background))
            front, rear = scene.neighbours(who, np.full(who.size, lane))
            for i, v in enumerate(background):
                want = up.neighbour_vehicles(v, (*NODES, lane))
                got = tuple(objects[j] if j >= 0 else None for j in (front[i], rear[i]))
                assert got == want


@pytest.mark.parametrize("lanes", [2, 3, 5])
def test_mobil_matches_upstream_on_random_situations(lanes):
    """IDMVehicle.mobil for each vehicle and each side lane, on crowded random scenes."""
    outcomes = []
    for seed in range(8):
        _up, background, traffic, scene = scene_pair(lanes, 14, seed, spread=120.0)
        who = np.arange(len(background))
        own_front, own_rear = scene.neighbours(who, traffic.lane)
        for side in (-1, 1):
            cand = traffic.lane + side
            ok = (cand >= 0) & (cand < lanes)
            w, c = who[ok], cand[ok]
            new_front, new_rear = scene.neighbours(w, c)
            got = scene.mobil(w, new_front, new_rear, own_front[w], own_rear[w])
            for i, lane, decision in zip(w, c, got, strict=True):
                want = background[i].mobil((*NODES, int(lane)))
                assert bool(decision) == bool(want), (seed, i, lane)
                outcomes.append(bool(want))
    assert any(outcomes) and not all(outcomes)  # both decisions were exercised


def test_mobil_constructed_situations():
    """Hand-built: a slow leader and a free lane beside (go); the same with a fast car
    close behind in that lane (unsafe braking imposed: stay); no gain (stay)."""
    net = StraightRoadNetwork(2, 4.0, 3000.0)
    lanes = net.graph[NODES[0]][NODES[1]]

    def decide(rows):
        traffic = BatchedTraffic(lanes)
        up = Road(network=net, np_random=np.random.default_rng(0))
        for lane, s, speed, target in rows:
            traffic.add([lane], [s], [speed], [target])
            up.vehicles.append(IDMVehicle(up, [s, lane * 4.0], 0.0, speed, target_speed=target))
        scene = Scene(traffic, Road(network=net, np_random=np.random.default_rng(0)))
        who = np.array([0])
        f, r = scene.neighbours(who, traffic.lane[who])
        nf, nr = scene.neighbours(who, np.array([1]))
        got = bool(scene.mobil(who, nf, nr, f, r)[0])
        assert got == bool(up.vehicles[0].mobil((*NODES, 1)))
        return got

    assert decide([(0, 500, 25, 30), (0, 530, 10, 10)])  # stuck behind a slow car: go
    assert not decide([(0, 500, 25, 30), (0, 530, 10, 10), (1, 492, 30, 30)])  # unsafe
    assert not decide([(0, 500, 25, 30), (0, 900, 30, 30)])  # free road ahead: no gain


def test_trajectories_follow_upstream(scenario):
    """The same seed in both models: background and observations agree, decision by
    decision, over the first decisions (random actions, so agents change lanes too)."""
    for seed in (0, 3):
        traces = [random_trace(sumo_grid.make_env(scenario, "highway", seed=0, traffic=t),
                               seed=seed, steps=4) for t in ("upstream", "batched")]
        for a, b in zip(*traces, strict=True):
            for agent in a[0]:
                np.testing.assert_allclose(a[0][agent], b[0][agent], atol=1e-7)


def test_background_state_follows_upstream(scenario):
    envs = {t: sumo_grid.make_env(scenario, "highway", seed=0, traffic=t)
            for t in ("upstream", "batched")}
    rows = {}
    for t, env in envs.items():
        env.reset(seed=2)
        for _ in range(5):
            env.step(dict.fromkeys(env.agents, 3))  # FASTER, into the traffic
        bg = env.background()
        rows[t] = bg[np.lexsort((bg[:, 1], bg[:, 0]))]
        env.close()
    assert rows["upstream"].shape == rows["batched"].shape
    np.testing.assert_allclose(rows["upstream"], rows["batched"], atol=1e-6)


def test_statistically_equivalent_small():
    """The study of sumo_grid/analysis/twin_traffic.py at a small size: every statistic within its
    stated tolerance, under IDLE and random actions."""
    result = study.study("4lane", range(2), duration=12)
    assert study.compare(result) == []
    assert result["random"]["batched"]["changes"] > 0  # lane changes happened
    # The comparison can fail: a batched run of other statistics is caught.
    broken = {p: dict(result[p]) for p in study.POLICIES}
    broken["idle"]["batched"] = dict(broken["idle"]["batched"],
                                     mean_speed=1.1 * result["idle"]["upstream"]["mean_speed"])
    assert study.compare(broken)


def test_same_seed_same_trajectories(scenario):
    env = sumo_grid.make_env(scenario, "highway", seed=0, duration=10)
    twin = sumo_grid.make_env(scenario, "highway", seed=0, duration=10)
    assert env.core.road.traffic is not None  # a batch (compiled) is the default
    first = random_trace(env, seed=4, steps=10)
    assert_same(first, random_trace(env, seed=4, steps=10))
    assert_same(first, random_trace(twin, seed=4, steps=10))
    with pytest.raises(AssertionError):
        assert_same(first, random_trace(env, seed=5, steps=10))


@pytest.mark.parametrize(("traffic", "atol"), [("batched", 0.0), ("compiled", 1e-6)])
def test_placement_at_reset_is_the_upstream_models(scenario, traffic, atol):
    """Reset lays out and warms up the same traffic as upstream's vehicles: bit for bit in
    the numpy batch, to float rounding in the compiled kernel (C library trigonometry)."""
    rows = {}
    for t in ("upstream", traffic):
        env = sumo_grid.make_env(scenario, "highway", seed=0, traffic=t)
        obs, _ = env.reset(seed=6)
        bg = env.background()
        rows[t] = (bg[np.lexsort((bg[:, 1], bg[:, 0]))], obs)
        env.close()
    np.testing.assert_allclose(rows[traffic][0], rows["upstream"][0], rtol=0, atol=atol)
    for agent, o in rows["upstream"][1].items():
        np.testing.assert_allclose(rows[traffic][1][agent], o, rtol=0, atol=atol)


def test_agent_crashes_into_batched_background(scenario):
    """An agent driving into a slow batched car (numpy or compiled) crashes at the same
    decision as into an upstream IDM car; both vehicles leave the road."""
    crash = {}
    for t in ("upstream", "batched", "compiled"):
        env = sumo_grid.make_env(scenario, "highway", seed=0, density=0, traffic=t)
        env.reset(seed=0)
        ego = env._vehicles["agent_0"]
        ego.target_speed = 30.0
        x, y = float(ego.position[0]) + 40.0, float(ego.position[1])
        road = env.core.road
        if t != "upstream":
            lane = road.network.get_closest_lane_index(np.array([x, y]), 0.0)[2]
            (vid,) = road.traffic.add([lane], [x], [2.0], [2.0])
        else:
            car = IDMVehicle(road, [x, y], 0.0, 2.0, target_speed=2.0)
            car.check_collisions = False
            road.vehicles.append(car)
            vid = id(car)
        assert str(vid) in env.background_lanes()  # the registry types lane maps by name
        for k in range(1, 8):
            _, _, terms, _, infos = env.step(dict.fromkeys(env.agents, 1))
            if terms.get("agent_0"):
                crash[t] = k
                break
        assert infos["agent_0"]["crashed"]
        assert vid not in env.background_lanes()
        env.close()
    assert crash["upstream"] == crash["batched"] == crash["compiled"]


def test_option_is_checked(scenario):
    with pytest.raises(ValueError, match="traffic='fast'"):
        sumo_grid.make_env(scenario, "highway", traffic="fast")
    with pytest.raises(TypeError, match="simulator='highway' only"):
        sumo_grid.make_env(scenario, "sumo", traffic="batched")
    env = sumo_grid.make_env(scenario, "highway", traffic="upstream")
    assert env.core.road.traffic is None


def test_auto_is_compiled_on_a_straight_road_and_upstream_where_the_road_splits(scenario):
    straight = sumo_grid.make_env(scenario, "highway")
    split = sumo_grid.make_env("exit", "highway")
    try:
        assert straight.traffic == "compiled" and straight.core.road.traffic is not None
        assert split.traffic == "upstream" and split.core.road.traffic is None
    finally:
        straight.close()
        split.close()
    for model in ("compiled", "batched"):
        with pytest.raises(ValueError, match="splits at 'approach'"):
            sumo_grid.make_env("exit", "highway", traffic=model)


def test_refuses_lanes_it_cannot_batch():
    from highway_env.road.lane import StraightLane

    with pytest.raises(ValueError, match="traffic='upstream'"):
        BatchedTraffic([StraightLane([0, 0], [100, 10])])


def test_abort_sees_the_targets_set_earlier_in_the_substep():
    """Upstream acts vehicle after vehicle: a car that decides (MOBIL) to move into lane 1
    makes a later car, changing into lane 1 from the other side close behind it, abort
    its change in the same substep. The batch gives the same targets."""
    net = StraightRoadNetwork(3, 4.0, 3000.0)
    rows = [  # (lane, s, speed, target speed, target lane, timer)
        (0, 500.0, 25.0, 30.0, 0, 1.5),  # stuck behind the slow car: MOBIL says go to 1
        (2, 490.0, 25.0, 25.0, 1, 0.3),  # changing from 2 into 1, 10 m behind the first
        (0, 530.0, 10.0, 10.0, 0, 0.3),  # the slow car
    ]
    up = Road(network=net, np_random=np.random.default_rng(0))
    traffic = BatchedTraffic(net.graph[NODES[0]][NODES[1]])
    for lane, s, speed, target, target_lane, timer in rows:
        v = IDMVehicle(up, [s, lane * 4.0], 0.0, speed, target_speed=target,
                       target_lane_index=(*NODES, target_lane), timer=timer)
        up.vehicles.append(v)
        traffic.add([lane], [s], [speed], [target])
    traffic.target_lane[:] = [r[4] for r in rows]
    traffic.timer[:] = [r[5] for r in rows]
    for v in up.vehicles:
        v.act()
    traffic.act(Road(network=net, np_random=np.random.default_rng(0)))
    got = traffic.target_lane.tolist()
    assert got == [v.target_lane_index[2] for v in up.vehicles]
    assert got == [1, 2, 0]  # the first goes, the second aborts
