"""Load and validate scenario XML files (and the SUMO files they name).

XML is parsed without entity expansion, DTD loading or network access; a document that
declares a DOCTYPE or an entity is refused before it is parsed at all.
"""

from __future__ import annotations

import functools
import itertools
import math
import re
from pathlib import Path
from typing import Any

from lxml import etree

from sumo_grid.scenario.errors import ScenarioError
from sumo_grid.scenario.model import (
    AgentSpec,
    Network,
    ObservationConfig,
    Population,
    RewardConfig,
    Scenario,
    Timing,
    Traffic,
    VehicleType,
    background_count,
)
from sumo_grid.scenario.shipped import (
    networks_dir,
    scenarios_dir,
    shipped_networks,
    shipped_scenarios,
)
from sumo_grid.sumo_home import sumo_xsd

SCENARIOS_DIR = scenarios_dir()
NETWORKS_DIR = networks_dir()
SCHEMA_PATH = Path(__file__).with_name("scenario.xsd")
SCHEMA_REMEDY = "make the file match sumo_grid/scenario/scenario.xsd (README: 'Writing a scenario')"
_FORBIDDEN = re.compile(rb"<!(DOCTYPE|ENTITY)", re.IGNORECASE)


def _parser() -> etree.XMLParser:
    return etree.XMLParser(
        resolve_entities=False, no_network=True, load_dtd=False, dtd_validation=False,
        huge_tree=False,
    )


@functools.cache
def _schema(path: Path) -> etree.XMLSchema:
    return etree.XMLSchema(etree.parse(str(path), _parser()))


def parse_xml(path: Path, schema: Path | None = None, what: str = "file") -> etree._ElementTree:
    """Parse ``path`` safely and validate it against ``schema``; raise ``ScenarioError``."""
    if not path.is_file():
        raise ScenarioError(path, None, None, f"{what} not found", "check the path and file name")
    data = path.read_bytes()
    bad = _FORBIDDEN.search(data)
    if bad:
        line = data.count(b"\n", 0, bad.start()) + 1
        raise ScenarioError(
            path, line, None, "DOCTYPE and ENTITY declarations are not allowed (never expanded)",
            "remove the <!DOCTYPE ...> block and write the values out",
        )
    try:
        tree = etree.ElementTree(etree.fromstring(data, _parser(), base_url=str(path)))
    except etree.XMLSyntaxError as err:
        line = err.lineno or None
        raise ScenarioError(path, line, None, f"malformed XML ({err.msg})",
                            "fix the XML syntax at that line") from None
    if schema is not None:
        xsd = _schema(schema)
        if not xsd.validate(tree):
            first = xsd.error_log[0]
            match = re.match(r"Element '([^']+)'", first.message)
            element = match.group(1) if match else None
            remedy = (SCHEMA_REMEDY if schema == SCHEMA_PATH
                      else f"make it valid against SUMO's {schema.name}")
            raise ScenarioError(path, first.line, element, first.message.rstrip("."), remedy)
    return tree


def resolve_scenario_path(name_or_path: str | Path) -> Path:
    """Find a scenario: an existing path, or the name of a shipped one (``scenarios/``)."""
    candidate = Path(name_or_path)
    if candidate.suffix == ".xml" or candidate.exists():
        return candidate.resolve()
    path = SCENARIOS_DIR / f"{name_or_path}.xml"
    if not path.exists():
        known = ", ".join(shipped_scenarios()) or "none"
        raise ScenarioError(path, None, None, f"no scenario named {name_or_path!r}",
                            f"use one of: {known}, or give a path to an .xml file")
    return path


def _inside(base: Path, ref: str, file: Path, elem: etree._Element, attr: str) -> Path:
    """Resolve ``ref`` relative to ``base`` and insist that it stays inside ``base``."""
    target = (base / ref).resolve()
    if base.resolve() not in target.parents:
        raise ScenarioError(file, elem.sourceline, elem.tag, f"{attr}={ref!r} points outside "
                            f"the scenario's folder", "copy the file next to the scenario and "
                            "name it by a relative path without '..'")
    if not target.is_file():
        raise ScenarioError(file, elem.sourceline, elem.tag, f"{attr}={ref!r}: file not found",
                            f"put the file at {target.name} beside the scenario or fix the name")
    return target


def _num(elem: etree._Element | None, attr: str, default: float, file: Path) -> float:
    if elem is None or elem.get(attr) is None:
        return default
    value = float(elem.get(attr))
    if not math.isfinite(value):
        raise ScenarioError(file, elem.sourceline, elem.tag, f"{attr}={elem.get(attr)!r} is "
                            "not a finite number", f"give {attr} a finite number")
    return value


def _bool(elem: etree._Element | None, attr: str, default: bool) -> bool:
    if elem is None or elem.get(attr) is None:
        return default
    return elem.get(attr) in ("true", "1")


def _edges(value: str | None) -> tuple[str, ...]:
    return tuple(value.split()) if value else ()


def load_network(net_file: Path) -> Network:
    """Read a ``.net.xml`` (validated against SUMO's XSD) into a ``Network``."""
    tree = parse_xml(net_file, sumo_xsd("net_file.xsd"), "network")
    edges: dict[str, int] = {}
    lengths: dict[str, float] = {}
    speeds: dict[str, float] = {}
    shapes: dict[str, list[list[tuple[float, float]]]] = {}
    for edge in tree.getroot().iter("edge"):
        if edge.get("function") == "internal":
            continue
        lanes = edge.findall("lane")
        if not lanes:
            raise ScenarioError(net_file, edge.sourceline, "edge", f"edge {edge.get('id')!r} "
                                "has no lanes", "rebuild the network with netconvert")
        edges[edge.get("id")] = len(lanes)
        lengths[edge.get("id")] = float(lanes[0].get("length"))
        speeds[edge.get("id")] = float(lanes[0].get("speed"))
        shapes[edge.get("id")] = [
            [tuple(map(float, p.split(","))) for p in lane.get("shape").split()]
            for lane in sorted(lanes, key=lambda ln: int(ln.get("index")))
        ]
    if not edges:
        raise ScenarioError(net_file, 1, "net", "the network has no edges",
                            "build it from plain XML with netconvert (see networks/build.py)")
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
    return Network(
        net_file=net_file, edges=edges, edge_lengths=lengths, lane_width=widths[0],
        left_lane_y=left_y, straight=not features, features=tuple(features),
        edge_speeds=speeds,
    )


def _route_edges(routes_file: Path) -> list[tuple[int, str]]:
    """(line, edge) for every edge a route file mentions, to check them against the net."""
    tree = parse_xml(routes_file, sumo_xsd("routes_file.xsd"), "route file")
    found = []
    for elem in tree.getroot().iter():
        if not isinstance(elem.tag, str):
            continue
        for attr in ("edges", "from", "to", "via"):
            for edge in _edges(elem.get(attr)):
                found.append((elem.sourceline, edge))
    return found


def _first_flow_type(routes_file: Path) -> str:
    """The vehicle type of the route file's first flow: what the t = 0 layout uses."""
    root = parse_xml(routes_file, sumo_xsd("routes_file.xsd"), "route file").getroot()
    flow = root.find("flow")
    if flow is None:
        raise ScenarioError(routes_file, root.sourceline, "routes", "the route file has no "
                            "<flow>; the background laid out at t = 0 takes the vehicle type "
                            "of the first flow", "add a <flow> with type= on the route")
    return flow.get("type", "DEFAULT_VEHTYPE")


def check_capacity(pop: Population, lanes: int, path: Path, line: int | None) -> None:
    """Refuse a population that cannot be placed even on an empty road.

    Each agent keeps ``spacing + length`` clear on both sides of its front, so it blocks at
    most twice that of its lane's spawn range; agents with a start lane go first (see
    ``envs.placement``). ``n`` agents fixed to one lane always fit when ``(n - 1) x 2 x
    clearance`` is below the range's width, and the others when ``(N - 1) x 2 x clearance``
    is below ``lanes x width`` (N: all agents).
    """
    clearance = pop.spacing + pop.vtype.length
    width = pop.spawn_max - pop.spawn_min
    fixed: dict[int, int] = {}
    for agent in pop.agents:
        if agent.start_lane is not None:
            fixed[agent.start_lane] = fixed.get(agent.start_lane, 0) + 1

    def fits(n: int, room: float, points: int) -> bool:
        return n <= points if width == 0 else n <= 1 or (n - 1) * 2 * clearance < room

    for lane, n in sorted(fixed.items()):
        if not fits(n, width, 1):
            raise ScenarioError(
                path, line, "population", f"{n} agents start in lane {lane}, which needs "
                f"({n} - 1) x 2 x (spacing {pop.spacing:g} + length {pop.vtype.length:g}) = "
                f"{(n - 1) * 2 * clearance:g} m of spawn range, but [{pop.spawn_min:g}, "
                f"{pop.spawn_max:g}] is {width:g} m wide",
                "widen the spawn range, lower spacing or spread the agents over more lanes")
    n = len(pop.agents)
    if sum(fixed.values()) < n and not fits(n, lanes * width, lanes):
            raise ScenarioError(
                path, line, "population", f"{n} agents need ({n} - 1) x 2 x (spacing "
                f"{pop.spacing:g} + length {pop.vtype.length:g}) = {(n - 1) * 2 * clearance:g}"
                f" m of spawn range, but {lanes} lanes x {width:g} m = {lanes * width:g} m",
                "widen the spawn range, lower spacing or use fewer agents")


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load, validate and type a scenario by name (``scenarios/NAME.xml``) or by path.

    Every problem raises ``ScenarioError`` naming the file, the line, the element and the fix.
    """
    path = resolve_scenario_path(name_or_path)
    root = parse_xml(path, SCHEMA_PATH, "scenario").getroot()
    base = path.parent

    def node(tag: str) -> etree._Element | None:
        return root.find(tag)

    def fail(elem: etree._Element, problem: str, remedy: str) -> ScenarioError:
        return ScenarioError(path, elem.sourceline, elem.tag, problem, remedy)

    # Network
    net_el = node("network")
    if (net_el.get("name") is None) == (net_el.get("file") is None):
        raise fail(net_el, "give exactly one of name= or file=",
                   "write name=\"4lane\" for a shipped network or file=\"my.net.xml\"")
    if net_el.get("name"):
        net_file = NETWORKS_DIR / f"{net_el.get('name')}.net.xml"
        if not net_file.is_file():
            known = ", ".join(shipped_networks()) or "none"
            raise fail(net_el, f"no shipped network named {net_el.get('name')!r}",
                       f"use one of: {known}, or file= for your own")
    else:
        net_file = _inside(base, net_el.get("file"), path, net_el, "file")
    network = load_network(net_file)

    # Timing
    t_el = node("timing")
    timing = Timing(
        step_length=_num(t_el, "step_length", 0.1, path),
        decision_period=_num(t_el, "decision_period", 1.0, path),
        duration=_num(t_el, "duration", 40.0, path),
        warmup=_num(t_el, "warmup", 60.0, path),
    )
    ratio = timing.decision_period / timing.step_length
    if abs(ratio - round(ratio)) > 1e-6:
        raise fail(t_el, f"decision_period {timing.decision_period} is not a whole number of "
                   f"steps of {timing.step_length}", "make decision_period a multiple of "
                   "step_length")
    if timing.duration < timing.decision_period:
        raise fail(t_el, "duration is shorter than one decision period",
                   "make duration at least decision_period")

    # Population
    p_el = node("population")
    route = _edges(p_el.get("route")) or ((next(iter(network.edges)),)
                                          if len(network.edges) == 1 else ())
    if not route:
        raise fail(p_el, "the network has several edges and no route is given",
                   "add route=\"edge1 edge2 ...\" to <population>")
    for edge in route:
        if edge not in network.edges:
            raise fail(p_el, f"route edge {edge!r} is not in {net_file.name}",
                       f"use edges of the network: {', '.join(network.edges)}")
    lanes = min(network.edges[e] for e in route)
    vt_el = p_el.find("vtype")
    agent_type = VehicleType(**{
        k: _num(vt_el, k, getattr(VehicleType, k), path)
        for k in ("length", "width", "accel", "decel", "max_speed")
    })

    def lane_attr(elem: etree._Element, attr: str) -> int | None:
        if elem.get(attr) is None:
            return None
        lane = int(elem.get(attr))
        if lane >= lanes:
            raise fail(elem, f"{attr}={lane} does not exist: the route has lanes 0..{lanes - 1} "
                       "(0 is the rightmost)", f"use a lane index below {lanes}")
        return lane

    agents: list[AgentSpec] = []
    for elem in p_el:
        if not isinstance(elem.tag, str) or elem.tag not in ("agent", "group"):
            continue
        pref_route = _edges(elem.get("preferred_route"))
        for edge in pref_route:
            if edge not in network.edges:
                raise fail(elem, f"preferred_route edge {edge!r} is not in {net_file.name}",
                           f"use edges of the network: {', '.join(network.edges)}")
        for _ in range(int(elem.get("count", 1))):
            agents.append(AgentSpec(
                name=f"agent_{len(agents)}", index=len(agents),
                preferred_lane=lane_attr(elem, "preferred_lane"),
                preferred_route=pref_route, start_lane=lane_attr(elem, "start_lane"),
            ))
    population = Population(
        agents=tuple(agents), route=route, vtype=agent_type,
        initial_speed=_num(p_el, "initial_speed", 25.0, path),
        spawn_min=_num(p_el, "spawn_min", 200.0, path),
        spawn_max=_num(p_el, "spawn_max", 600.0, path),
        spacing=_num(p_el, "spacing", 30.0, path),
    )
    first_len = network.edge_lengths[route[0]]
    if not population.spawn_min < population.spawn_max <= first_len:
        raise fail(p_el, f"spawn range [{population.spawn_min}, {population.spawn_max}] must "
                   f"be increasing and lie on the first route edge (length {first_len:.0f} m)",
                   "choose spawn_min < spawn_max <= the edge length")

    check_capacity(population, lanes, path, p_el.sourceline)

    # Traffic
    tr_el = node("traffic")
    if (tr_el.get("routes") is None) == (tr_el.get("density") is None):
        raise fail(tr_el, "give exactly one of routes= or density=",
                   "name a SUMO route file with flows, or a density in vehicles/km/lane")
    routes_file = None
    if tr_el.get("routes"):
        routes_file = _inside(base, tr_el.get("routes"), path, tr_el, "routes")
        for line, edge in _route_edges(routes_file):
            if edge not in network.edges:
                raise ScenarioError(routes_file, line, None, f"edge {edge!r} is not in "
                                    f"{net_file.name}", "use edges of the scenario's network")
    density = _num(tr_el, "density", 0.0, path) or None
    traffic_route = _edges(tr_el.get("route")) or route
    if tr_el.get("vehicles"):
        vehicles = int(tr_el.get("vehicles"))
    elif density is not None:
        vehicles = max(1, background_count(density, network, traffic_route))
    else:
        raise fail(tr_el, "routes= needs vehicles= (how many background vehicles are on the "
                   "road once warmed up; highway-env places that many)",
                   "add vehicles=\"N\", counted from a SUMO run of the route file")
    vtype = _first_flow_type(routes_file) if routes_file is not None else "background"
    traffic = Traffic(
        routes_file=routes_file, density=density,
        speed_min=_num(tr_el, "speed_min", 21.0, path),
        speed_max=_num(tr_el, "speed_max", 24.0, path),
        route=traffic_route, vehicles=vehicles, vtype=vtype,
    )
    if traffic.speed_min > traffic.speed_max:
        raise fail(tr_el, "speed_min is above speed_max", "swap them")

    # Reward
    r_el = node("reward")
    reward = RewardConfig(
        **{k: _num(r_el, k, getattr(RewardConfig, k), path) for k in
           ("high_speed", "collision", "lane_preference", "route_preference", "speed_min",
            "speed_max")},
        normalize=_bool(r_el, "normalize", False),
    )
    if reward.speed_min >= reward.speed_max:
        raise fail(r_el, "reward speed_min must be below speed_max", "fix the speed range")

    # Observation
    o_el = node("observation")
    ranges: dict[str, tuple[float, float]] = {}
    if o_el is not None:
        for r in o_el.findall("range"):
            lo, hi = _num(r, "min", 0, path), _num(r, "max", 0, path)
            if lo >= hi:
                raise fail(r, f"range of {r.get('feature')} has min >= max", "make min < max")
            ranges[r.get("feature")] = (lo, hi)
    features = tuple(o_el.get("features").split()) if o_el is not None and o_el.get(
        "features") else ObservationConfig.features
    observation = ObservationConfig(
        vehicles=int(o_el.get("vehicles", 5)) if o_el is not None else 5,
        features=features, ranges=ranges,
        perception=_num(o_el, "perception", 200.0, path),
        see_behind=_bool(o_el, "see_behind", False),
        normalize=_bool(o_el, "normalize", True), clip=_bool(o_el, "clip", True),
    )

    # Actions and fine-tuning
    a_el = node("actions")
    speeds: tuple[float, ...] = (20.0, 25.0, 30.0)
    if a_el is not None and a_el.get("target_speeds"):
        speeds = tuple(float(v) for v in a_el.get("target_speeds").split())
        if len(speeds) < 1 or any(b <= a for a, b in itertools.pairwise(speeds)) or not all(
                math.isfinite(v) and v >= 0 for v in speeds):
            raise fail(a_el, "target_speeds must be non-negative and strictly increasing",
                       "write e.g. target_speeds=\"20 25 30\"")
    f_el = node("finetune")
    held_out = lane_attr(f_el, "held_out_lane") if f_el is not None else None

    desc = node("description")
    return Scenario(
        name=root.get("name"), version=int(root.get("version")), path=path, network=network,
        timing=timing, traffic=traffic, population=population, reward=reward,
        observation=observation, target_speeds=speeds, held_out_lane=held_out,
        description=(desc.text or "").strip() if desc is not None else "",
    )


def describe(scenario: Scenario) -> dict[str, Any]:
    """A JSON-ready summary of a scenario, kept beside every run's results."""
    return {
        "name": scenario.name, "version": scenario.version, "path": scenario.path.name,
        "lanes": scenario.lanes, "agents": [
            {"name": a.name, "preferred_lane": a.preferred_lane,
             "preferred_route": list(a.preferred_route)} for a in scenario.population.agents],
        "duration": scenario.timing.duration, "decision_period": scenario.timing.decision_period,
        "held_out_lane": scenario.held_out_lane,
    }
