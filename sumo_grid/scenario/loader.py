"""A scenario file read into a ``Scenario``: one reader per element of the format
(``scenario.xsd``), each checking what the schema cannot (cross-element rules, the
capacity of the spawn range, the route against the network), and the summary kept with
every run (``describe``).

The file is parsed by ``safe_xml``; the network it names is read by ``sumo_network``, a
route file by ``sumo_routes``; attributes are read through ``attributes``.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from pathlib import Path
from typing import Any

import numpy as np
from lxml import etree

from sumo_grid.scenario.attributes import AttributeReader, field_default
from sumo_grid.scenario.errors import ScenarioError
from sumo_grid.scenario.model import (
    LIMITS,
    MAX_AGENTS,
    MAX_DENSITY,
    MAX_TARGET_SPEEDS,
    SUBSTEPS_REMEDY,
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
    reward_span,
    spacing_problem,
    substeps_problem,
)
from sumo_grid.scenario.population import draw_labels, preference_key
from sumo_grid.scenario.safe_xml import parse_xml
from sumo_grid.scenario.shipped import (
    networks_dir,
    scenarios_dir,
    shipped_networks,
    shipped_scenarios,
)
from sumo_grid.scenario.sumo_network import check_route_lanes, load_network
from sumo_grid.scenario.sumo_routes import AGENT_PREFIX, check_route_file

SCENARIOS_DIR = scenarios_dir()
NETWORKS_DIR = networks_dir()
SCHEMA_PATH = Path(__file__).with_name("scenario.xsd")
SCHEMA_REMEDY = "make the file match sumo_grid/scenario/scenario.xsd (README: 'Writing a scenario')"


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


# --- one reader per element ----------------------------------------------------------------

def _network(r: AttributeReader, el: etree._Element) -> Network:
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


def _timing(r: AttributeReader, el: etree._Element) -> Timing:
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


def _vtype(r: AttributeReader, el: etree._Element | None) -> VehicleType:
    return VehicleType(**{f.name: r.num(el, f.name, f.default)
                          for f in dataclasses.fields(VehicleType)})


def _agents(r: AttributeReader, el: etree._Element, network: Network, lanes: int,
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


def _preferred_route(r: AttributeReader, elem: etree._Element, network: Network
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


def _drawn_lanes(r: AttributeReader, elem: etree._Element, count: int, lanes: int,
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


def _drawn_routes(r: AttributeReader, elem: etree._Element, count: int, network: Network,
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


def _population(r: AttributeReader, el: etree._Element, network: Network,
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
        **{k: r.num(el, k, field_default(Population, k))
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


def _traffic(r: AttributeReader, el: etree._Element, network: Network, pop: Population) -> Traffic:
    if (el.get("routes") is None) == (el.get("density") is None):
        raise r.fail(el, "give exactly one of routes= or density=",
                     "name a SUMO route file with flows, or a density in vehicles/km/lane")
    route = r.edges(el, "route", network, "traffic route") or pop.route
    if network.split is not None and route[-1] != network.split.trunk:
        raise r.fail(el, f"traffic route={el.get('route')!r} must end with "
                     f"{network.split.trunk!r}: the background laid out at t = 0 goes on by "
                     "the lane it holds at the split", f"end the route at "
                     f"{network.split.trunk!r}")
    routes_file, vtype, min_gap = None, "background", field_default(Traffic, "min_gap")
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
                      lane_changes=el.get("lane_changes", field_default(Traffic, "lane_changes")),
                      speed_min=r.num(el, "speed_min", field_default(Traffic, "speed_min")),
                      speed_max=r.num(el, "speed_max", field_default(Traffic, "speed_max")))
    if traffic.speed_min > traffic.speed_max:
        raise r.fail(el, "speed_min is above speed_max", "swap them")
    return traffic


def _reward(r: AttributeReader, el: etree._Element | None) -> RewardConfig:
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


def _headway_features(r: AttributeReader, el: etree._Element | None, reward: RewardConfig,
                      observation: ObservationConfig) -> None:
    """A nonzero headway coefficient needs the observation features its headway is read
    from (``envs.common.HeadwayReader``)."""
    needed = ("presence", "x", "y", "vx")
    missing = [f for f in needed if f not in observation.features]
    if reward.headway and missing:
        raise r.fail(el, f"headway={el.get('headway')!r} is read from the observation's "
                     f"{', '.join(needed)}, but its features lack {', '.join(missing)}",
                     "add them to <observation features=...> or set headway=\"0\"")


def _observation(r: AttributeReader, el: etree._Element | None) -> ObservationConfig:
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
    features = tuple(el.get("features").split()) if el.get("features") else field_default(
        ObservationConfig, "features")
    if len(set(features)) != len(features):
        raise r.fail(el, f"features={el.get('features')!r} names a feature twice",
                     "name each feature once")
    return ObservationConfig(
        vehicles=r.count(el, "vehicles", field_default(ObservationConfig, "vehicles")),
        features=features, ranges=ranges,
        perception=r.num(el, "perception", field_default(ObservationConfig, "perception")),
        **{k: r.boolean(el, k, field_default(ObservationConfig, k))
           for k in ("see_behind", "normalize", "clip")})


def _target_speeds(r: AttributeReader, el: etree._Element | None, vtype: VehicleType
                   ) -> tuple[float, ...]:
    if el is None or el.get("target_speeds") is None:
        return field_default(Scenario, "target_speeds")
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


def _held_out(r: AttributeReader, el: etree._Element | None, pop: Population, lanes: int
              ) -> int | None:
    held_out = r.lane(el, "held_out_lane", lanes)
    if held_out is not None and any(a.preferred_lane == held_out for a in pop.agents):
        who = [a.name for a in pop.agents if a.preferred_lane == held_out]
        raise r.fail(el, f"held_out_lane={held_out} is the preferred lane of {', '.join(who)}: "
                     "fine-tuning towards it would not be towards an unseen lane",
                     "hold out a lane no agent prefers")
    return held_out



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
    root = parse_xml(path, SCHEMA_PATH, "scenario", SCHEMA_REMEDY).getroot()
    r = AttributeReader(path)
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
