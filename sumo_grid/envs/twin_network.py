"""The twin's road network: a scenario's SUMO network as highway-env ``StraightLane``s,
and the check that refuses what they cannot represent (``check_representable``).

Three kinds are built, never an approximation: one straight road of parallel lanes
(``StraightRoadNetwork``, highway-v0's); a trunk dividing into parallel straight branches
that go on in the trunk's lanes (``SplitRoadNetwork``, exit-v0's road with straight lanes
in place of its circular exit: ``networks/exit``); and a chain of straight edges on which
an on-ramp's lane ends (``ChainRoadNetwork``, merge-v0's: ``networks/merge``). The
straight road looks up a vehicle's closest lane in closed form on its parallel lanes
(upstream's arithmetic, in upstream's order); the others use upstream's lookups.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
from highway_env.road.lane import LineType, StraightLane
from highway_env.road.road import LaneIndex, RoadNetwork

from sumo_grid.scenario.errors import ScenarioError
from sumo_grid.scenario.model import Network, Scenario

SPEED_LIMIT = 30.0
"""Road speed limit (m/s): highway-v0's, and the 4-lane network's."""
NODES = ("0", "1")
"""The highway-env edge of the straight road (and of a split's trunk)."""


def check_representable(scenario: Scenario) -> None:
    """Refuse a scenario that highway-env's straight lanes cannot represent.

    Three kinds of network are built: one straight road of parallel lanes (highway-v0's);
    a trunk that divides into branches of parallel straight lanes, each trunk lane going on
    in a straight line onto the branch that SUMO's lane connections lead it to (exit-v0's
    road, with straight lanes in place of its circular exit); and a chain of straight edges
    along the route on which an on-ramp's lane ends (merge-v0's). Anything else is refused,
    never approximated.
    """
    net = scenario.network
    if net.straight:
        return
    if net.split is not None:
        problem = _split_problem(net)
    elif net.lane_end is not None:
        problem = _chain_problem(net, scenario.population.route)
    else:
        problem = None
    if (net.split is not None or net.lane_end is not None) and problem is None:
        return
    missing = problem or "; ".join(net.features) or "a network that is not one straight road"
    raise ScenarioError(
        scenario.path, scenario.lines.get("network"), "network",
        f"simulator='highway' cannot represent network {net.net_file.name}: it has "
        f"{missing}; the twin builds one straight road of parallel lanes (highway-v0) or a "
        "trunk dividing into parallel straight branches that go on in the trunk's lanes "
        "(exit-v0, straight), or a chain of straight edges on which an on-ramp's lane "
        "ends (merge-v0, straight), never an approximation",
        "run this scenario with simulator='sumo', or give it a network of one of those "
        "three kinds (networks/4lane, networks/exit, networks/merge)")


def _chain_problem(net: Network, route: tuple[str, ...]) -> str | None:
    """Why a network with a lane end is not a chain of straight edges along the route, on
    one lane grid, with barriers on the route's first edge only; None when it is."""
    if not net.lane_geometry:
        return next((f for f in net.features if "not a straight" in f),
                    "lanes that are not straight west-to-east lines on one lane grid")
    if set(net.edges) != set(route):
        return "edges beside the population's route"
    x = 0.0
    for edge in route:
        if any(abs(x0 - x) > 1e-3 for x0, _, _ in net.lane_geometry[edge]):
            return f"edge {edge!r} not starting where the one before it ends"
        x = net.lane_geometry[edge][0][1]
    if any(edge != route[0] for edge in net.barriers):
        return "a barrier between lanes beyond the route's first edge"
    return None


def _split_problem(net: Network) -> str | None:
    """Why a network with a split is not a trunk dividing into parallel straight branches
    that continue the trunk's lanes; None when it is."""
    split, geometry = net.split, net.lane_geometry
    if not geometry:
        return next((f for f in net.features if "not a straight" in f),
                    "lanes that are not straight west-to-east lines")
    if set(net.edges) != {split.trunk, *split.branches}:
        return "edges beyond the trunk and its branches"
    ends = {round(x1, 3) for b in split.branches for _, x1, _ in geometry[b]}
    if len(ends) != 1:
        return "branches of different lengths (the twin lets vehicles leave at one x)"
    trunk_y = [y for _, _, y in geometry[split.trunk]]
    for k, y in enumerate(trunk_y):
        if round(geometry[split.trunk][k][1], 3) != round(split.x, 3):
            return f"trunk lane {k} ending before the split"
        ahead = [b for b in split.branches for x0, _, by in geometry[b]
                 if abs(by - y) < 1e-3 and abs(x0 - split.x) < 1e-3]
        if ahead != [split.branch_of(k)]:
            return (f"trunk lane {k} leading onto {split.branch_of(k)!r} but not going on "
                    "in a straight line onto it")
    return None


def route_length(scenario: Scenario) -> float:
    """Length (m) of the population's route: where SUMO's vehicles arrive. With a split,
    where the branches end (they all end at one x, see ``check_representable``)."""
    net = scenario.network
    if net.split is not None:
        branch = next(iter(net.split.branches))
        return float(net.lane_geometry[branch][0][1])
    return float(sum(net.edge_lengths[e] for e in scenario.population.route))


class StraightRoadNetwork(RoadNetwork):
    """Parallel straight lanes along +x from x = 0, highway-env index 0 = leftmost (y = 0).

    ``get_closest_lane_index`` is upstream's argmin over ``distance_with_heading``, with the
    same float operations in the same order, written out for lanes along +x instead of
    going through numpy for every lane of every vehicle on every substep.
    """

    def __init__(self, lanes: int, width: float, length: float,
                 speed_limit: float = SPEED_LIMIT) -> None:
        super().__init__()
        for k in range(lanes):
            line_types = (LineType.CONTINUOUS_LINE if k == 0 else LineType.STRIPED,
                          LineType.CONTINUOUS_LINE if k == lanes - 1 else LineType.NONE)
            self.add_lane(*NODES, StraightLane([0.0, k * width], [length, k * width],
                                               width=width, line_types=line_types,
                                               speed_limit=speed_limit))
        self._lanes = self.graph[NODES[0]][NODES[1]]
        self._ys = [float(lane.start[1]) for lane in self._lanes]
        self._length = float(self._lanes[0].length)

    def get_closest_lane_index(self, position: np.ndarray,
                               heading: float | None = None) -> LaneIndex:
        """Index of the lane closest to ``position`` (and ``heading``), as upstream's."""
        s = float(position[0])  # dot(delta, (1, 0)) is exactly delta[0]
        y = float(position[1])
        extra_end, extra_start = max(s - self._length, 0), max(0 - s, 0)
        angle = 0.0
        if heading is not None:
            # wrap_to_pi(heading - 0.0), as StraightLane.local_angle computes it
            angle = abs(((heading - 0.0) + np.pi) % (2 * np.pi) - np.pi)
        best, best_d = 0, math.inf
        for k, lane_y in enumerate(self._ys):
            d = abs(y - lane_y) + extra_end + extra_start
            if heading is not None:
                d = d + 1.0 * angle
            if d < best_d:  # strict: the first of equal distances wins, as np.argmin
                best, best_d = k, d
        return (*NODES, best)


class SplitRoadNetwork(RoadNetwork):
    """A trunk dividing into branches: SUMO's lanes as highway-env ``StraightLane``s.

    Every lane of the SUMO network runs straight along +x (``check_representable``), so each
    becomes one straight lane in the common frame, highway-env index 0 = the leftmost lane
    of its edge; the branches run on past their end by ``extra`` metres (as the straight
    road does). Edge keys: the trunk is ("0", "1"), a branch is ("1", its SUMO edge id).
    At the end of a trunk lane upstream's ``next_lane`` takes the branch lane closest to
    the lane's centre line, which is the one it goes on to in a straight line: the branch
    SUMO's lane connections lead it onto. Lane lookups are upstream's.
    """

    def __init__(self, net: Network, extra: float, speed_limit: float = SPEED_LIMIT) -> None:
        super().__init__()
        split = net.split
        self.keys: dict[str, tuple[str, str]] = {split.trunk: NODES}
        self.keys |= {b: (NODES[1], b) for b in split.branches}
        for edge, key in self.keys.items():
            rows = net.lane_geometry[edge]
            for j in range(len(rows)):  # highway-env order: from the left
                x0, x1, y = rows[len(rows) - 1 - j]
                end = x1 + (0.0 if edge == split.trunk else extra)
                line_types = (LineType.CONTINUOUS_LINE if j == 0 else LineType.STRIPED,
                              LineType.CONTINUOUS_LINE if j == len(rows) - 1
                              else LineType.NONE)
                common_y = net.left_lane_y - y
                self.add_lane(*key, StraightLane([x0, common_y], [end, common_y],
                                                 width=net.lane_width, line_types=line_types,
                                                 speed_limit=speed_limit))


class ChainRoadNetwork(RoadNetwork):
    """A chain of straight edges (``networks/merge``): SUMO's lanes as highway-env
    ``StraightLane``s in the common frame, highway-env index 0 = the leftmost lane of its
    edge.

    Edge i runs from node ``str(i)`` to ``str(i + 1)``; lanes a barrier parts from the
    edge's leftmost ones (the on-ramp beside the approach) form an edge of their own, from
    node ``"i.s"`` (s: its first SUMO lane), so that neither upstream's lane changes nor
    ours cross the barrier (merge-v0 builds its ramp as edges of its own too). At an edge's
    end upstream's ``next_lane`` takes the next edge's lane closest to the lane's centre
    line: the lane of the same scenario number, the one SUMO's connections lead onto. The
    last edge runs on past its end by ``extra`` metres (as the straight road does).
    """

    def __init__(self, net: Network, route: tuple[str, ...], extra: float,
                 speed_limit: float = SPEED_LIMIT) -> None:
        super().__init__()
        self.keys: dict[tuple[str, int], tuple[str, str]] = {}
        """(SUMO edge, SUMO lane) -> highway-env edge."""
        self.ranges: dict[tuple[str, str], tuple[int, int]] = {}
        """highway-env edge -> its scenario lanes (first, end)."""
        for i, edge in enumerate(route):
            rows = net.lane_geometry[edge]
            cuts = [0, *(k + 1 for k in net.barriers.get(edge, ())), len(rows)]
            offset = net.lane_offset.get(edge, 0)
            for lo, hi in itertools.pairwise(cuts):
                key = (str(i) if hi == len(rows) else f"{i}.{lo}", str(i + 1))
                self.ranges[key] = (lo + offset, hi + offset)
                for j in range(hi - lo):  # highway-env order: from the left
                    x0, x1, y = rows[hi - 1 - j]
                    self.keys[(edge, hi - 1 - j)] = key
                    end = x1 + (extra if i == len(route) - 1 else 0.0)
                    line_types = (LineType.CONTINUOUS_LINE if j == 0 else LineType.STRIPED,
                                  LineType.CONTINUOUS_LINE if j == hi - lo - 1
                                  else LineType.NONE)
                    common_y = net.left_lane_y - y
                    self.add_lane(*key, StraightLane([x0, common_y], [end, common_y],
                                                     width=net.lane_width,
                                                     line_types=line_types,
                                                     speed_limit=speed_limit))


__all__ = ["NODES", "SPEED_LIMIT", "ChainRoadNetwork", "SplitRoadNetwork", "StraightRoadNetwork",
           "check_representable", "route_length"]
