"""SUMO networks (``.net.xml``) read into a ``Network``: edges, lanes and their
geometry, lane connections, the route choice at a split (an off-ramp), a lane end (an
on-ramp) and the barriers between lanes; and the check that a route's lanes go on.
"""

from __future__ import annotations

import itertools
from pathlib import Path

from lxml import etree

from sumo_grid.scenario.errors import ScenarioError
from sumo_grid.scenario.model import LaneEnd, Network, Split
from sumo_grid.scenario.safe_xml import parse_xml
from sumo_grid.sumo_home import sumo_xsd


def load_network(net_file: Path) -> Network:
    """Read a ``.net.xml`` (validated against SUMO's XSD) into a ``Network``."""
    tree = parse_xml(net_file, sumo_xsd("net_file.xsd"), "network",
                     "make it valid against SUMO's net_file.xsd")
    edges: dict[str, int] = {}
    lengths: dict[str, float] = {}
    speeds: dict[str, float] = {}
    shapes: dict[str, list[list[tuple[float, float]]]] = {}
    edge_lines: dict[str, int] = {}
    lane_widths: dict[str, float] = {}
    internal_index: dict[str, tuple[str, int]] = {}  # internal lane -> (its edge, index)
    for edge in tree.getroot().iter("edge"):
        if edge.get("function") == "internal":
            for lane in edge.findall("lane"):
                internal_index[lane.get("id")] = (edge.get("id"), int(lane.get("index")))
            continue
        lanes = edge.findall("lane")
        if not lanes:
            raise ScenarioError(net_file, edge.sourceline, "edge", f"edge {edge.get('id')!r} "
                                "has no lanes", "rebuild the network with netconvert")
        edges[edge.get("id")] = len(lanes)
        edge_lines[edge.get("id")] = edge.sourceline
        lane_widths[edge.get("id")] = min(float(ln.get("width", 3.2)) for ln in lanes)
        lengths[edge.get("id")] = float(lanes[0].get("length"))
        speeds[edge.get("id")] = float(lanes[0].get("speed"))
        shapes[edge.get("id")] = [
            [tuple(map(float, p.split(","))) for p in lane.get("shape").split()]
            for lane in sorted(lanes, key=lambda ln: int(ln.get("index")))
        ]
    if not edges:
        raise ScenarioError(net_file, 1, "net", "the network has no edges",
                            "build it from plain XML with netconvert (sumo-grid build-networks)")
    pairs: dict[tuple[str, str], set[tuple[int, int]]] = {}
    vias: list[tuple[str, str, int]] = []  # (internal lane, to edge, to lane)
    for conn in tree.getroot().iter("connection"):
        a, b = conn.get("from"), conn.get("to")
        if a in edges and b in edges:
            pairs.setdefault((a, b), set()).add((int(conn.get("fromLane")),
                                                 int(conn.get("toLane"))))
            if conn.get("via"):
                vias.append((conn.get("via"), b, int(conn.get("toLane"))))
    connections = {k: tuple(sorted(v)) for k, v in pairs.items()}
    first = next(iter(edges))
    lane_shapes = shapes[first]
    widths = [float(ln.get("width", 3.2)) for ln in tree.getroot().iter("lane")]
    features = []
    if len(edges) > 1:
        features.append(f"{len(edges)} edges (junctions or ramps)")
    if len({len(s) for s in shapes.values()}) > 1 or len(set(edges.values())) > 1:
        features.append("a changing number of lanes")
    for lane in lane_shapes:
        ys = {round(y, 3) for _, y in lane}
        if len(lane) != 2 or len(ys) != 1 or lane[1][0] <= lane[0][0]:
            features.append("a lane that is not a straight west-to-east line")
            break
    left_y = lane_shapes[-1][0][1]
    split, offsets, geometry, why = _route_choice(net_file, edges, connections, edge_lines,
                                                  shapes, widths[0])
    if split is not None:
        features = [f"an off-ramp: edge {split.trunk!r} divides into "
                    f"{', '.join(repr(b) for b in split.branches)}"]
        if why:
            features.append(why)
    lane_end = None
    if split is None:
        lane_end, drop_offsets = _lane_end(net_file, edges, connections, edge_lines, shapes)
        offsets.update(drop_offsets)
        if lane_end is not None:
            plural = "s" if len(lane_end.lanes) > 1 else ""
            features = [f"an on-ramp: lane{plural} {', '.join(map(str, lane_end.lanes))} of edge "
                        f"{lane_end.edge!r} end at x = {lane_end.x:g} m"]
            geometry, why = _straight_geometry(shapes, widths[0],
                                               shapes[lane_end.edge][0][0][1])
            if why:
                features.append(why.replace("the grid", "one lane grid"))
    barriers = _barriers(tree)
    # A junction's internal lane is numbered as the lane it leads onto.
    internal: dict[str, str] = {}
    for via, to, to_lane in vias:
        if via in internal_index:
            edge, index = internal_index[via]
            internal[edge] = to
            offsets.setdefault(edge, to_lane + offsets.get(to, 0) - index)
    return Network(
        net_file=net_file, edges=edges, edge_lengths=lengths, lane_width=widths[0],
        left_lane_y=left_y, straight=not features, features=tuple(features),
        edge_speeds=speeds, split=split, lane_offset=offsets, lane_geometry=geometry,
        internal=internal, connections=connections, edge_lines=edge_lines,
        lane_widths=lane_widths, lane_end=lane_end, barriers=barriers,
    )


def _barriers(tree: etree._ElementTree) -> dict[str, tuple[int, ...]]:
    """Edge -> the SUMO lanes k between which and k + 1 no car may change: lane k's
    ``changeLeft`` or lane k + 1's ``changeRight`` names vehicle classes without
    ``passenger`` (SUMO's lists of the classes that may change)."""
    def closed(value: str | None) -> bool:
        return value is not None and not {"passenger", "all"} & set(value.split())

    out: dict[str, tuple[int, ...]] = {}
    for edge in tree.getroot().iter("edge"):
        if edge.get("function") == "internal":
            continue
        lanes = sorted(edge.findall("lane"), key=lambda ln: int(ln.get("index")))
        ks = tuple(k for k in range(len(lanes) - 1)
                   if closed(lanes[k].get("changeLeft")) or closed(lanes[k + 1].get("changeRight")))
        if ks:
            out[edge.get("id")] = ks
    return out


def _lane_end(net_file: Path, edges: dict[str, int],
              connections: dict[tuple[str, str], tuple[tuple[int, int], ...]],
              edge_lines: dict[str, int], shapes: dict[str, list[list[tuple[float, float]]]]
              ) -> tuple[LaneEnd | None, dict[str, int]]:
    """The lane end of a network whose edges form one chain and on which, from one edge to
    the next, the rightmost m lanes end while the others go on shifted by m (an on-ramp's
    acceleration lane); and the scenario lane offsets it gives (m on every edge after it).
    (None, {}) for any other network: a lane that ends elsewhere stays refused on a route
    (``check_route_lanes``)."""
    nexts: dict[str, set[str]] = {}
    for a, b in connections:
        nexts.setdefault(a, set()).add(b)
    if any(len(v) != 1 for v in nexts.values()):
        return None, {}
    drops = []
    for (a, b), pairs in connections.items():
        shifts = {i - j for i, j in pairs}
        fed = {i for i, _ in pairs}
        m = edges[a] - edges[b]
        if m > 0 and shifts == {m} and fed == set(range(m, edges[a])):
            drops.append((a, b, m))
    if len(drops) != 1:
        return None, {}
    a, b, m = drops[0]
    offsets: dict[str, int] = {}
    edge, seen = b, {a}
    while edge is not None and edge not in seen:
        seen.add(edge)
        offsets[edge] = m
        (following,) = nexts.get(edge, {None})
        if following is not None:
            problem = _lane_goes_on(edge, following, edges[edge], connections)
            if problem:
                raise ScenarioError(net_file, edge_lines.get(edge), "edge", problem,
                                    "rebuild the network so that every lane goes on in its "
                                    "own lane (a .con.xml with a connection per lane)")
        edge = following
    x = max(p[0] for lane in shapes[a][:m] for p in lane)
    return LaneEnd(edge=a, lanes=tuple(range(m)), x=x, next=b), offsets


def _straight_geometry(shapes: dict[str, list[list[tuple[float, float]]]], width: float,
                       base_y: float) -> tuple[dict[str, tuple], str]:
    """(geometry, why not): (x start, x end, SUMO y) of every lane of every edge when all
    run straight west to east on the grid of lanes ``width`` apart through ``base_y`` (what
    highway-env's straight lanes can match); otherwise ({}, the lane that does not)."""
    geometry: dict[str, tuple] = {}
    for edge, lanes in shapes.items():
        rows = []
        for k, lane in enumerate(lanes):
            ys = {round(y, 3) for _, y in lane}
            grid = (lane[0][1] - base_y) / width
            if len(lane) != 2 or len(ys) != 1 or lane[1][0] <= lane[0][0] or abs(
                    grid - round(grid)) > 1e-6:
                return {}, (f"lane {k} of edge {edge!r} is not a straight west-to-east line "
                            "on the grid")
            rows.append((lane[0][0], lane[1][0], lane[0][1]))
        geometry[edge] = tuple(rows)
    return geometry, ""


def _route_choice(net_file: Path, edges: dict[str, int],
                  connections: dict[tuple[str, str], tuple[tuple[int, int], ...]],
                  edge_lines: dict[str, int],
                  shapes: dict[str, list[list[tuple[float, float]]]], width: float
                  ) -> tuple[Split | None, dict[str, int], dict[str, tuple], str]:
    """The split of a network with a choice of route, read from its lane connections.

    Returns (split, lane offsets, lane geometry, why not parallel): a split exists when one
    edge leads onto several edges, each of its lanes onto one of them, and each of those
    goes on through a chain of single edges (or ends). The lane offsets come from the
    connections (a branch's SUMO lane j continues trunk lane j + offset, the same offset for
    all of its lanes; a chain keeps its branch's lanes); a network whose connections do not
    number the lanes so is refused. The geometry is filled when every lane runs straight
    west to east on the split edge's lane grid (what highway-env's straight lanes can
    match); otherwise ``why`` says which lane does not.
    """
    successors: dict[str, dict[str, set[int]]] = {}
    for (a, b), lanes in connections.items():
        successors.setdefault(a, {})[b] = {i for i, _ in lanes}
    dividing = [e for e, nxt in successors.items() if len(nxt) > 1]
    if len(dividing) != 1:
        return None, {}, {}, ""
    trunk = dividing[0]
    branches = successors[trunk]
    if any(len([b for b, lanes in branches.items() if k in lanes]) != 1
           for k in range(edges[trunk])):
        return None, {}, {}, ""
    beyond: dict[str, tuple[str, ...]] = {}
    for branch in branches:
        chain, edge = [], branch
        while edge in successors:
            if len(successors[edge]) != 1:  # a second split: not a chain
                return None, {}, {}, ""
            (edge,) = successors[edge]
            if edge == trunk or edge in branches or edge in chain:
                return None, {}, {}, ""
            chain.append(edge)
        if chain:
            beyond[branch] = tuple(chain)
    offsets: dict[str, int] = {}

    def refuse(edge: str, problem: str) -> ScenarioError:
        return ScenarioError(net_file, edge_lines.get(edge), "edge", problem,
                             "rebuild the network so that every lane goes on in its own "
                             "lane (a .con.xml with a connection per lane, in order)")

    for branch in branches:
        shifts = {i - j for i, j in connections[(trunk, branch)]}
        if len(shifts) != 1:
            raise refuse(trunk, f"the lanes of {trunk!r} lead onto {branch!r} out of order "
                         f"({connections[(trunk, branch)]} as (lane, {branch} lane)): a "
                         "vehicle's lane would have no one number along its route")
        offsets[branch] = shifts.pop()
        path = (branch, *beyond.get(branch, ()))
        for a, b in itertools.pairwise(path):
            offsets[b] = offsets[branch]
            problem = _lane_goes_on(a, b, edges[a], connections)
            if problem:
                raise refuse(a, problem)
    trunk_ys = [lane[0][1] for lane in shapes[trunk]]
    x = max(p[0] for lane in shapes[trunk] for p in lane)
    split = Split(trunk=trunk, x=x, branches={b: tuple(sorted(branches[b])) for b in branches},
                  beyond=beyond)
    geometry, why = _straight_geometry(shapes, width, trunk_ys[0])
    return split, offsets, geometry, why.replace("the grid", "the lanes of the trunk")


def _lane_goes_on(a: str, b: str, lanes: int,
                  connections: dict[tuple[str, str], tuple[tuple[int, int], ...]]
                  ) -> str | None:
    """Why lanes ``0 .. lanes - 1`` of edge ``a`` do not each go on in the lane of the same
    number of edge ``b`` (the next on a route, same numbering); None when they do."""
    pairs = connections.get((a, b), ())
    for k in range(lanes):
        to = sorted(j for i, j in pairs if i == k)
        if not to:
            return (f"lane {k} of edge {a!r} has no connection onto {b!r} (a lane drop or a "
                    "dead end): an agent keeps its lane unless its action changes it, and "
                    "would stand at the lane's end for the rest of the episode")
        if k not in to:
            return (f"lane {k} of edge {a!r} goes on as lane {to[0]} of {b!r}: the lane "
                    "numbers would change along the route (a lane added or dropped on the "
                    "right), so one lane would be paid as another")
    return None


def check_route_lanes(network: Network, route: tuple[str, ...], path: Path,
                      line: int | None) -> None:
    """Refuse a population route on which a lane an agent may hold ends or changes its
    number from one edge to the next (``_lane_goes_on``); lanes are counted along the
    route, SUMO's lane 0 the rightmost of each edge.

    One lane end is accepted: the network's ``lane_end`` (an on-ramp's acceleration lane,
    the rightmost lanes ending while the others go on in the lanes of their scenario
    number, checked when the network is read). There an agent still in an ending lane
    when its front reaches the end crashes, in both simulators (``LaneEnd``)."""
    lanes = network.route_lanes(route)
    end = network.lane_end
    for a, b in itertools.pairwise(route):
        if end is not None and a == end.edge:
            break  # the drop and the chain after it were checked by _lane_end
        problem = _lane_goes_on(a, b, lanes, network.connections)
        if problem:
            raise ScenarioError(path, line, "population", f"route {' '.join(route)!r} of "
                                f"{network.net_file.name}: {problem}",
                                "end the route before that edge, or rebuild the network so "
                                "that each lane goes on in the lane of its number (a "
                                ".con.xml connection per lane)")
