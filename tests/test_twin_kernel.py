"""The twin's compiled substep (envs/twin_kernel.py through twin_traffic.CompiledTraffic)
against highway-env's own vehicles: one substep of IDM/MOBIL background and MDPVehicle agents
on random and constructed states, the fallback to upstream agents, determinism, and the
default. All real highway-env; the kernel is compiled (or loaded from numba's cache) on the
first test."""

from __future__ import annotations

import numpy as np
import pytest
from highway_env.road.road import Road
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.controller import ControlledVehicle, MDPVehicle
from traces import assert_same, random_trace

import sumo_grid
from sumo_grid.envs import twin_kernel
from sumo_grid.envs.twin_network import NODES, StraightRoadNetwork
from sumo_grid.envs.twin_road import TwinRoad
from sumo_grid.envs.twin_traffic import CompiledTraffic, kernel_params

DT = 1 / 15


def random_roads(lanes: int, n: int, seed: int, agents: int = 2, spread: float = 200.0):
    """``n`` IDM vehicles at random states on ``lanes`` straight lanes (off-centre, turning,
    half of them changing lane, timers due or not) and ``agents`` MDPVehicle agents: as
    upstream objects on upstream's ``Road``, and as a compiled traffic on a ``TwinRoad``
    holding copies of the agents. Returns (upstream road, its background, twin road)."""
    rng = np.random.default_rng(seed)
    net = StraightRoadNetwork(lanes, 4.0, 3000.0)
    up = Road(network=net, np_random=np.random.default_rng(0))
    traffic = CompiledTraffic(net.graph[NODES[0]][NODES[1]])
    twin = TwinRoad(net, np_random=np.random.default_rng(0), traffic=traffic)
    lane = rng.integers(0, lanes, n)
    traffic.add(lane, np.sort(rng.uniform(100, 100 + spread, n)), rng.uniform(0, 32, n),
                rng.choice([0.0, 15.0, 25.0, 30.0, 35.0], n))  # 35: above the limit
    traffic.y += rng.normal(0, 0.8, n)
    traffic.heading += rng.normal(0, 0.05, n)
    traffic.lane = traffic.closest_lane(traffic.x, traffic.y, traffic.heading)
    traffic.target_lane = np.where(rng.random(n) < 0.5, np.clip(
        traffic.lane + rng.choice([-1, 1], n), 0, lanes - 1), traffic.lane)
    traffic.timer = rng.uniform(0, 1.5, n)
    background = []
    for i in range(n):
        v = IDMVehicle(up, [traffic.x[i], traffic.y[i]], float(traffic.heading[i]),
                       float(traffic.speed[i]), target_speed=float(traffic.target_speed[i]),
                       target_lane_index=(*NODES, int(traffic.target_lane[i])),
                       timer=float(traffic.timer[i]))
        v.check_collisions = False  # as the twin's background
        background.append(v)
    for _ in range(agents):
        k = int(rng.integers(0, lanes))
        position = [100 + spread * rng.random(), k * 4.0 + rng.normal(0, 0.5)]
        target = (*NODES, int(np.clip(k + rng.integers(-1, 2), 0, lanes - 1)))
        heading, speed, target_speed = rng.normal(0, 0.05), rng.uniform(15, 30), 30.0
        for road in (up, twin):
            road.vehicles.append(MDPVehicle(road, list(position), heading, speed,
                                            target_lane_index=target,
                                            target_speed=target_speed))
    up.vehicles.extend(background)
    return up, background, twin


def upstream_substep(road: Road) -> None:
    """One upstream substep, as ``Road.act`` and ``Road.step`` run it."""
    road.act()
    road.step(DT)


def twin_substep(road: TwinRoad) -> None:
    road.act()
    road.step(DT)


@pytest.mark.parametrize("lanes", [2, 4, 5])
def test_substep_matches_upstream_on_random_situations(lanes):
    """One substep from random states: every background vehicle's target lane (MOBIL and
    the abort) exactly as upstream's, and position, heading, speed, timer and the agents'
    state to float rounding (the kernel's sin/arctan/arcsin are the C library's)."""
    changes = 0
    for seed in range(8):
        up, background, twin = random_roads(lanes, 40, seed)
        before = twin.traffic.target_lane.copy()
        upstream_substep(up)
        twin_substep(twin)
        t = twin.traffic
        assert t.target_lane.tolist() == [v.target_lane_index[2] for v in background]
        changes += int((t.target_lane != before).sum())
        want = np.array([(*v.position, v.heading, v.speed, v.timer) for v in background])
        got = np.stack([t.x, t.y, t.heading, t.speed, t.timer], axis=1)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
        assert t.lane.tolist() == [v.lane_index[2] for v in background]
        for a, b in zip(up.vehicles[:2], twin.vehicles, strict=True):
            np.testing.assert_allclose([*b.position, b.heading, b.speed],
                                       [*a.position, a.heading, a.speed], rtol=0, atol=1e-9)
            assert b.lane_index == a.lane_index and b.lane is a.lane
            assert b.action.keys() == a.action.keys()
            np.testing.assert_allclose(list(b.action.values()), list(a.action.values()),
                                       rtol=0, atol=1e-9)
    assert changes > 0  # MOBIL and the abort were exercised


def test_trajectories_stay_with_upstream_over_seconds():
    """Sixty substeps (four decisions' worth) from the same random states: the compiled
    background stays within a millimetre of upstream's."""
    up, background, twin = random_roads(4, 30, seed=11)
    for _ in range(60):
        upstream_substep(up)
        twin_substep(twin)
    t = twin.traffic
    want = np.array([(*v.position, v.speed) for v in background])
    np.testing.assert_allclose(np.stack([t.x, t.y, t.speed], axis=1), want, atol=1e-3)


def test_abort_sees_the_targets_set_earlier_in_the_substep():
    """A car that decides (MOBIL) to move into lane 1 makes a later car, changing into lane
    1 from the other side close behind it, abort in the same substep, as upstream."""
    net = StraightRoadNetwork(3, 4.0, 3000.0)
    rows = [(0, 500.0, 25.0, 30.0, 0, 1.5), (2, 490.0, 25.0, 25.0, 1, 0.3),
            (0, 530.0, 10.0, 10.0, 0, 0.3)]  # (lane, s, speed, target speed, target, timer)
    up = Road(network=net, np_random=np.random.default_rng(0))
    traffic = CompiledTraffic(net.graph[NODES[0]][NODES[1]])
    for lane, s, speed, target, target_lane, timer in rows:
        up.vehicles.append(IDMVehicle(up, [s, lane * 4.0], 0.0, speed, target_speed=target,
                                      target_lane_index=(*NODES, target_lane), timer=timer))
        traffic.add([lane], [s], [speed], [target])
    traffic.target_lane[:] = [r[4] for r in rows]
    traffic.timer[:] = [r[5] for r in rows]
    for v in up.vehicles:
        v.act()
    road = Road(network=net, np_random=np.random.default_rng(0))
    assert traffic.act(road) is False  # an empty road: no agents to move
    traffic.step(DT)
    assert traffic.target_lane.tolist() == [v.target_lane_index[2] for v in up.vehicles]
    assert traffic.target_lane.tolist() == [1, 2, 0]


def test_an_upstream_vehicle_on_the_road_moves_itself():
    """With anything but plain MDPVehicle agents on the road the kernel moves only the
    background, and the road's vehicles act and step upstream's way."""
    *_, twin = random_roads(3, 10, seed=3, agents=1)
    other = IDMVehicle(twin, [90.0, 4.0], 0.0, 20.0)
    twin.vehicles.append(other)
    assert twin.traffic.act(twin) is False  # it leaves the road's vehicles alone
    twin.act()
    x0 = float(other.position[0])
    agent_x = float(twin.vehicles[0].position[0])
    twin.step(DT)
    assert float(other.position[0]) > x0 and float(twin.vehicles[0].position[0]) > agent_x


def test_step_before_act_is_refused():
    net = StraightRoadNetwork(2, 4.0, 1000.0)
    traffic = CompiledTraffic(net.graph[NODES[0]][NODES[1]])
    traffic.add([0], [100.0], [20.0], [20.0])
    with pytest.raises(RuntimeError, match="before act"):
        traffic.step(DT)


def test_parameters_are_upstreams():
    p = dict(zip(twin_kernel.PARAMS, kernel_params(), strict=True))
    assert p["TIME_WANTED"] == IDMVehicle.TIME_WANTED
    assert p["LANE_CHANGE_DELAY"] == IDMVehicle.LANE_CHANGE_DELAY
    assert p["KP_A"] == ControlledVehicle.KP_A
    assert p["MAX_STEERING_ANGLE"] == ControlledVehicle.MAX_STEERING_ANGLE


def test_compiled_is_the_default_and_deterministic(scenario):
    env = sumo_grid.make_env(scenario, "highway", seed=0, duration=10)
    twin = sumo_grid.make_env(scenario, "highway", seed=0, duration=10)
    try:
        assert env.traffic == "compiled"
        assert isinstance(env.core.road.traffic, CompiledTraffic)
        first = random_trace(env, seed=4, steps=10)
        assert_same(first, random_trace(env, seed=4, steps=10))
        assert_same(first, random_trace(twin, seed=4, steps=10))
        with pytest.raises(AssertionError):
            assert_same(first, random_trace(env, seed=5, steps=10))
    finally:
        env.close()
        twin.close()
