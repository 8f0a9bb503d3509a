"""The driving environment over highway-env: the parity twin of ``sumo.py``.

highway-env's ``highway-v0`` in multi-agent mode (``controlled_vehicles`` = the scenario's
agents, ``MDPVehicle`` with the scenario's target-speed ladder) on a straight road built from
the scenario: its lanes, lane width and length, 30 m/s speed limit. We drive the simulation
ourselves (``road.act(); road.step(dt)`` per substep) instead of calling highway-env's
``step``, so the observation, reward, termination and info of every agent come from
``base``/``common`` as in SUMO, never from highway-env's first-vehicle bookkeeping
(upstream issues #597, #273).

What matches SUMO, on purpose:
- Vehicles start by the shared rule, ``placement`` (same generator draws): the background
  laid out along the road at t = 0 at its desired speeds, then each agent in a free gap
  of its lane(s) in [spawn_min, spawn_max] (``spacing + length`` clear) at
  ``initial_speed``.
- A crash removes every vehicle involved (the agent and what it hit) from the road, like
  SUMO's ``--collision.action remove``; highway-env would leave them standing as obstacles.
- Collisions are checked only where a controlled vehicle is involved (upstream's own
  ``check_collisions`` flag), since SUMO's background traffic does not crash either.
- A vehicle whose front passes the end of the scenario's route leaves (SUMO's arrival).
- The reward lane is the target lane (upstream's reward uses it too; SUMO changes lane
  instantly, so in both it is the lane being driven to).

A network with a choice of route (``networks/exit``: a trunk whose lanes go on in a
straight line onto a mainline and a ramp) becomes ``SplitRoadNetwork``, SUMO's lanes as
straight lanes in the common frame, the way exit-v0 builds its road from edges ("0", "1")
and ("1", ...). At the trunk's end upstream's ``next_lane`` takes the branch lane that
continues the vehicle's target lane, which is where SUMO's lane connections lead: the
lane held at the split decides the route in both, and the branch is the target lane's
edge (``AgentState.route``). What cannot be matched is refused by ``check_representable``
with the feature named (a ramp that bends or jogs, branches of different lengths, more
than one split).

A network on which an on-ramp's lane ends (``networks/merge``: ``Network.lane_end``)
becomes ``ChainRoadNetwork``, SUMO's edges as a chain of straight highway-env edges, the
ramp beside the approach an edge of its own (the barrier), the way merge-v0 builds its
ramp. An agent whose target lane is the ending lane when its front reaches the lane's end
crashes (``_sweep``; SUMO's env applies the same rule), and the background on the ramp
merges by MOBIL towards a planned lane, braking for a non-colliding obstacle at the end
(merge-v0's); ``docs/notes/merge.md``.

What differs, and is expected: highway-env has no inflow, so its background (``traffic.
vehicles`` IDM/MOBIL vehicles, the same layout SUMO places at t = 0) is placed once per
reset and thins behind the agents; SUMO's flows keep feeding the start of the road.
Agents follow highway-env's speed controller (first order, tau 0.6 s, no acceleration cap)
rather than SUMO's accel/decel-limited ``setSpeed``.

The road is ``twin_network``'s (the scenario's network as highway-env lanes, and what
cannot be represented refused) and ``twin_road.TwinRoad``'s (upstream's dynamics with
shortcuts that change none of them: collision checks only for agents, a neighbour
search by bisection, a closed-form closest-lane lookup on parallel straight lanes;
``tests/test_highway.py`` checks bit-identical trajectories against upstream's ``Road``).

The background's model, ``traffic=`` (an environment option: ``make_env(..., traffic=)``,
``HighwayEnv(..., traffic=)``, or ``EnvSpec.overrides``; not a scenario setting, since it
changes how the twin computes, not what it simulates):

- ``"auto"`` (default): compiled on one straight road, upstream on any other network
  (``exit``, ``merge``), whose edges neither batch drives.
- ``"compiled"``: ``twin_traffic.CompiledTraffic``, highway-env's IDM/MOBIL/steering/
  bicycle model as one compiled loop per substep (``twin_kernel``, numba) over all
  background vehicles, held in ``core.road.traffic`` (``core.road.vehicles`` then holds the
  agents only). The same loop moves the agents (upstream ``MDPVehicle`` objects, whose
  state it reads and writes back every substep) when the road holds nothing else; the
  background follows them and judges lane changes around them, they observe it, and
  agent-background collisions go through upstream's ``handle_collisions``.
- ``"batched"``: ``twin_traffic.BatchedTraffic``, the same background model in numpy
  array operations; the agents act and step upstream's way. Kept as the compiled loop's
  reference: it repeats upstream bit for bit over the seeds measured.
- ``"upstream"``: highway-env's own ``IDMVehicle`` objects in ``core.road.vehicles``.

Compiled is the default because it is several times faster per decision than batched,
which is about 7x faster than upstream (``benchmarks/twin_traffic.py``,
``docs/results/twin_traffic.md``), and gives the same traffic: the same placement at
reset, and traffic statistics within stated tolerances of upstream's
(``docs/results/twin_traffic_equivalence.md``; the tests hold IDM, MOBIL, the neighbour
search and one substep of both batches against upstream's code). Its transcendental
functions are the C library's, not numpy's, so its trajectories leave upstream's in the
last bits and, through MOBIL's thresholds, in time; batched's do not. Upstream stays
selectable as the reference, for roads the batches do not take (anything but parallel
straight lanes along +x), and for tests that put upstream vehicles on the road.
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from highway_env.envs.highway_env import HighwayEnv as UpstreamHighwayEnv
from highway_env.road.road import LaneIndex, RoadNetwork
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.controller import MDPVehicle
from highway_env.vehicle.kinematics import Vehicle
from highway_env.vehicle.objects import Obstacle

from sumo_grid.envs import common, placement
from sumo_grid.envs.base import AgentState, Command, DrivingEnv
from sumo_grid.envs.twin_network import (
    NODES,
    ChainRoadNetwork,
    SplitRoadNetwork,
    StraightRoadNetwork,
    check_representable,
    route_length,
)
from sumo_grid.envs.twin_road import TwinRoad
from sumo_grid.envs.twin_traffic import BatchedTraffic, CompiledTraffic
from sumo_grid.scenario.lane_changes import profile as lane_change_profile
from sumo_grid.scenario.model import Scenario

TRAFFIC_MODELS = ("auto", "compiled", "batched", "upstream")
"""How the background moves: ``twin_traffic.CompiledTraffic`` (one compiled loop),
``twin_traffic.BatchedTraffic`` (numpy), highway-env's own ``IDMVehicle`` objects, or
``auto`` (the default): compiled on one straight road, upstream on any other network
(the batches drive one edge of parallel straight lanes only)."""


class _Core(UpstreamHighwayEnv):
    """highway-v0 whose road and vehicles the twin builds from the scenario."""

    def __init__(self, twin: HighwayEnv, config: dict, render_mode: str | None) -> None:
        self.twin = twin
        super().__init__(config=config, render_mode=render_mode)

    def _create_road(self) -> None:
        lanes = self.twin.network.graph[NODES[0]][NODES[1]]
        traffic = {"compiled": CompiledTraffic, "batched": BatchedTraffic}.get(
            self.twin.traffic)
        gain = lane_change_profile(self.twin.scenario.traffic.lane_changes).mobil_min_gain
        traffic = traffic(lanes, gain) if traffic is not None else None
        self.road = TwinRoad(self.twin.network, np_random=self.np_random,
                             record_history=self.config["show_trajectories"], traffic=traffic)
        self.twin._lane_end_obstacle(self.road)

    def _create_vehicles(self) -> None:
        self.controlled_vehicles = self.twin._populate(self.road)

    def _info(self, obs: Any, action: Any = None) -> dict:
        return {}  # highway-env's first-vehicle info is never used (and needs a vehicle)


# --- the environment ---------------------------------------------------------------------

class HighwayEnv(DrivingEnv):
    """PettingZoo ParallelEnv over highway-env; see the module docstring for the model.

    ``core`` is the upstream ``highway_env`` environment (``core.road.vehicles`` holds the
    agents and, with ``traffic="upstream"``, the background; the batched background is
    ``core.road.traffic``); tests place vehicles through it the way SUMO tests use
    ``sim.conn``. ``traffic`` picks the background's model (module docstring).
    """

    metadata: ClassVar[dict[str, Any]] = {
        "name": "sumo_grid_highway_v0", "render_modes": ["rgb_array", "human"],
        "render_fps": 1}
    simulator = "highway"
    check_scenario = staticmethod(check_representable)

    def __init__(self, scenario: Scenario, seed: int | None = None,
                 render_mode: str | None = None, traffic: str = "auto") -> None:
        if traffic not in TRAFFIC_MODELS:
            raise ValueError(f"traffic={traffic!r}; use one of {TRAFFIC_MODELS} (the "
                             "background's IDM/MOBIL compiled or batched in numpy, "
                             "highway-env's own IDMVehicle objects, or auto: compiled unless "
                             "the road splits)")
        check_representable(scenario)
        if traffic == "auto":
            traffic = "compiled" if scenario.network.straight else "upstream"
        elif traffic in ("compiled", "batched") and not scenario.network.straight:
            net = scenario.network
            has = (f"splits at {net.split.trunk!r}" if net.split is not None
                   else f"has {'; '.join(net.features)}")
            raise ValueError(f"traffic={traffic!r} drives parallel straight lanes only, and "
                             f"{net.net_file.name} {has}; use traffic='upstream' or 'auto'")
        self.traffic = traffic
        super().__init__(scenario, seed, render_mode)
        timing = scenario.timing
        self.length = route_length(scenario)
        # Room for the fastest vehicle to drive a whole episode past the route's end, so
        # no lane ends under anyone; vehicles beyond the route end are removed anyway.
        road_length = self.length + scenario.population.vtype.max_speed * timing.duration + 100
        net = scenario.network
        self._chain = net.lane_end is not None
        if self._chain:
            self.network: RoadNetwork = ChainRoadNetwork(net, scenario.population.route,
                                                         road_length - self.length)
            keys = {}
        elif net.split is None:
            self.network = StraightRoadNetwork(scenario.lanes, net.lane_width, road_length)
            keys = {scenario.population.route[0]: NODES}
        else:
            self.network = SplitRoadNetwork(net, road_length - self.length)
            keys = self.network.keys
        # SUMO edge <-> highway-env edge, and the scenario lanes of each edge.
        self._keys = keys
        self._edges = {key: edge for edge, key in keys.items()}
        self._ranges = {key: net.scenario_lanes(e) if net.split else (0, scenario.lanes)
                        for e, key in keys.items()}
        if self._chain:
            self._edges = {key: edge for (edge, _), key in self.network.keys.items()}
            self._ranges = dict(self.network.ranges)
        self._branches = set(net.split.branches) if net.split else set()
        self._dt = timing.step_length
        self._vehicles: dict[str, MDPVehicle] = {}
        self._gone: dict[str, str] = {}
        self._building = True
        # Frames come from the renderer both simulators share (DrivingEnv.render), never
        # from highway-env's viewer.
        self.core = _Core(self, self._config(), None)
        self._building = False

    def _key(self, edge: str, lane: int) -> tuple[str, str]:
        """highway-env edge of scenario lane ``lane`` of SUMO edge ``edge``."""
        if self._chain:
            offset = self.scenario.network.lane_offset.get(edge, 0)
            return self.network.keys[(edge, lane - offset)]
        return self._keys[edge]

    def _edge_at(self, front: float, route: tuple[str, ...]) -> str:
        """The SUMO edge of ``route`` that a front ``front`` m along it is on (SUMO's rule:
        the next edge once the front has passed an edge's end)."""
        lengths = self.scenario.network.edge_lengths
        for edge in route[:-1]:
            if front <= lengths[edge]:
                return edge
            front -= lengths[edge]
        return route[-1]

    def _lane_index(self, edge: tuple[str, str], lane: int) -> LaneIndex:
        """highway-env index of scenario lane ``lane`` on highway-env edge ``edge``."""
        return (*edge, self._ranges[edge][1] - 1 - lane)

    def _scenario_lane(self, index: LaneIndex) -> int:
        """Scenario lane (0 = rightmost of the trunk) of a highway-env lane index."""
        return self._ranges[index[:2]][1] - 1 - int(index[2])

    def _config(self) -> dict[str, Any]:
        s = self.scenario
        obs, rew = s.observation, s.reward
        ranges = s.feature_ranges()
        kinematics = {
            "type": "Kinematics", "vehicles_count": obs.vehicles,
            "features": list(obs.features), "see_behind": obs.see_behind,
            "normalize": obs.normalize, "clip": obs.clip, "absolute": False,
            "features_range": {k: list(v) for k, v in ranges.items()},
        }
        return {
            "lanes_count": s.lanes,
            "vehicles_count": s.traffic.vehicles,
            "controlled_vehicles": len(self.possible_agents),
            "duration": s.timing.duration,
            "simulation_frequency": round(1.0 / s.timing.step_length),
            "policy_frequency": 1.0 / s.timing.decision_period,
            "action": {"type": "MultiAgentAction", "action_config": {
                "type": "DiscreteMetaAction", "target_speeds": list(s.target_speeds)}},
            # Only used by highway-env's own reset and its renderer; ours come from common.
            "observation": {"type": "MultiAgentObservation", "observation_config": kinematics},
            "collision_reward": rew.collision, "high_speed_reward": rew.high_speed,
            "right_lane_reward": 0.0, "reward_speed_range": [rew.speed_min, rew.speed_max],
            "normalize_reward": rew.normalize,
            "offscreen_rendering": True,
        }

    # --- episode start -----------------------------------------------------------------

    def _start_episode(self, seed: int | None) -> None:
        core = self.core
        # ``traffic_rng`` lays out the background, ``np_random`` draws the agents' spots:
        # the very draws SumoEnv makes for the same seed (``placement``).
        gym.Env.reset(core, seed=seed)  # seeds highway-env's own generator (unused by us)
        core.time = core.steps = 0
        core.done = False
        core._reset()
        if core.viewer is not None:
            core.viewer.observer_vehicle = None

    def _populate(self, road: TwinRoad) -> list[MDPVehicle]:
        """Lay out the background, warm it up, then place the agents; return their vehicles."""
        self._gone = {}
        self._vehicles = {}
        if self._building:  # highway-env's constructor resets once; the real one follows
            return []
        lanes = self.scenario.lanes
        layout = placement.background_layout(self.scenario, self.traffic_rng)
        if road.traffic is not None:
            road.traffic.clear()
            road.traffic.add(
                np.array([common.to_highway_lane(p.lane, lanes) for p in layout], dtype=int),
                np.array([p.front - Vehicle.LENGTH / 2 for p in layout]),
                np.array([p.speed for p in layout]), np.array([p.speed for p in layout]))
        else:
            road.vehicles.extend(self._background_vehicle(road, p) for p in layout)
        warmup = round(self.scenario.timing.warmup / self._dt)
        for _ in range(warmup):
            road.act()
            road.step(self._dt)
            self._sweep(road)
        taken: dict[int, list] = {k: [] for k in range(lanes)}
        for v in road.vehicles:
            taken[self._scenario_lane(v.lane_index)].append(
                (float(v.position[0]) + v.LENGTH / 2, id(v)))
        if road.traffic is not None:
            t = road.traffic
            for k, front, vid in zip(t.lane.tolist(), (t.x + Vehicle.LENGTH / 2).tolist(),
                                     t.ids.tolist(), strict=True):
                taken[common.from_highway_lane(k, lanes)].append((front, vid))
        spots, cleared = placement.place_agents(self.scenario, self.np_random, taken)
        if cleared:
            gone = set(cleared)
            road.vehicles[:] = [v for v in road.vehicles if id(v) not in gone]
            if road.traffic is not None:
                road.traffic.remove(gone)
        vt = self.scenario.population.vtype
        pop = self.scenario.population
        agents = []
        for agent in self.possible_agents:
            lane, front = spots[agent]
            index = self._lane_index(self._key(pop.route[0], lane), lane)
            position = self.network.get_lane(index).position(front - vt.length / 2, 0)
            vehicle = MDPVehicle(road, position, heading=0.0, speed=pop.initial_speed,
                                 target_lane_index=index, target_speed=pop.initial_speed,
                                 target_speeds=np.array(self.scenario.target_speeds))
            self._shape(vehicle)
            self._vehicles[agent] = vehicle
            agents.append(vehicle)
        # Agents first, as highway-env orders its controlled vehicles.
        road.vehicles[:0] = agents
        return agents

    def _lane_end_obstacle(self, road: TwinRoad) -> None:
        """Where lanes end (merge-v0's obstacle), a standing object just past the end of
        each, which the background's IDM brakes for and MOBIL will not change in front
        of; it takes part in no collision (an agent's crash there is ``_sweep``'s rule,
        the same as SUMO's), and the lanes are ``forbidden``: no background changes into
        them (SUMO's drivers bound for the mainline do not either)."""
        end = self.scenario.network.lane_end
        if end is None:
            return
        for lane in end.lanes:
            stretch = self.network.get_lane(self._lane_index(self._key(end.edge, lane), lane))
            stretch.forbidden = True
            obstacle = Obstacle(road, stretch.position(stretch.length + Vehicle.LENGTH / 2, 0))
            obstacle.collidable = False
            road.objects.append(obstacle)

    def _shape(self, vehicle: MDPVehicle) -> None:
        vt = self.scenario.population.vtype
        if (vt.length, vt.width, vt.max_speed) != (Vehicle.LENGTH, Vehicle.WIDTH,
                                                   Vehicle.MAX_SPEED):
            vehicle.LENGTH, vehicle.WIDTH, vehicle.MAX_SPEED = vt.length, vt.width, vt.max_speed
            vehicle.diagonal = float(np.hypot(vt.length, vt.width))

    def _background_vehicle(self, road: TwinRoad, p: placement.Placed) -> IDMVehicle:
        """An IDM/MOBIL vehicle at a laid-out spot, driving at its desired speed."""
        route = self.scenario.traffic.route
        key = self._key(self._edge_at(p.front, route), p.lane)
        lane = self.network.get_lane(self._lane_index(key, p.lane))
        vehicle = IDMVehicle(road, lane.position(p.front - Vehicle.LENGTH / 2
                                                 - float(lane.start[0]), 0),
                             heading=0.0, speed=p.speed, target_speed=p.speed)
        vehicle.check_collisions = False  # SUMO's background does not crash either
        gain = lane_change_profile(self.scenario.traffic.lane_changes).mobil_min_gain
        if gain != vehicle.LANE_CHANGE_MIN_ACC_GAIN:
            vehicle.LANE_CHANGE_MIN_ACC_GAIN = gain  # upstream's mobil reads it from self
        end = self.scenario.network.lane_end
        if end is not None and p.lane in end.lanes:
            # Bound for the lane beside the end: MOBIL's lane changes for a planned lane
            # (upstream's route), as SUMO's strategic changes leave the ending lane.
            into = max(end.lanes) + 1
            target = self._lane_index(self._key(end.edge, into), into)
            vehicle.route = ([(*key, None)] if key != target[:2] else []) + [target]
        return vehicle

    # --- one decision ------------------------------------------------------------------

    def _apply_commands(self, commands: dict[str, Command]) -> None:
        for agent, cmd in commands.items():
            vehicle = self._vehicles[agent]
            if cmd.lane_changed:
                # On the edge it drives: before the split, the new lane's branch is the one
                # upstream's next_lane takes at the trunk's end (SplitRoadNetwork).
                vehicle.target_lane_index = self._lane_index(
                    self._on_edge(vehicle, cmd.lane if self._chain else None), cmd.lane)
            if cmd.speed_changed:
                vehicle.speed_index = self._target_index[agent]
                vehicle.target_speed = cmd.speed

    def _on_edge(self, vehicle: MDPVehicle, lane: int | None = None) -> tuple[str, str]:
        """The highway-env edge ``vehicle`` is on by SUMO's rule: the trunk until its front
        passes the split, then the branch its target lane leads onto. (Upstream's
        ``follow_road`` switches the target lane when the centre is 2.5 m before a lane's
        end, at the next ``act``: one decision late for a vehicle that got there in the
        last substep, and not at the front for a vehicle of another length.)"""
        key = vehicle.target_lane_index[:2]
        if self._chain:
            front = float(vehicle.position[0]) + vehicle.LENGTH / 2
            edge = self._edge_at(front, self.scenario.population.route)
            lane = self._scenario_lane(vehicle.target_lane_index) if lane is None else lane
            offset = self.scenario.network.lane_offset.get(edge, 0)
            return self.network.keys.get((edge, lane - offset), key)
        if not self._branches:
            return key
        split = self.scenario.network.split
        passed = float(vehicle.position[0]) + vehicle.LENGTH / 2 >= split.x
        if passed == (key != NODES):
            return key
        if not passed:
            return NODES
        return self._keys[split.branch_of(self._scenario_lane(vehicle.target_lane_index))]

    def _simulate(self) -> None:
        road = self.core.road
        for _ in range(self.scenario.timing.substeps):
            road.act()
            road.step(self._dt)
            self._sweep(road)
            self.core.steps += 1
        self.core.time += self.scenario.timing.decision_period

    def _sweep(self, road: TwinRoad) -> None:
        """Remove crashed vehicles (both sides of a crash, as SUMO) and arrived ones."""
        end = self.length
        if road.traffic is not None:
            road.traffic.sweep(end)
        lane_end = self.scenario.network.lane_end
        if lane_end is not None:  # into the end of its lane: a crash, as in SUMO
            for agent, v in self._vehicles.items():
                if (agent not in self._gone and not v.crashed
                        and float(v.position[0]) + v.LENGTH / 2 >= lane_end.x
                        and self._scenario_lane(v.target_lane_index) in lane_end.lanes
                        and self._edges[v.target_lane_index[:2]] == lane_end.edge):
                    v.crashed = True
        if not any(v.crashed or v.position[0] + v.LENGTH / 2 >= end for v in road.vehicles):
            return
        keep = []
        for v in road.vehicles:
            if v.crashed or v.position[0] + v.LENGTH / 2 >= end:
                continue
            keep.append(v)
        road.vehicles[:] = keep
        for agent, vehicle in self._vehicles.items():
            if agent not in self._gone and vehicle not in keep:
                self._gone[agent] = "crashed" if vehicle.crashed else "left"
        alive = [v for a, v in self._vehicles.items() if a not in self._gone]
        if alive:  # highway-env's renderer follows controlled_vehicles[0]
            self.core.controlled_vehicles = alive

    def _snapshot(self, agents: list[str]) -> dict[str, AgentState]:
        road = self.core.road
        vehicles = road.vehicles
        rows = np.array([(*v.position, v.speed, v.heading) for v in vehicles]).reshape(-1, 4)
        x, y, speed, heading = rows.T
        kin = np.stack([x, y, speed * np.cos(heading), speed * np.sin(heading)], axis=1)
        if road.traffic is not None:  # the road's vehicles first, then the batched ones
            kin = np.concatenate([kin, road.traffic.kinematics()])
        index = {id(v): i for i, v in enumerate(vehicles)}
        states: dict[str, AgentState] = {}
        for agent in agents:
            vehicle = self._vehicles[agent]
            if agent in self._gone:
                prev = self._states.get(agent)
                states[agent] = AgentState(self._gone[agent],
                                           lane=prev.lane if prev else -1,
                                           route=prev.route if prev else "")
                continue
            i = index[id(vehicle)]
            lane = self._scenario_lane(vehicle.target_lane_index)
            edge = self._on_edge(vehicle)
            if not self._chain and edge != NODES and vehicle.target_lane_index[:2] == NODES:
                # Past the split: onto the branch now, as upstream's next act would.
                vehicle.target_lane_index = self._lane_index(edge, lane)
            states[agent] = AgentState(
                "alive", ego=kin[i].copy(), others=np.delete(kin, i, axis=0),
                lane=lane,
                speed=float(vehicle.speed),
                forward_speed=float(vehicle.speed * np.cos(vehicle.heading)),
                # The branch once the front has passed the split, as in SUMO.
                route=self._edges[edge] if self._edges[edge] in self._branches else "",
                lane_range=(self.scenario.network.lane_range(self._edges[edge], lane)
                            if self._branches or self._chain else None),
            )
        return states

    def background_lanes(self) -> dict[str, int]:
        """The lane (scenario numbering) of every vehicle that is not an agent, by object
        id for upstream vehicles and by batch id (``BatchedTraffic.ids``) for batched ones,
        as text like SUMO's ids (``SumoEnv.background_lanes``'s twin)."""
        agents = {id(v) for v in self._vehicles.values()}
        lanes = self.scenario.lanes
        out = {str(id(v)): self._scenario_lane(v.lane_index)
               for v in self.core.road.vehicles if id(v) not in agents}
        traffic = self.core.road.traffic
        if traffic is not None:  # batched vehicles by their ids
            out.update(zip(map(str, traffic.ids.tolist()),
                           common.from_highway_lane(traffic.lane, lanes).tolist(), strict=True))
        return out

    def background(self) -> np.ndarray:
        """(n, 3) rows of (lane, front position, speed) of every vehicle that is not an
        agent: the traffic as it is now (``SumoEnv.background``'s twin)."""
        agents = {id(v) for v in self._vehicles.values()}
        rows = [(self._scenario_lane(v.lane_index),
                 float(v.position[0]) + v.LENGTH / 2, float(v.speed))
                for v in self.core.road.vehicles if id(v) not in agents]
        out = np.array(rows, dtype=float).reshape(-1, 3)
        traffic = self.core.road.traffic
        if traffic is not None:
            lane = common.from_highway_lane(traffic.lane, self.scenario.lanes).astype(float)
            out = np.concatenate([out, np.stack(
                [lane, traffic.x + Vehicle.LENGTH / 2, traffic.speed], axis=1)])
        return out

    # --- shutdown ------------------------------------------------------------------------

    def _shutdown(self) -> None:
        self.core.close()


__all__ = ["TRAFFIC_MODELS", "HighwayEnv"]
