"""Load and validate scenario XML files (and the SUMO files they name).

XML is parsed without entity expansion, DTD loading or network access; a document that
declares a DOCTYPE or an entity is refused before it is parsed at all.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
from lxml import etree

from sumo_grid.scenario.errors import ScenarioError
from sumo_grid.scenario.model import (
    LIMITS,
    MAX_AGENTS,
    MAX_DENSITY,
    MAX_TARGET_SPEEDS,
    SUBSTEPS_REMEDY,
    SUMO_MIN_GAP,
    AgentSpec,
    LaneEnd,
    Network,
    ObservationConfig,
    Population,
    RewardConfig,
    Scenario,
    Split,
    Timing,
    Traffic,
    VehicleType,
    background_count,
    reward_span,
    spacing_problem,
    substeps_problem,
)
from sumo_grid.scenario.population import draw_labels, preference_key
from sumo_grid.scenario.shipped import (
    networks_dir,
    scenarios_dir,
    shipped_networks,
    shipped_scenarios,
)
from sumo_grid.scenario.spelling import suggestion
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
            problem = first.message.rstrip(".") + suggestion(first.message, schema)
            raise ScenarioError(path, first.line, element, problem, remedy)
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


# --- limits ------------------------------------------------------------------------------

RESERVED = "sumo_grid"
"""Prefix of the ids the SUMO environment gives its own types, routes and vehicles."""
AGENT_PREFIX = "agent_"
"""Prefix of the agents' names; their SUMO vehicles are ``agent_N.<episode>``, so no route
file vehicle, flow (whose vehicles are ``<flow id>.N``) or trip may start with it."""
SUMO_TYPES = frozenset({"DEFAULT_VEHTYPE", "DEFAULT_PEDTYPE", "DEFAULT_BIKETYPE",
                        "DEFAULT_CONTAINERTYPE", "DEFAULT_TAXITYPE", "DEFAULT_RAILTYPE"})
"""Vehicle types every SUMO simulation defines."""
DEPART_LANE_WORDS = frozenset({"random", "free", "allowed", "best", "first", "random_free"})


# --- reading attributes -------------------------------------------------------------------

def _default(cls: type, name: str) -> Any:
    """The default of dataclass field ``name``: the one place a scenario default lives."""
    f = next(f for f in dataclasses.fields(cls) if f.name == name)
    return f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default


class _Reader:
    """Typed, bounded attribute reads that fail with the file, line and element."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def fail(self, elem: etree._Element, problem: str, remedy: str) -> ScenarioError:
        """The error for ``elem`` of this file."""
        return ScenarioError(self.path, elem.sourceline, elem.tag, problem, remedy)

    def _bounded(self, elem: etree._Element, attr: str, value: float, key: str) -> float:
        lo, hi = LIMITS[key]
        if not math.isfinite(value):
            raise self.fail(elem, f"{attr}={elem.get(attr)!r} is not a finite number",
                            f"give {attr} a finite number in [{lo:g}, {hi:g}]")
        if not lo <= value <= hi:
            raise self.fail(elem, f"{attr}={elem.get(attr)!r} is outside [{lo:g}, {hi:g}]",
                            f"give {attr} a value in [{lo:g}, {hi:g}] (the documented limits, "
                            "sumo_grid/scenario/model.py LIMITS)")
        return value

    def num(self, elem: etree._Element | None, attr: str, default: float) -> float:
        """A float attribute within ``LIMITS``, or ``default`` when absent."""
        if elem is None or elem.get(attr) is None:
            return default
        return self._bounded(elem, attr, float(elem.get(attr)), f"{_tag(elem)}.{attr}")

    def count(self, elem: etree._Element | None, attr: str, default: int) -> int:
        """An integer attribute within ``LIMITS``, or ``default`` when absent."""
        if elem is None or elem.get(attr) is None:
            return default
        return int(self._bounded(elem, attr, xsd_integer(elem.get(attr)),
                                 f"{_tag(elem)}.{attr}"))

    @staticmethod
    def boolean(elem: etree._Element | None, attr: str, default: bool) -> bool:
        """An xs:boolean (XSD collapses whitespace: ``" true "`` is true)."""
        if elem is None or elem.get(attr) is None:
            return default
        return elem.get(attr).strip() in ("true", "1")

    def edges(self, elem: etree._Element, attr: str, network: Network,
              what: str) -> tuple[str, ...]:
        """A space-separated edge list: every edge in the network, none repeated."""
        edges = tuple(elem.get(attr, "").split())
        for edge in edges:
            if edge not in network.edges:
                raise self.fail(elem, f"{what} edge {edge!r} is not in {network.net_file.name}",
                                f"use edges of the network: {', '.join(network.edges)}")
        repeated = sorted({e for e in edges if edges.count(e) > 1})
        if repeated:
            raise self.fail(elem, f"{what} repeats edge(s) {', '.join(repeated)}: SUMO's "
                            "vehicles would leave where the twin drives the road twice",
                            "name every edge of the route once, in driving order")
        return edges

    def lane(self, elem: etree._Element | None, attr: str, lanes: int) -> int | None:
        """A lane index of the population's route (0 = rightmost), or None."""
        if elem is None or elem.get(attr) is None:
            return None
        lane = xsd_integer(elem.get(attr))
        if lane >= lanes:
            raise self.fail(elem, f"{attr}={lane} does not exist: the route has lanes "
                            f"0..{lanes - 1} (0 is the rightmost)",
                            f"use a lane index below {lanes}")
        return lane


def xsd_integer(text: str) -> int:
    """An XSD-validated integer attribute: the one parsing rule for lanes and counts (XSD
    collapses whitespace and allows a sign and leading zeros: ``" +02 "`` is 2)."""
    return int(text.strip())


def _tag(elem: etree._Element) -> str:
    return elem.tag if isinstance(elem.tag, str) else ""


# --- one reader per element ----------------------------------------------------------------

def _network(r: _Reader, el: etree._Element) -> Network:
    if (el.get("name") is None) == (el.get("file") is None):
        raise r.fail(el, "give exactly one of name= or file=",
                     "write name=\"4lane\" for a shipped network or file=\"my.net.xml\"")
    if el.get("name"):
        net_file = NETWORKS_DIR / f"{el.get('name')}.net.xml"
        if not net_file.is_file():
            known = ", ".join(shipped_networks()) or "none"
            raise r.fail(el, f"no shipped network named {el.get('name')!r}",
                         f"use one of: {known}, or file= for your own")
    else:
        net_file = _inside(r.path.parent, el.get("file"), r.path, el, "file")
    return load_network(net_file)


def _timing(r: _Reader, el: etree._Element) -> Timing:
    timing = Timing(**{f.name: r.num(el, f.name, f.default) for f in dataclasses.fields(Timing)})
    problem = substeps_problem(timing)
    if problem:
        raise r.fail(el, problem, SUBSTEPS_REMEDY)
    ratio = timing.decision_period / timing.step_length
    if abs(ratio - round(ratio)) > 1e-6:
        raise r.fail(el, f"decision_period {timing.decision_period} is not a whole number of "
                     f"steps of {timing.step_length}",
                     "make decision_period a multiple of step_length")
    if timing.duration < timing.decision_period:
        raise r.fail(el, "duration is shorter than one decision period",
                     "make duration at least decision_period")
    return timing


def _vtype(r: _Reader, el: etree._Element | None) -> VehicleType:
    return VehicleType(**{f.name: r.num(el, f.name, f.default)
                          for f in dataclasses.fields(VehicleType)})


def _agents(r: _Reader, el: etree._Element, network: Network, lanes: int,
            held_out: int | None) -> tuple[AgentSpec, ...]:
    agents: list[AgentSpec] = []
    pop_seed = r.count(el, "seed", 0)
    for ordinal, elem in enumerate(e for e in el if isinstance(e.tag, str)
                                   and e.tag in ("agent", "group")):
        count = r.count(elem, "count", 1)
        if len(agents) + count > MAX_AGENTS:
            raise r.fail(elem, f"the population would have more than {MAX_AGENTS} agents",
                         f"use at most {MAX_AGENTS} agents in all")
        # A group's own seed, else the population's with the group's place: two unseeded
        # groups draw independently, and the draw never depends on the episode.
        rng = np.random.default_rng(r.count(elem, "seed", 0) if elem.get("seed") is not None
                                    else (pop_seed, ordinal))
        lane_of = _drawn_lanes(r, elem, count, lanes, held_out, rng)
        route_of = _drawn_routes(r, elem, count, network, rng)
        start = r.lane(elem, "start_lane", lanes)
        for k in range(count):
            agents.append(AgentSpec(
                name=f"{AGENT_PREFIX}{len(agents)}", index=len(agents), preferred_lane=lane_of[k],
                preferred_route=route_of[k], start_lane=start))
    return tuple(agents)


def _preferred_route(r: _Reader, elem: etree._Element, network: Network
                     ) -> tuple[str, ...]:
    """An agent's ``preferred_route``: one branch of the network's split, or none."""
    preferred = r.edges(elem, "preferred_route", network, "preferred_route")
    if not preferred:
        return preferred
    split = network.split
    if split is None:
        raise r.fail(elem, f"preferred_route={elem.get('preferred_route')!r} on network "
                     f"{network.net_file.name}, which has no choice of route (every vehicle "
                     "drives the same edges)", "drop preferred_route, or use a network with "
                     "an off-ramp such as name=\"exit\"")
    if len(preferred) != 1 or preferred[0] not in split.branches:
        raise r.fail(elem, f"preferred_route={elem.get('preferred_route')!r} is not a branch "
                     f"of the split of {split.trunk!r}: a route preference names the edge a "
                     "vehicle takes after the split (the trunk is shared by every route)",
                     f"use one of: {', '.join(split.branches)}")
    return preferred


def _drawn_lanes(r: _Reader, elem: etree._Element, count: int, lanes: int,
                 held_out: int | None, rng: np.random.Generator) -> list[int | None]:
    """Each agent's preferred lane: the one stated, or drawn by ``lane_weights``."""
    if elem.get("preferred_lane") != "drawn":
        if elem.get("lane_weights") is not None:
            raise r.fail(elem, "lane_weights without preferred_lane=\"drawn\"",
                         "add preferred_lane=\"drawn\" or remove lane_weights")
        return [r.lane(elem, "preferred_lane", lanes)] * count
    text = elem.get("lane_weights")
    if text is None:  # uniform over the lanes fine-tuning does not keep for itself
        weights = [0.0 if k == held_out else 1.0 for k in range(lanes)]
    else:
        weights = [float(w) for w in text.split()]
        if len(weights) != lanes:
            raise r.fail(elem, f"lane_weights={text!r} has {len(weights)} weights for the "
                         f"route's {lanes} lanes", f"give one weight per lane, {lanes} in all "
                         "(the first is lane 0, the rightmost)")
        lo, hi = LIMITS["group.lane_weight"]
        if not all(math.isfinite(w) and lo <= w <= hi for w in weights):
            raise r.fail(elem, f"lane_weights={text!r}: a weight outside [{lo:g}, {hi:g}]",
                         "give non-negative finite weights")
        if held_out is not None and weights[held_out] > 0:
            raise r.fail(elem, f"lane_weights={text!r} gives the held-out lane {held_out} "
                         "weight: fine-tuning towards it would not be towards an unseen lane",
                         f"give lane {held_out} weight 0")
    if sum(weights) <= 0:
        raise r.fail(elem, f"lane_weights={text!r} sum to {sum(weights):g}" if text else
                     "no lane to draw from: the route's only lane is held out",
                     "give at least one lane a positive weight")
    return [int(k) for k in draw_labels(count, weights, rng)]


def _drawn_routes(r: _Reader, elem: etree._Element, count: int, network: Network,
                  rng: np.random.Generator) -> list[tuple[str, ...]]:
    """Each agent's preferred route: the one stated, or drawn by the ``<route>`` shares."""
    choices = elem.findall("route")
    stated = _preferred_route(r, elem, network)
    if not choices:
        return [stated] * count
    if stated:
        raise r.fail(elem, "both preferred_route= and <route> shares",
                     "state one route for all, or shares")
    # Each choice names its route as an agent does (preferred_route=), read the same way.
    routes = [_preferred_route(r, c, network) for c in choices]
    shares = [r.num(c, "share", 0.0) for c in choices]
    if len(set(routes)) != len(routes):
        raise r.fail(choices[0], "two <route> choices name the same route", "merge them")
    total = sum(shares)
    if total > 1 + 1e-9:
        raise r.fail(choices[-1], f"route shares sum to {total:g}, above 1",
                     "make the shares sum to at most 1 (the rest prefers no route)")
    weights = [*shares, max(0.0, 1.0 - total)]
    options = [*routes, ()]
    return [options[k] for k in draw_labels(count, weights, rng)]


def _population(r: _Reader, el: etree._Element, network: Network,
                finetune: etree._Element | None) -> Population:
    route = r.edges(el, "route", network, "route")
    if not route:
        if len(network.edges) > 1:
            raise r.fail(el, "the network has several edges and no route is given",
                         "add route=\"edge1 edge2 ...\" to <population>")
        route = (next(iter(network.edges)),)
    if network.split is not None and route[-1] != network.split.trunk:
        raise r.fail(el, f"route={el.get('route')!r} must end with {network.split.trunk!r}, "
                     "where the road divides: beyond it the lane a vehicle holds at the "
                     "split decides its route", f"end the route at {network.split.trunk!r}")
    lanes = network.route_lanes(route)
    vtype = _vtype(r, el.find("vtype"))
    held_out = r.lane(finetune, "held_out_lane", lanes)
    pop = Population(
        agents=_agents(r, el, network, lanes, held_out), route=route, vtype=vtype,
        **{k: r.num(el, k, _default(Population, k))
           for k in ("initial_speed", "spawn_min", "spawn_max", "spacing")})
    first = network.edge_lengths[route[0]]
    if not pop.spawn_min <= pop.spawn_max <= first:
        raise r.fail(el, f"spawn range [{pop.spawn_min:g}, {pop.spawn_max:g}] must be "
                     f"increasing and lie on the first route edge (length {first:.0f} m)",
                     "choose spawn_min <= spawn_max <= the edge length")
    driven = [*route, *(e for b in network.split.branches for e in network.split.path(b))
                       ] if network.split else route
    narrowest = min(network.lane_widths.get(e, network.lane_width) for e in driven)
    if vtype.width > narrowest:
        where = el.find("vtype") if el.find("vtype") is not None else el
        raise r.fail(where, f"width {vtype.width:g} m is wider than the {narrowest:g} m lanes "
                     f"of the agents' route in {network.net_file.name}: SUMO refuses to "
                     "insert such a vehicle", f"give the agents a width of at most "
                     f"{narrowest:g} m")
    limit = min(network.edge_speeds[e] for e in route)
    if pop.initial_speed > min(vtype.max_speed, limit):
        raise r.fail(el, f"initial_speed {pop.initial_speed:g} m/s is above the agents' "
                     f"max_speed {vtype.max_speed:g} or the route's speed limit {limit:g} m/s",
                     f"use an initial_speed of at most {min(vtype.max_speed, limit):g}")
    check_capacity(pop, lanes, r.path, el.sourceline)
    check_route_lanes(network, route, r.path, el.sourceline)
    return pop


def _traffic(r: _Reader, el: etree._Element, network: Network, pop: Population) -> Traffic:
    if (el.get("routes") is None) == (el.get("density") is None):
        raise r.fail(el, "give exactly one of routes= or density=",
                     "name a SUMO route file with flows, or a density in vehicles/km/lane")
    route = r.edges(el, "route", network, "traffic route") or pop.route
    if network.split is not None and route[-1] != network.split.trunk:
        raise r.fail(el, f"traffic route={el.get('route')!r} must end with "
                     f"{network.split.trunk!r}: the background laid out at t = 0 goes on by "
                     "the lane it holds at the split", f"end the route at "
                     f"{network.split.trunk!r}")
    routes_file, vtype, min_gap = None, "background", _default(Traffic, "min_gap")
    density = r.num(el, "density", 0.0) or None
    if el.get("routes"):
        routes_file = _inside(r.path.parent, el.get("routes"), r.path, el, "routes")
        vtype, min_gap = check_route_file(routes_file, network)
    if el.get("vehicles") is not None:
        vehicles = r.count(el, "vehicles", 0)
    elif density is not None:
        vehicles = max(1, background_count(density, network, route))
    else:
        raise r.fail(el, "routes= needs vehicles= (how many background vehicles are on the "
                     "road once warmed up; both simulators lay out that many at t = 0)",
                     "add vehicles=\"N\", counted from a SUMO run of the route file")
    room = background_count(MAX_DENSITY, network, route)
    if vehicles > room:
        raise r.fail(el, f"vehicles={vehicles} do not fit on the {network.route_length(route):g}"
                     f" m x {network.route_lanes(route)} lanes of the traffic route (at most "
                     f"{room}, {MAX_DENSITY:g} per km and lane)", f"use at most {room}")
    traffic = Traffic(routes_file=routes_file, density=density, route=route, vehicles=vehicles,
                      vtype=vtype, min_gap=min_gap,
                      lane_changes=el.get("lane_changes", _default(Traffic, "lane_changes")),
                      speed_min=r.num(el, "speed_min", _default(Traffic, "speed_min")),
                      speed_max=r.num(el, "speed_max", _default(Traffic, "speed_max")))
    if traffic.speed_min > traffic.speed_max:
        raise r.fail(el, "speed_min is above speed_max", "swap them")
    return traffic


def _reward(r: _Reader, el: etree._Element | None) -> RewardConfig:
    reward = RewardConfig(**{
        f.name: (r.boolean(el, f.name, f.default) if f.name == "normalize"
                 else r.num(el, f.name, f.default)) for f in dataclasses.fields(RewardConfig)})
    where = el if el is not None else etree.Element("reward")
    if reward.speed_min >= reward.speed_max:
        raise r.fail(where, "reward speed_min must be below speed_max", "fix the speed range")
    lo, hi = reward_span(reward)
    if reward.normalize and hi <= lo:
        raise r.fail(where, f"normalize=\"true\" maps the reward's span (a crash step .. every "
                     f"component at its best) = [{lo:g}, {hi:g}] onto [0, 1], an empty range",
                     "give the coefficients a positive span or set normalize=\"false\"")
    return reward


def _headway_features(r: _Reader, el: etree._Element | None, reward: RewardConfig,
                      observation: ObservationConfig) -> None:
    """A nonzero headway coefficient needs the observation features its headway is read
    from (``envs.common.HeadwayReader``)."""
    needed = ("presence", "x", "y", "vx")
    missing = [f for f in needed if f not in observation.features]
    if reward.headway and missing:
        raise r.fail(el, f"headway={el.get('headway')!r} is read from the observation's "
                     f"{', '.join(needed)}, but its features lack {', '.join(missing)}",
                     "add them to <observation features=...> or set headway=\"0\"")


def _observation(r: _Reader, el: etree._Element | None) -> ObservationConfig:
    if el is None:
        return ObservationConfig()
    ranges: dict[str, tuple[float, float]] = {}
    for rng in el.findall("range"):
        lo, hi = r.num(rng, "min", 0.0), r.num(rng, "max", 0.0)
        if lo >= hi:
            raise r.fail(rng, f"range of {rng.get('feature')} has min >= max", "make min < max")
        if rng.get("feature") in ranges:
            raise r.fail(rng, f"a second range for {rng.get('feature')}", "keep one")
        ranges[rng.get("feature")] = (lo, hi)
    features = tuple(el.get("features").split()) if el.get("features") else _default(
        ObservationConfig, "features")
    if len(set(features)) != len(features):
        raise r.fail(el, f"features={el.get('features')!r} names a feature twice",
                     "name each feature once")
    return ObservationConfig(
        vehicles=r.count(el, "vehicles", _default(ObservationConfig, "vehicles")),
        features=features, ranges=ranges,
        perception=r.num(el, "perception", _default(ObservationConfig, "perception")),
        **{k: r.boolean(el, k, _default(ObservationConfig, k))
           for k in ("see_behind", "normalize", "clip")})


def _target_speeds(r: _Reader, el: etree._Element | None, vtype: VehicleType
                   ) -> tuple[float, ...]:
    if el is None or el.get("target_speeds") is None:
        return _default(Scenario, "target_speeds")
    text = el.get("target_speeds")
    speeds = tuple(float(v) for v in text.split())
    lo, hi = LIMITS["actions.target_speeds"]
    if not speeds or len(speeds) > MAX_TARGET_SPEEDS:
        raise r.fail(el, f"target_speeds={text!r} has {len(speeds)} speeds",
                     f"give 1 to {MAX_TARGET_SPEEDS} speeds, e.g. target_speeds=\"20 25 30\"")
    if any(b <= a for a, b in itertools.pairwise(speeds)) or not all(
            math.isfinite(v) and lo <= v <= min(hi, vtype.max_speed) for v in speeds):
        raise r.fail(el, f"target_speeds={text!r} must be strictly increasing, in [{lo:g}, "
                     f"max_speed {vtype.max_speed:g}] m/s", "write e.g. target_speeds=\"20 25 30\"")
    return speeds


def _held_out(r: _Reader, el: etree._Element | None, pop: Population, lanes: int
              ) -> int | None:
    held_out = r.lane(el, "held_out_lane", lanes)
    if held_out is not None and any(a.preferred_lane == held_out for a in pop.agents):
        who = [a.name for a in pop.agents if a.preferred_lane == held_out]
        raise r.fail(el, f"held_out_lane={held_out} is the preferred lane of {', '.join(who)}: "
                     "fine-tuning towards it would not be towards an unseen lane",
                     "hold out a lane no agent prefers")
    return held_out


def check_route_file(routes_file: Path, network: Network) -> tuple[str, float]:
    """Check a SUMO route file against the network; return the layout's vehicle type and
    the largest minGap (m) of the file's vehicle types (SUMO's 2.5 m where none is stated).

    Read with sumolib (vehicle types, routes, flows, vehicles and trips); lines come from
    the XSD-validated tree. Refused: edges outside the network or repeated in a route, a
    flow/vehicle naming an undefined route or type, a numeric ``departLane`` beyond its
    first edge, ids that clash with the environment's own (prefix ``sumo_grid``) or with
    the agents' vehicles (a vehicle, flow or trip id starting ``agent_``), a flow that ends
    before it begins, and a file without a flow (the background laid out at t = 0 takes the
    first flow's type).
    """
    import sumolib

    tree = parse_xml(routes_file, sumo_xsd("routes_file.xsd"), "route file")

    def fail(kind: str, ident: str | None, problem: str, remedy: str) -> ScenarioError:
        hits = tree.getroot().xpath(f"//{kind}[@id=$i]", i=ident) if ident else []
        line = hits[0].sourceline if hits else None
        return ScenarioError(routes_file, line, kind, problem, remedy)

    kinds = ["vType", "vTypeDistribution", "route", "routeDistribution", "flow", "vehicle",
             "trip"]
    found: dict[str, list[Any]] = {k: [] for k in kinds}
    for elem in sumolib.xml.parse(str(routes_file), kinds, heterogeneous=True):
        found[elem.name].append(elem)
    types = {t.id for t in found["vType"] + found["vTypeDistribution"]} | SUMO_TYPES
    routes: dict[str, tuple[str, ...]] = {}
    for route in found["route"]:
        routes[route.id] = tuple(route.edges.split())
    for kind in kinds:
        for elem in found[kind]:
            ident = getattr(elem, "id", None)
            if ident and ident.startswith(RESERVED):
                raise fail(kind, ident, f"id {ident!r} starts with {RESERVED!r}, which the "
                           "environment reserves for its own types, routes and vehicles",
                           "rename it")
            if ident and kind in ("flow", "vehicle", "trip") and ident.startswith(AGENT_PREFIX):
                raise fail(kind, ident, f"id {ident!r} starts with {AGENT_PREFIX!r}: the "
                           "agents' vehicles are agent_N.<episode>, and SUMO stops the "
                           "episode at a second vehicle of the same id",
                           f"rename the {kind} so that its id does not start with "
                           f"{AGENT_PREFIX!r}")
    for flow in found["flow"]:
        begin, end = _seconds(flow, "begin", 0.0), _seconds(flow, "end", None)
        if begin is not None and end is not None and end < begin:
            raise fail("flow", flow.id, f"flow {flow.id!r} ends at {end:g} before it begins "
                       f"at {begin:g} s", "give end a time after begin (or drop end)")
    for route_id, edges in routes.items():
        for edge in edges:
            if edge not in network.edges:
                raise fail("route", route_id, f"edge {edge!r} is not in "
                           f"{network.net_file.name}", "use edges of the scenario's network")
        if len(set(edges)) != len(edges):
            raise fail("route", route_id, f"route {route_id!r} repeats an edge",
                       "name every edge once, in driving order")
    for kind in ("flow", "vehicle", "trip"):
        for elem in found[kind]:
            ident = elem.id
            nested = elem.route[0].edges.split() if elem.hasChild("route") else None
            if nested is not None:
                edges = tuple(nested)
            elif elem.hasAttribute("route"):
                if elem.route not in routes:
                    raise fail(kind, ident, f"{kind} {ident!r} uses route {elem.route!r}, "
                               "which the file does not define",
                               f"define <route id=\"{elem.route}\" edges=\"...\"/> first")
                edges = routes[elem.route]
            else:
                edges = tuple(e for a in ("from", "to") if elem.hasAttribute(a)
                              for e in [getattr(elem, a)])
            for edge in edges:
                if edge not in network.edges:
                    raise fail(kind, ident, f"edge {edge!r} of {kind} {ident!r} is not in "
                               f"{network.net_file.name}", "use edges of the scenario's network")
            if len(set(edges)) != len(edges):
                raise fail(kind, ident, f"the route of {kind} {ident!r} repeats an edge",
                           "name every edge once, in driving order")
            vtype = elem.type if elem.hasAttribute("type") else "DEFAULT_VEHTYPE"
            if vtype not in types:
                raise fail(kind, ident, f"{kind} {ident!r} has type {vtype!r}, which the file "
                           "does not define", f"define <vType id=\"{vtype}\" .../> first")
            lane = elem.departLane if elem.hasAttribute("departLane") else "first"
            if lane not in DEPART_LANE_WORDS and edges:
                lanes = network.edges[edges[0]]
                if not lane.isdigit() or int(lane) >= lanes:
                    raise fail(kind, ident, f"departLane={lane!r} of {kind} {ident!r}: edge "
                               f"{edges[0]!r} has lanes 0..{lanes - 1}",
                               f"use a lane below {lanes} or one of "
                               f"{', '.join(sorted(DEPART_LANE_WORDS))}")
    if not found["flow"]:
        raise ScenarioError(routes_file, tree.getroot().sourceline, "routes", "the route file "
                            "has no <flow>; the background laid out at t = 0 takes the vehicle"
                            " type of the first flow", "add a <flow> with type= and a route")
    first = found["flow"][0]
    gaps = [float(t.minGap) if t.hasAttribute("minGap") else SUMO_MIN_GAP
            for t in found["vType"]]
    if not gaps or any(not e.hasAttribute("type") or e.type in SUMO_TYPES
                       for k in ("flow", "vehicle", "trip") for e in found[k]):
        gaps.append(SUMO_MIN_GAP)  # a vehicle of SUMO's default type
    return first.type if first.hasAttribute("type") else "DEFAULT_VEHTYPE", max(gaps)


def _seconds(elem: Any, attr: str, default: float | None) -> float | None:
    """A SUMO time attribute in seconds (plain or ``h:m:s``); ``default`` when absent, None
    when SUMO's own reading is needed (a form we do not parse)."""
    if not elem.hasAttribute(attr):
        return default
    text = getattr(elem, attr).strip()
    try:
        parts = [float(p) for p in text.split(":")]
    except ValueError:
        return None
    return sum(v * 60.0 ** k for k, v in enumerate(reversed(parts)))


def check_capacity(pop: Population, lanes: int, path: Path, line: int | None) -> None:
    """Refuse a population that cannot be placed even on an empty road.

    Each agent keeps ``spacing + length`` clear on both sides of its front, so it blocks at
    most twice that of its lane's spawn range; agents with a start lane go first (see
    ``envs.placement``). ``n`` agents fixed to one lane always fit when ``(n - 1) x 2 x
    clearance`` is below the range's width, and the others when ``(N - 1) x 2 x clearance``
    is below ``lanes x width`` (N: all agents; a range of width 0 holds one agent a lane).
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

    Every problem raises ``ScenarioError`` naming the file, the line, the element and the
    fix; defaults are the dataclasses' (``scenario.model``), limits are ``LIMITS``.
    """
    path = resolve_scenario_path(name_or_path)
    root = parse_xml(path, SCHEMA_PATH, "scenario").getroot()
    r = _Reader(path)
    network = _network(r, root.find("network"))
    timing = _timing(r, root.find("timing"))
    population = _population(r, root.find("population"), network, root.find("finetune"))
    lanes = network.route_lanes(population.route)
    traffic = _traffic(r, root.find("traffic"), network, population)
    problem = spacing_problem(population.spacing, traffic.min_gap)
    if problem:
        raise r.fail(root.find("population"), problem,
                     f"use spacing of at least {traffic.min_gap:g} m, or a smaller minGap in "
                     "the route file's vehicle types")
    reward = _reward(r, root.find("reward"))
    observation = _observation(r, root.find("observation"))
    _headway_features(r, root.find("reward"), reward, observation)
    desc = root.find("description")
    return Scenario(
        name=root.get("name"), version=int(root.get("version")), path=path, network=network,
        timing=timing, traffic=traffic, population=population,
        reward=reward, observation=observation,
        target_speeds=_target_speeds(r, root.find("actions"), population.vtype),
        held_out_lane=_held_out(r, root.find("finetune"), population, lanes),
        description=(desc.text or "").strip() if desc is not None else "",
        lines={el.tag: el.sourceline for el in root if isinstance(el.tag, str)},
    )


def load_network(net_file: Path) -> Network:
    """Read a ``.net.xml`` (validated against SUMO's XSD) into a ``Network``."""
    tree = parse_xml(net_file, sumo_xsd("net_file.xsd"), "network")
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


def describe(scenario: Scenario) -> dict[str, Any]:
    """A JSON-ready summary of a scenario, kept beside every run's results."""
    return {
        "name": scenario.name, "version": scenario.version, "path": scenario.path.name,
        "lanes": scenario.lanes, "agents": [
            {"name": a.name, "preferred_lane": a.preferred_lane,
             "preferred_route": list(a.preferred_route), "start_lane": a.start_lane,
             "preference": preference_key(a)} for a in scenario.population.agents],
        "duration": scenario.timing.duration, "decision_period": scenario.timing.decision_period,
        "held_out_lane": scenario.held_out_lane,
    }
