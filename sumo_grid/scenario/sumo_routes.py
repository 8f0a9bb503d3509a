"""SUMO route files a scenario's traffic names (``<traffic routes=...>``): checked
against the scenario's network before SUMO ever reads them.

Read with sumolib; the ids the environment reserves for its own types, routes and
vehicles (``RESERVED``) and for the agents' vehicles (``AGENT_PREFIX``) are refused in
them.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from sumo_grid.scenario.errors import ScenarioError
from sumo_grid.scenario.model import SUMO_MIN_GAP, Network
from sumo_grid.scenario.safe_xml import parse_xml
from sumo_grid.sumo_home import sumo_xsd

RESERVED = "sumo_grid"
"""Prefix of the ids the SUMO environment gives its own types, routes and vehicles."""
AGENT_PREFIX = "agent_"
"""Prefix of the agents' names; their SUMO vehicles are ``agent_N.<episode>``, so no route
file vehicle, flow (whose vehicles are ``<flow id>.N``) or trip may start with it."""
SUMO_TYPES = frozenset({"DEFAULT_VEHTYPE", "DEFAULT_PEDTYPE", "DEFAULT_BIKETYPE",
                        "DEFAULT_CONTAINERTYPE", "DEFAULT_TAXITYPE", "DEFAULT_RAILTYPE"})
"""Vehicle types every SUMO simulation defines."""
DEPART_LANE_WORDS = frozenset({"random", "free", "allowed", "best", "first", "random_free"})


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

    tree = parse_xml(routes_file, sumo_xsd("routes_file.xsd"), "route file",
                     "make it valid against SUMO's routes_file.xsd")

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
