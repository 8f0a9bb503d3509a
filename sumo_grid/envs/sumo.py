"""The driving environment over Eclipse SUMO.

Controlled vehicles drive with SUMO's safety switched off so that unsafe manoeuvres really
collide: speed mode 6 (physical acceleration limits only, no safe-speed check) with
``setSpeed``, and lane-change mode 0 (no own lane changes; ``changeLane`` ignores everyone).
SUMO detects the contact (``--collision.mingap-factor 0``) and removes the vehicles
involved (``--collision.action remove``); highway-env's twin removes them too, so a crash
means the same in both. Background vehicles keep SUMO's normal models.

Per decision the environment makes one ``simulationStep`` call (all substeps inside SUMO),
one command per agent whose target changed, and reads state through subscriptions: the
simulation's colliding/arrived lists (which accumulate over the multi-step call) and, per
agent, one context subscription of everything within perception, the agent included.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from sumo_grid.envs.base import AgentState, Command, DrivingEnv
from sumo_grid.envs.simulator import Simulator, constants
from sumo_grid.scenario.model import Scenario

AGENT_TYPE = "sumo_grid_agent"
AGENT_ROUTE = "sumo_grid_agents"
SPEED_MODE_UNSAFE = 0b00110  # regard max accel/decel only: no safe-speed check
LANE_CHANGE_MODE_UNSAFE = 0  # no autonomous changes; TraCI changes ignore other drivers


def density_routes(scenario: Scenario) -> str:
    """A SUMO route file with one Poisson flow per lane for a ``density`` traffic spec.

    Flow per lane = density x mean speed; desired speeds span [speed_min, speed_max]. The
    vehicle type copies highway-env's IDMVehicle parameters. Density 0 is an empty road.
    """
    tr = scenario.traffic
    if not tr.density:
        return "<routes/>\n"
    lanes = min(scenario.network.edges[e] for e in tr.route)
    mean = 0.5 * (tr.speed_min + tr.speed_max)
    per_hour = tr.density * mean * 3.6
    limit = 30.0
    lo, hi = tr.speed_min / limit, tr.speed_max / limit
    flows = "\n".join(
        f'  <flow id="bg{k}" route="bg" type="background" begin="0" end="1e9" '
        f'period="exp({per_hour / 3600:.6f})" departLane="{k}" departSpeed="max" '
        f'departPos="base"/>' for k in range(lanes))
    return (
        "<routes>\n"
        f'  <vType id="background" carFollowModel="IDM" accel="3.0" decel="5.0" '
        f'emergencyDecel="9.0" tau="1.5" minGap="5.0" delta="4" length="5.0" width="2.0" '
        f'sigma="0" speedFactor="normc({(lo + hi) / 2:.4f},{(hi - lo) / 4:.4f},{lo:.4f},'
        f'{hi:.4f})"/>\n'
        f'  <route id="bg" edges="{" ".join(tr.route)}"/>\n{flows}\n</routes>\n')


class SumoEnv(DrivingEnv):
    """PettingZoo ParallelEnv over SUMO; see the module docstring for the control model."""

    metadata: ClassVar[dict[str, Any]] = {
        "name": "sumo_grid_sumo_v0", "render_modes": ["human", "rgb_array"], "render_fps": 1}
    simulator = "sumo"

    def __init__(self, scenario: Scenario, seed: int | None = None,
                 render_mode: str | None = None, backend: str = "libsumo") -> None:
        super().__init__(scenario, seed, render_mode)
        gui = render_mode == "human"
        self.sim = Simulator("traci" if gui else backend, gui=gui)
        self._tmp = tempfile.TemporaryDirectory(prefix="sumo_grid_")
        routes = scenario.traffic.routes_file
        if routes is None:
            routes = Path(self._tmp.name) / "density.rou.xml"
            routes.write_text(density_routes(scenario))
        self._base_args = [
            "-n", str(scenario.network.net_file), "-r", str(routes),
            "--step-length", repr(scenario.timing.step_length),
            "--collision.action", "remove", "--collision.mingap-factor", "0",
            "--time-to-teleport", "-1", "--no-step-log", "true", "--no-warnings", "true",
            "--duration-log.disable", "true", "--xml-validation", "never",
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
        self._preferred = {a.name: set(a.preferred_route) for a in scenario.population.agents}

    # --- episode start -----------------------------------------------------------------

    def _start_episode(self, seed: int | None) -> None:
        conn = self.sim.conn
        if seed is not None or not self.sim.running:
            sumo_seed = int(seed if seed is not None else 0) % (2**31 - 1)
            self.sim.start([*self._base_args, "--seed", str(sumo_seed)])
            conn = self.sim.conn
            self._setup_types(conn)
            conn.simulation.subscribe(self._sim_vars)
            conn.simulationStep(self.scenario.timing.warmup)
        else:
            known = set(conn.vehicle.getIDList())
            for vid in self._vid.values():
                if vid in known:
                    self._release(conn, vid)
        self._episode += 1
        self._place_agents(conn)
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

    def _occupancy(self, conn) -> dict[int, list[float]]:
        """Front positions per lane of every vehicle on the first route edge (once a reset)."""
        first = self.scenario.population.route[0]
        lanes: dict[int, list[float]] = {k: [] for k in range(self.scenario.lanes)}
        for vid in conn.edge.getLastStepVehicleIDs(first):
            lanes.setdefault(conn.vehicle.getLaneIndex(vid), []).append(
                conn.vehicle.getLanePosition(vid))
        return lanes

    def _place_agents(self, conn) -> None:
        taken = self._occupancy(conn)
        pending = list(self.possible_agents)
        pop = self.scenario.population
        step = self.scenario.timing.step_length
        for attempt in range(20):
            placed = {}
            for agent in pending:
                lane, x = self._spot(self._specs[agent].start_lane, taken)
                # Unique per attempt: a refused vehicle's id may linger until the next step.
                vid = f"{agent}.{self._episode}.{attempt}"
                conn.vehicle.add(vid, AGENT_ROUTE, typeID=AGENT_TYPE, depart="now",
                                 departLane=str(lane), departPos=f"{x:.3f}",
                                 departSpeed=f"{pop.initial_speed:.3f}")
                conn.vehicle.setSpeedMode(vid, SPEED_MODE_UNSAFE)
                conn.vehicle.setLaneChangeMode(vid, LANE_CHANGE_MODE_UNSAFE)
                conn.vehicle.setSpeed(vid, pop.initial_speed)
                placed[agent] = (vid, lane, x)
                taken.setdefault(lane, []).append(x)
            conn.simulationStep(conn.simulation.getTime() + step)
            inserted = set(conn.vehicle.getIDList())
            pending = []
            for agent, (vid, lane, x) in placed.items():
                if vid in inserted:
                    self._vid[agent] = vid
                    conn.vehicle.subscribeContext(vid, self._tc.CMD_GET_VEHICLE_VARIABLE,
                                                  self.scenario.observation.perception,
                                                  self._vars)
                else:  # SUMO refused the insertion (unsafe for a follower): try elsewhere
                    conn.vehicle.remove(vid)
                    taken[lane].remove(x)
                    pending.append(agent)
            if not pending:
                return
        raise RuntimeError(f"SUMO refused to insert {', '.join(pending)} 20 times at safe-looking "
                           "spots; lower the traffic or widen the spawn range")

    # --- one decision ------------------------------------------------------------------

    def _apply_commands(self, commands: dict[str, Command]) -> None:
        vehicle = self.sim.conn.vehicle
        for agent, cmd in commands.items():
            vid = self._vid[agent]
            if cmd.lane_changed:
                vehicle.changeLane(vid, cmd.lane, self._period)
            if cmd.speed_changed:
                vehicle.setSpeed(vid, cmd.speed)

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
                states[agent] = AgentState(status, lane=self._states[agent].lane)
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
            states[agent] = AgentState(
                "alive", ego=ego[:4], others=others, lane=int(own[tc.VAR_LANE_INDEX]),
                speed=float(ego[4]),
                # Without the sublane model a SUMO vehicle always points along its lane.
                forward_speed=float(ego[4]),
                on_preferred_route=own[tc.VAR_ROAD_ID] in self._preferred[agent],
            )
        return states

    def render(self) -> np.ndarray | None:
        """With ``render_mode="human"`` sumo-gui draws every step itself; ``"rgb_array"``
        frames come from the renderer both simulators share (``DrivingEnv.render``)."""
        return None if self.render_mode == "human" else super().render()

    def _shutdown(self) -> None:
        self.sim.close()
        self._tmp.cleanup()
