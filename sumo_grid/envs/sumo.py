"""The driving environment over Eclipse SUMO.

Controlled vehicles drive with SUMO's safety switched off so that unsafe manoeuvres really
collide: speed mode 6 (physical acceleration limits only, no safe-speed check) with
``setSpeed``, and lane-change mode 0 (no own lane changes; ``changeLane`` ignores everyone).
SUMO detects the contact (``--collision.mingap-factor 0``) and removes the vehicles
involved (``--collision.action remove``); highway-env's twin removes them too, so a crash
means the same in both. Background vehicles keep SUMO's normal models.

A seeded reset reloads SUMO with the seed, lays the background out along the road at t = 0
(``placement.background_layout``: the twin's layout, each car at its own desired speed),
simulates ``timing.warmup`` seconds (0 in the shipped scenarios) and inserts the agents
into gaps of that traffic (``placement.place_agents``); the route file's flows keep
feeding the start of the road. An unseeded reset puts the agents into the traffic as it
is. Neither ever retries: SUMO takes every placed vehicle at its spot (the loader refuses
what it would not take: spacing below the background's minGap, agents wider than a lane).

Per decision the environment makes one ``simulationStep`` call (all substeps inside SUMO),
one command per agent whose target changed, and reads state through subscriptions: the
simulation's colliding/arrived lists (which accumulate over the multi-step call) and, per
agent, one context subscription of everything within perception, the agent included. (One
edge-wide context subscription shared by all agents was tried: SUMO's geometric search for
it costs more per step than three agents' contexts save in reads, see the benchmark notes.)
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from sumo_grid.envs import placement
from sumo_grid.envs.base import AgentState, Command, DrivingEnv
from sumo_grid.envs.sumo_connection import Simulator, constants
from sumo_grid.scenario.lane_changes import profile
from sumo_grid.scenario.model import DENSITY_MIN_GAP, Scenario

AGENT_TYPE = "sumo_grid_agent"
AGENT_ROUTE = "sumo_grid_agents"
BACKGROUND_ROUTE = "sumo_grid_background"
BACKGROUND_PREFIX = "sumo_grid_init."
SPEED_MODE_UNSAFE = 0b00110  # regard max accel/decel only: no safe-speed check
LANE_CHANGE_MODE_UNSAFE = 0  # no autonomous changes; TraCI changes ignore other drivers


MOBIL_LIKE = 'lcCooperative="0" lcSpeedGain="0.1" lcKeepRight="0.25"'
"""LC2013 settings with which the background changes lanes as often, and to each side, as
highway-v0's MOBIL drivers (measured in scenarios/4lane.rou.xml's comment)."""


def density_routes(scenario: Scenario) -> str:
    """A SUMO route file with one Poisson flow per lane for a ``density`` traffic spec.

    Flow per lane = density x mean speed; desired speeds span [speed_min, speed_max]. The
    vehicle type copies highway-env's IDMVehicle parameters and drives ``MOBIL_LIKE``
    lane changes. Density 0 is an empty road.
    """
    tr = scenario.traffic
    if not tr.density:
        return "<routes/>\n"
    lanes = scenario.network.route_lanes(tr.route)
    mean = 0.5 * (tr.speed_min + tr.speed_max)
    per_hour = tr.density * mean * 3.6
    limit = min(scenario.network.edge_speeds[e] for e in tr.route)
    lo, hi = tr.speed_min / limit, tr.speed_max / limit
    flows = "\n".join(
        f'  <flow id="bg{k}" route="bg" type="background" begin="0" end="1e9" '
        f'period="exp({per_hour / 3600:.6f})" departLane="{k}" departSpeed="max" '
        f'departPos="base"/>' for k in range(lanes))
    return (
        "<routes>\n"
        f'  <vType id="background" carFollowModel="IDM" accel="3.0" decel="5.0" '
        f'emergencyDecel="9.0" tau="1.5" minGap="{DENSITY_MIN_GAP}" delta="4" length="5.0" '
        'width="2.0" '
        f'sigma="0" speedFactor="normc({(lo + hi) / 2:.4f},{(hi - lo) / 4:.4f},{lo:.4f},'
        f'{hi:.4f})" {MOBIL_LIKE}/>\n'
        f'  <route id="bg" edges="{" ".join(tr.route)}"/>\n{flows}\n</routes>\n')


def with_lane_changes(routes: Path, lc2013: dict[str, str], out: Path) -> Path:
    """A copy of route file ``routes`` at ``out`` whose every vehicle type carries the
    LC2013 attributes ``lc2013`` (a lane-change profile's, ``scenario.lane_changes``)."""
    from sumo_grid.scenario.safe_xml import parse_xml  # the one safe XML reader

    tree = parse_xml(routes, None, "route file")
    for vtype in tree.getroot().iter("vType"):
        for key, value in lc2013.items():
            vtype.set(key, value)
    tree.write(str(out), xml_declaration=True, encoding="UTF-8")
    return out


class SumoEnv(DrivingEnv):
    """PettingZoo ParallelEnv over SUMO; see the module docstring for the control model.

    ``render_mode`` draws with the renderer both simulators share (``"human"``: in a pygame
    window, headless on SDL's dummy driver); ``gui=True`` runs sumo-gui instead of SUMO
    (TraCI, needs a display), which draws every step itself.
    """

    metadata: ClassVar[dict[str, Any]] = {
        "name": "sumo_grid_sumo_v0", "render_modes": ["human", "rgb_array"], "render_fps": 1}
    simulator = "sumo"

    def __init__(self, scenario: Scenario, seed: int | None = None,
                 render_mode: str | None = None, backend: str = "auto",
                 gui: bool = False) -> None:
        super().__init__(scenario, seed, render_mode)
        if gui and sys.platform.startswith("linux") and not (
                os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            # sumo-gui would exit at once and TraCI would keep retrying to connect.
            raise RuntimeError(
                "gui=True opens sumo-gui, which needs a display, and neither DISPLAY nor "
                "WAYLAND_DISPLAY is set. Fix: run in a desktop session or under xvfb-run, "
                "or use render_mode='human' (the shared renderer's window, headless too)")
        self.sim = Simulator(backend, gui=gui)
        self._tmp = tempfile.TemporaryDirectory(prefix="sumo_grid_")
        routes = scenario.traffic.routes_file
        if routes is None:
            routes = Path(self._tmp.name) / "density.rou.xml"
            routes.write_text(density_routes(scenario))
        lc2013 = profile(scenario.traffic.lane_changes).lc2013
        if lc2013:
            routes = with_lane_changes(routes, lc2013, Path(self._tmp.name) / "lc.rou.xml")
        self._base_args = [
            "-n", str(scenario.network.net_file), "-r", str(routes),
            "--step-length", repr(scenario.timing.step_length),
            "--collision.action", "remove", "--collision.mingap-factor", "0",
            "--time-to-teleport", "-1", "--no-step-log", "true", "--no-warnings", "true",
            "--duration-log.disable", "true", "--xml-validation", "never",
            # Every vehicle the env places goes in at its spot and speed (the placement
            # rule keeps the spots clear): no refusal for a tight follower, and no waiting
            # behind background that is queued at the start of the same edge.
            "--insertion-checks", "collision", "--eager-insert", "true",
            # One substep of reaction: SUMO's default already; stated so it never drifts.
            "--default.action-step-length", repr(scenario.timing.step_length),
        ]
        tc = constants()
        self._tc = tc
        self._vars = [tc.VAR_POSITION, tc.VAR_SPEED, tc.VAR_ANGLE, tc.VAR_LANE_INDEX,
                          tc.VAR_LENGTH, tc.VAR_ROAD_ID]
        self._sim_vars = [tc.VAR_COLLIDING_VEHICLES_IDS, tc.VAR_ARRIVED_VEHICLES_IDS]
        self._vid: dict[str, str] = {}
        self._episode = 0
        self._time = 0.0
        self._period = scenario.timing.decision_period
        self._left_y = scenario.network.left_lane_y
        net = scenario.network
        self._split = net.split
        self._offset = net.lane_offset
        self._internal = net.internal
        # Lanes an agent may change to (AgentState.lane_range): the edge's, up to its
        # barriers; None on one straight road, where every lane is open.
        self._ranged = not net.straight
        self._lane_end = net.lane_end
        self._edge: dict[str, str] = {}  # the edge each agent was on at the last decision
        self._branch: dict[str, str] = {}  # the branch each agent's route now ends with

    # --- episode start -----------------------------------------------------------------

    def _start_episode(self, seed: int | None) -> None:
        conn = self.sim.conn
        timing = self.scenario.timing
        if seed is not None or not self.sim.running:
            self.sim.start(self.sumo_args(seed if seed is not None else 0))
            conn = self.sim.conn
            self._setup_types(conn)
            conn.simulation.subscribe(self._sim_vars)
            layout = placement.background_layout(self.scenario, self.traffic_rng)
            if timing.warmup > 0:
                self._add_background(conn, layout, skip=set())
                conn.simulationStep(timing.warmup)
                taken = self._occupancy(conn)
            else:  # the agents go in with the layout, as in the twin: no step in between
                taken = self._layout_occupancy(layout)
        else:
            layout = None
            known = set(conn.vehicle.getIDList())
            for vid in self._vid.values():
                if vid in known:
                    self._release(conn, vid)
            taken = self._occupancy(conn)
        self._episode += 1
        spots, cleared = placement.place_agents(self.scenario, self.np_random, taken)
        beside: list[str] = []
        if layout is not None and timing.warmup <= 0:
            self._add_background(conn, layout, skip=set(cleared))
        else:
            for vid in cleared:
                conn.vehicle.remove(vid)
            beside = self._beside(taken, spots, set(cleared))
        self._place_agents(conn, spots, beside)
        self._time = conn.simulation.getTime()

    def _release(self, conn, vid: str) -> None:
        # A subscription of a removed vehicle would make the next step fail.
        conn.vehicle.unsubscribeContext(vid, self._tc.CMD_GET_VEHICLE_VARIABLE,
                                        self.scenario.observation.perception)
        conn.vehicle.remove(vid)

    def _setup_types(self, conn) -> None:
        vt = self.scenario.population.vtype
        conn.vehicletype.copy("DEFAULT_VEHTYPE", AGENT_TYPE)
        conn.vehicletype.setLength(AGENT_TYPE, vt.length)
        conn.vehicletype.setWidth(AGENT_TYPE, vt.width)
        conn.vehicletype.setAccel(AGENT_TYPE, vt.accel)
        conn.vehicletype.setDecel(AGENT_TYPE, vt.decel)
        conn.vehicletype.setEmergencyDecel(AGENT_TYPE, max(9.0, vt.decel))
        conn.vehicletype.setMaxSpeed(AGENT_TYPE, vt.max_speed)
        conn.vehicletype.setSpeedFactor(AGENT_TYPE, 1.0)
        conn.vehicletype.setSpeedDeviation(AGENT_TYPE, 0.0)
        conn.vehicletype.setMinGap(AGENT_TYPE, 0.0)
        conn.vehicletype.setColor(AGENT_TYPE, (255, 60, 60, 255))
        conn.route.add(AGENT_ROUTE, list(self.scenario.population.route))
        route = self.scenario.traffic.route
        for k in range(len(route)):  # the placed background starts on any edge of its route
            conn.route.add(f"{BACKGROUND_ROUTE}{k}", list(route[k:]))
            for branch in self._split.branches if self._split else ():
                conn.route.add(f"{BACKGROUND_ROUTE}{k}.{branch}",
                               [*route[k:], *self._split.path(branch)])

    def _route_by_lane(self, route: tuple[str, ...], lane: int) -> list[str]:
        """``route`` continued onto the branch that ``lane`` leads to at the split: our
        vehicles take the route of their lane, never the other way round."""
        return ([*route, *self._split.path(self._split.branch_of(lane))] if self._split
                else list(route))

    def _where(self, front: float) -> tuple[int, str, float]:
        """(edge index, edge, position) of ``front`` m along the traffic route."""
        net, route = self.scenario.network, self.scenario.traffic.route
        for k, edge in enumerate(route):
            length = net.edge_lengths[edge]
            if front <= length or k == len(route) - 1:
                return k, edge, min(front, length)
            front -= length
        raise AssertionError("unreachable")

    def _layout_occupancy(self, layout: list[placement.Placed]) -> dict[int, list]:
        """``taken`` of the layout: front positions on the population's first edge."""
        first = self.scenario.population.route[0]
        taken: dict[int, list] = {k: [] for k in range(self.scenario.lanes)}
        for i, p in enumerate(layout):
            _, edge, pos = self._where(p.front)
            if edge == first:
                taken.setdefault(p.lane, []).append((pos, i))
        return taken

    def _add_background(self, conn, layout: list[placement.Placed], skip: set) -> None:
        """Insert the layout at its spots, each at its own desired speed (SUMO draws no
        speed factor for these: the twin's generator chose it)."""
        vtype = self.scenario.traffic.vtype
        speeds = self.scenario.network.edge_speeds
        for i, p in enumerate(layout):
            if i in skip:
                continue
            k, edge, pos = self._where(p.front)
            vid = f"{BACKGROUND_PREFIX}{i}"
            # The laid-out background goes on by the lane it starts in (SUMO's lane-change
            # model then keeps it on a lane of its route); the twin's does the same.
            branch = f".{self._split.branch_of(p.lane)}" if self._split else ""
            lane = p.lane - self._offset.get(edge, 0)  # scenario lane -> the edge's SUMO lane
            conn.vehicle.add(vid, f"{BACKGROUND_ROUTE}{k}{branch}", typeID=vtype, depart="now",
                             departLane=str(lane), departPos=f"{pos:.3f}",
                             departSpeed=f"{p.speed:.3f}")
            conn.vehicle.setSpeedFactor(vid, p.speed / speeds[edge])

    def _occupancy(self, conn) -> dict[int, list]:
        """(front position, id) per lane of every vehicle on the first route edge."""
        first = self.scenario.population.route[0]
        lanes: dict[int, list] = {k: [] for k in range(self.scenario.lanes)}
        for vid in conn.edge.getLastStepVehicleIDs(first):
            lanes.setdefault(conn.vehicle.getLaneIndex(vid), []).append(
                (conn.vehicle.getLanePosition(vid), vid))
        return lanes

    def _beside(self, taken: dict[int, list], spots: dict[str, tuple[int, float]],
                cleared: set) -> list[str]:
        """Vehicles in a lane next to a spot and within ``spacing + length`` of it."""
        pop = self.scenario.population
        clearance = pop.spacing + pop.vtype.length
        out = []
        for lane, x in spots.values():
            for side in (lane - 1, lane + 1):
                out += [vid for front, vid in taken.get(side, [])
                        if abs(front - x) < clearance and vid not in cleared]
        return sorted(set(out))

    def _place_agents(self, conn, spots: dict[str, tuple[int, float]],
                      beside: list[str]) -> None:
        """Insert the agents at their spots; one substep puts them (and a t = 0 layout) on
        the road. With ``--insertion-checks collision`` and ``--eager-insert`` SUMO takes
        every vehicle at its spot and speed unless it overlaps another (the spots keep
        ``spacing`` clear). SUMO moves and changes lanes BEFORE it inserts, within the same
        step, so the vehicles ``beside`` a spot keep their lane for that one substep: one
        of them changing into the spot would make SUMO refuse the agent."""
        modes = {vid: conn.vehicle.getLaneChangeMode(vid) for vid in beside}
        for vid in beside:
            conn.vehicle.setLaneChangeMode(vid, 0)
        pop = self.scenario.population
        vids = {}
        for agent, (lane, x) in spots.items():
            vid = f"{agent}.{self._episode}"
            conn.vehicle.add(vid, AGENT_ROUTE, typeID=AGENT_TYPE, depart="now",
                             departLane=str(lane), departPos=f"{x:.3f}",
                             departSpeed=f"{pop.initial_speed:.3f}")
            conn.vehicle.setSpeedMode(vid, SPEED_MODE_UNSAFE)
            conn.vehicle.setLaneChangeMode(vid, LANE_CHANGE_MODE_UNSAFE)
            conn.vehicle.setSpeed(vid, pop.initial_speed)
            if self._split:
                conn.vehicle.setRoute(vid, self._route_by_lane(pop.route, lane))
                self._branch[agent] = self._split.branch_of(lane)
                self._edge[agent] = pop.route[0]
            vids[agent] = vid
        conn.simulationStep(conn.simulation.getTime() + self.scenario.timing.step_length)
        inserted = set(conn.vehicle.getIDList())
        for vid, mode in modes.items():
            if vid in inserted:
                conn.vehicle.setLaneChangeMode(vid, mode)
        missing = [f"{a} at lane {spots[a][0]}, {spots[a][1]:.1f} m" for a, v in vids.items()
                   if v not in inserted]
        if missing:  # never retried: a refusal here is a bug in the placement rule
            raise RuntimeError(f"SUMO refused to insert {'; '.join(missing)} although the "
                               "spot keeps the scenario's spacing clear")
        for agent, vid in vids.items():
            self._vid[agent] = vid
            conn.vehicle.subscribeContext(vid, self._tc.CMD_GET_VEHICLE_VARIABLE,
                                          self.scenario.observation.perception, self._vars)

    # --- one decision ------------------------------------------------------------------

    def _apply_commands(self, commands: dict[str, Command]) -> None:
        vehicle = self.sim.conn.vehicle
        for agent, cmd in commands.items():
            vid = self._vid[agent]
            if cmd.lane_changed:
                edge = self._edge.get(agent, "")
                if self._split and edge in self.scenario.population.route:
                    self._follow_lane(agent, vid, edge, cmd.lane)
                elif self._lane_end is not None and edge == self._lane_end.edge:
                    self._change_before_end(agent, vid, edge, cmd.lane)
                vehicle.changeLane(vid, cmd.lane - self._offset.get(edge, 0), self._period)
            if cmd.speed_changed:
                vehicle.setSpeed(vid, cmd.speed)

    def _follow_lane(self, agent: str, vid: str, edge: str, lane: int) -> None:
        """Before the split, end the agent's route with the branch its new lane leads to."""
        branch = self._split.branch_of(lane)
        if branch == self._branch.get(agent):
            return
        conn = self.sim.conn
        route = self.scenario.population.route
        if edge == self._split.trunk:
            # SUMO changes lanes after it moves: a vehicle that crosses the split in the
            # first substep would do so in its old lane, which does not lead onto its new
            # route. Within reach of the split the change is made now (_change_before_end).
            self._change_before_end(agent, vid, edge, lane)
        conn.vehicle.setRoute(vid, self._route_by_lane(route[route.index(edge):], lane))
        self._branch[agent] = branch

    def _change_before_end(self, agent: str, vid: str, edge: str, lane: int) -> None:
        """Make a lane change at once when the front is within two substeps of the end of
        ``edge`` (at the same spot and speed: SUMO's changes are instantaneous anyway), as
        the twin steers onto the new lane at once. SUMO changes lanes after it moves, so
        otherwise the vehicle would reach the end in its old lane: past a split on the
        old lane's branch, at a lane end into the lane's end."""
        conn = self.sim.conn
        pos = conn.vehicle.getLanePosition(vid)
        state = self._states[agent]
        step = self.scenario.timing.step_length
        reach = 2 * (state.speed + self.scenario.population.vtype.accel * step) * step
        if self.scenario.network.edge_lengths[edge] - pos <= reach:
            conn.vehicle.moveTo(vid, f"{edge}_{lane - self._offset.get(edge, 0)}", pos)

    def _simulate(self) -> None:
        self._time = round(self._time + self._period, 6)
        self.sim.conn.simulationStep(self._time)

    def _kinematics(self, values: list[dict]) -> np.ndarray:
        """Rows of (x, y, vx, vy, speed) in the common frame from SUMO subscription values."""
        tc = self._tc
        raw = np.array([(*v[tc.VAR_POSITION], v[tc.VAR_SPEED], v[tc.VAR_ANGLE], v[tc.VAR_LENGTH])
                        for v in values]).reshape(-1, 5)
        fx, fy, speed, angle, length = raw.T
        rad = np.deg2rad(angle)  # SUMO: degrees clockwise from north, position = front bumper
        sx, cy = np.sin(rad), np.cos(rad)
        half = 0.5 * length
        return np.stack([fx - half * sx, self._left_y - (fy - half * cy), speed * sx,
                         -speed * cy, speed], axis=1)

    def _snapshot(self, agents: list[str]) -> dict[str, AgentState]:
        conn, tc = self.sim.conn, self._tc
        sim = conn.simulation.getSubscriptionResults()
        colliding = set(sim.get(tc.VAR_COLLIDING_VEHICLES_IDS, ()))
        arrived = set(sim.get(tc.VAR_ARRIVED_VEHICLES_IDS, ()))
        states: dict[str, AgentState] = {}
        alive, values, spans = [], [], []
        for agent in agents:
            vid = self._vid[agent]
            if vid in colliding or vid in arrived:
                status = "crashed" if vid in colliding else "left"
                prev = self._states[agent]
                states[agent] = AgentState(status, lane=prev.lane, route=prev.route)
                continue
            # A vehicle's context includes the vehicle itself: one read gives both.
            around = conn.vehicle.getContextSubscriptionResults(vid)
            own = around.pop(vid)
            alive.append((agent, own))
            values.append(own)
            values.extend(around.values())
            spans.append(len(around))
        # One conversion for every vehicle that any agent sees.
        rows = self._kinematics(values)
        start = 0
        for (agent, own), n in zip(alive, spans, strict=True):
            ego, others = rows[start], rows[start + 1 : start + 1 + n, :4]
            start += 1 + n
            road = own[tc.VAR_ROAD_ID]
            # On a junction's internal lane: numbered as, and counted on, the lane ahead.
            edge = self._internal.get(road, road)
            self._edge[agent] = edge
            lane = int(own[tc.VAR_LANE_INDEX]) + self._offset.get(road, 0)
            end = self._lane_end
            if (end is not None and edge == end.edge and lane in end.lanes
                    and own[tc.VAR_POSITION][0] >= end.x - 1e-3):
                # Into the end of its lane (SUMO stops it there): a crash, as in the twin.
                self._release(conn, self._vid[agent])
                states[agent] = AgentState("crashed", lane=lane,
                                           route=self._states[agent].route)
                continue
            states[agent] = AgentState(
                "alive", ego=ego[:4], others=others,
                lane=lane,
                speed=float(ego[4]),
                # Without the sublane model a SUMO vehicle always points along its lane.
                forward_speed=float(ego[4]),
                route=self._split.route_of(edge) if self._split else "",
                lane_range=self.scenario.network.lane_range(edge, lane) if self._ranged
                else None,
            )
        return states

    # --- public reads (benchmarks and traffic statistics) -------------------------------

    def sumo_args(self, seed: int = 0) -> list[str]:
        """The SUMO command line (without the binary) of a reset with ``seed``."""
        return [*self._base_args, "--seed", str(int(seed) % (2**31 - 1))]

    @property
    def vehicle_ids(self) -> dict[str, str]:
        """SUMO vehicle id of every agent of the current episode (live or not)."""
        return dict(self._vid)

    def background_lanes(self) -> dict[str, int]:
        """The lane of every vehicle on the road that is not an agent, by SUMO id."""
        conn, agents = self.sim.conn, set(self._vid.values())
        offset = self._offset  # scenario lanes: the exit mainline's SUMO lane 0 is lane 1
        return {vid: conn.vehicle.getLaneIndex(vid) + (
                    offset.get(conn.vehicle.getRoadID(vid), 0) if offset else 0)
                for vid in conn.vehicle.getIDList() if vid not in agents}

    def background(self) -> np.ndarray:
        """(n, 3) rows of (lane, front position, speed) of every vehicle on the population's
        route that is not an agent: the traffic as it is now."""
        conn, agents = self.sim.conn, set(self._vid.values())
        rows = []
        for edge in dict.fromkeys(self.scenario.population.route):
            offset = sum(self.scenario.network.edge_lengths[e] for e in
                         self.scenario.population.route[: self.scenario.population.route.index(
                             edge)])
            for vid in conn.edge.getLastStepVehicleIDs(edge):
                if vid not in agents:
                    rows.append((conn.vehicle.getLaneIndex(vid) + self._offset.get(edge, 0),
                                 offset + conn.vehicle.getLanePosition(vid),
                                 conn.vehicle.getSpeed(vid)))
        return np.array(rows, dtype=float).reshape(-1, 3)

    def _shutdown(self) -> None:
        self.sim.close()
        self._tmp.cleanup()
