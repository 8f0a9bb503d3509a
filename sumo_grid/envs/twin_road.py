"""The twin's ``Road``: highway-env's dynamics with shortcuts that change none of them
(``tests/test_highway.py`` holds its trajectories bit for bit against upstream's
``Road``): collision checks only for the agents, a neighbour search by
bisection over the positions of the current substep, and, with the compiled background
(``twin_traffic.CompiledTraffic``), the agents moved inside its loop.
"""

from __future__ import annotations

import bisect

import numpy as np
from highway_env.road.lane import StraightLane
from highway_env.road.road import LaneIndex, Road
from highway_env.vehicle.kinematics import Vehicle
from highway_env.vehicle.objects import Landmark

from sumo_grid.envs.twin_network import StraightRoadNetwork
from sumo_grid.envs.twin_traffic import BatchedTraffic, CompiledTraffic


class TwinRoad(Road):
    """highway-env's ``Road`` with upstream's dynamics and three shortcuts.

    - Collisions are checked only for vehicles whose ``check_collisions`` is set (the
      agents), each pair once and in upstream's order (the lower list index calls
      ``handle_collisions``), after a vectorised distance pre-filter that is looser than
      upstream's own spherical pre-check.
    - During ``act`` every vehicle sees the same positions (nothing moves until ``step``),
      so ``neighbour_vehicles`` bisects one sorted list per lane instead of scanning every
      vehicle for every query.
    - With a ``CompiledTraffic`` that takes the agents (``act`` returns true: the road
      holds only plain ``MDPVehicle`` agents), their ``act`` and ``step`` happen inside the
      traffic's compiled ``step``, and the road only checks collisions afterwards.
    """

    def __init__(self, network: StraightRoadNetwork, np_random: np.random.Generator,
                 record_history: bool = False, traffic: BatchedTraffic | None = None) -> None:
        super().__init__(network=network, np_random=np_random, record_history=record_history)
        self._cache: tuple[list, list[float], list[float], dict] | None = None
        self._moved = False  # whether the compiled traffic's step moves the agents too
        self.traffic = traffic
        """The batched background beside ``vehicles`` (``None``: all are upstream's)."""

    def act(self) -> None:
        """Decide every vehicle's action on positions frozen for the substep."""
        self._moved = False
        if isinstance(self.traffic, CompiledTraffic):
            # The kernel moves the agents too where it can (then nothing is left to act).
            self._moved = self.traffic.act(self)
            if self._moved:
                return
        elif self.traffic is not None:
            self.traffic.act(self)
        movers = [v for v in self.vehicles + self.objects if not isinstance(v, Landmark)]
        xs = [float(v.position[0]) for v in movers]
        ys = [float(v.position[1]) for v in movers]
        self._cache = (movers, xs, ys, {})
        try:
            for vehicle in self.vehicles:
                vehicle.act()
        finally:
            self._cache = None

    def _on_lane(self, lane: StraightLane) -> tuple[list[float], list[int]]:
        """(s, list index) of every vehicle on ``lane`` (upstream's margin of 1 m), sorted."""
        _, xs, ys, lanes = self._cache
        found = lanes.get(id(lane))
        if found is None:
            x0, y0 = float(lane.start[0]), float(lane.start[1])
            half = lane.width / 2 + 1
            lo, hi = -lane.VEHICLE_LENGTH, lane.length + lane.VEHICLE_LENGTH
            # StraightLane along +x: longitudinal = x - x0 and lateral = y - y0, exactly.
            rows = sorted((x - x0, i) for i, (x, y) in enumerate(zip(xs, ys, strict=True))
                          if abs(y - y0) <= half and lo <= x - x0 < hi)
            found = lanes[id(lane)] = ([r[0] for r in rows], [r[1] for r in rows])
        return found

    def neighbour_vehicles(self, vehicle: Vehicle, lane_index: LaneIndex | None = None
                           ) -> tuple[Vehicle | None, Vehicle | None]:
        """Preceding and following vehicle on ``lane_index``, exactly as upstream finds them.

        Upstream scans every vehicle in list order: the front one is the smallest s >= the
        ego's (the LAST in list order among equals), the rear one the largest s below it
        (the FIRST among equals). A sorted (s, index) list and two bisections give the same.
        """
        if self._cache is None or self.neighbour_vehicles_connected_lanes:
            return super().neighbour_vehicles(vehicle, lane_index)
        lane_index = lane_index or vehicle.lane_index
        if not lane_index:
            return None, None
        lane = self.network.get_lane(lane_index)
        s = lane.local_coordinates(vehicle.position)[0]
        svals, order = self._on_lane(lane)
        movers = self._cache[0]
        v_front = v_rear = None
        p = bisect.bisect_left(svals, s)
        q = p
        while q < len(svals):
            best = svals[q]
            end = bisect.bisect_right(svals, best, q)
            for k in range(end - 1, q - 1, -1):  # last in list order among equals
                if movers[order[k]] is not vehicle:
                    v_front = movers[order[k]]
                    break
            if v_front is not None:
                break
            q = end
        if p > 0:
            best = svals[p - 1]
            v_rear = movers[order[bisect.bisect_left(svals, best)]]  # first among equals
        return v_front, v_rear

    def step(self, dt: float) -> None:
        """Move every vehicle, then check the collisions that involve a checking vehicle."""
        if not self._moved:
            for vehicle in self.vehicles:
                vehicle.step(dt)
        self._moved = False
        vehicles = self.vehicles
        checkers = [i for i, v in enumerate(vehicles) if v.check_collisions]
        if self.traffic is not None:
            self.traffic.step(dt)
            self.traffic.collide([vehicles[i] for i in checkers], dt)
        if not checkers:
            return
        pos = np.array([v.position for v in vehicles])
        reach = np.array([v.diagonal / 2 + abs(v.speed) * dt for v in vehicles])
        for i in checkers:
            me = vehicles[i]
            dist = np.hypot(pos[:, 0] - pos[i, 0], pos[:, 1] - pos[i, 1])
            # Upstream skips a pair beyond (d1 + d2) / 2 + speed1 * dt; this bound is wider.
            near = np.flatnonzero(dist <= reach + reach[i] + 1e-6)
            for j in near:
                other = vehicles[j]
                if j == i or (other.check_collisions and j < i):
                    continue  # itself, or a pair already handled from the other side
                first, second = (me, other) if i < j else (other, me)
                first.handle_collisions(second, dt)
            for other in self.objects:
                me.handle_collisions(other, dt)
