"""Tools for scenario authors: check files without running them, list what ships, build
networks from plain XML.

``sumo-grid validate FILE...`` loads each scenario as a run would (schema, limits, the
network and route files it names) and says which simulators take it; ``sumo-grid list``
names the shipped scenarios and networks, one line each; ``sumo-grid build-networks``
runs SUMO's netconvert on the authored ``NAME.nod.xml``/``NAME.edg.xml`` sources.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sumo_grid.scenario import ScenarioError, load_network, load_scenario
from sumo_grid.scenario.network_build import build_sources
from sumo_grid.scenario.shipped import (
    networks_dir,
    scenarios_dir,
    shipped_networks,
    shipped_scenarios,
)


def validate(files: list[str]) -> int:
    """Load every scenario in ``files`` (paths or shipped names); print one ``ok`` line per
    good file on stdout and the loader's one-line error per bad one on stderr. Returns the
    exit status: 0 when every file loads, 2 otherwise (also for no file at all)."""
    from sumo_grid.envs import SIMULATORS

    if not files:
        print("error: validate needs one or more scenario files. Fix: sumo-grid validate "
              "my_road.xml", file=sys.stderr)
        return 2
    status = 0
    for name in files:
        try:
            scenario = load_scenario(name)
        except ScenarioError as err:
            print(f"error: {' '.join(str(err).split())}", file=sys.stderr)
            status = 2
            continue
        # Valid, but a simulator may not draw this road (the twin: straight lanes only).
        refusals = {name: sim.refusal(scenario) for name, sim in SIMULATORS.items()}
        takers = [name for name, why in refusals.items() if why is None]
        simulators = " and ".join(takers) or "no simulator"
        if len(takers) < len(refusals):
            simulators += (" only (" + "; ".join(f"{name}: {why}" for name, why
                                                 in refusals.items() if why) + ")")
        print(f"{name}: ok ({scenario.name}: {len(scenario.agent_names)} agents, "
              f"{scenario.lanes} lanes, {scenario.timing.duration:g} s; {simulators})")
    return status


def network_line(name: str) -> str:
    """One line about shipped network ``name``: lanes, edges, length, shape."""
    net = load_network(networks_dir() / f"{name}.net.xml")
    length = sum(net.edge_lengths.values())
    lanes = sorted(set(net.edges.values()))
    lane_text = f"{lanes[0]}" if len(lanes) == 1 else f"{lanes[0]}-{lanes[-1]}"
    shape = ("straight" if net.straight and net.split is None
             else f"splits at edge {net.split.trunk!r}" if net.split is not None
             else ", ".join(net.features))
    return (f"{lane_text} lanes, {len(net.edges)} edge(s), {length:.0f} m, {shape}")


def listing() -> str:
    """``sumo-grid list``: the shipped scenarios (with their descriptions) and networks."""
    rows = ["scenarios (scenario=NAME, or make_env(NAME)):"]
    names = shipped_scenarios()
    width = max(len(n) for n in [*names, *shipped_networks()])
    for name in names:
        scenario = load_scenario(name)
        about = scenario.description or f"{len(scenario.agent_names)} agents"
        rows.append(f"  {name:<{width}}  {about}")
    rows.append('networks (<network name="NAME"/> in a scenario):')
    rows.extend(f"  {name:<{width}}  {network_line(name)}" for name in shipped_networks())
    rows.append(f"files: {scenarios_dir()} and {networks_dir()}")
    return "\n".join(rows)


def build_networks(argv: list[str]) -> int:
    """``sumo-grid build-networks [NAME ...] [--dir DIR] [--out DIR]``: build
    ``NAME.net.xml`` from the plain-XML sources in DIR (default: the shipped networks)."""
    parser = argparse.ArgumentParser(
        prog="sumo-grid build-networks",
        description="Build NAME.net.xml from NAME.nod.xml and NAME.edg.xml (with NAME.con.xml "
                    "and NAME.netccfg where present) with SUMO's netconvert.")
    parser.add_argument("names", nargs="*", help="networks to build (default: every NAME.nod.xml"
                        " in DIR)")
    parser.add_argument("--dir", type=Path, default=None,
                        help="folder of the sources (default: the shipped networks)")
    parser.add_argument("--out", type=Path, default=None,
                        help="folder to write NAME.net.xml into (default: DIR)")
    args = parser.parse_args(argv)
    folder = args.dir or networks_dir()
    out = args.out or folder
    names = args.names or sorted(p.name[: -len(".nod.xml")] for p in folder.glob("*.nod.xml"))
    if not names:
        print(f"error: no NAME.nod.xml in {folder}. Fix: author NAME.nod.xml and NAME.edg.xml "
              "there, or pass --dir", file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    for name in names:
        try:
            built = build_sources(folder, name, out / f"{name}.net.xml")
        except ScenarioError as err:
            print(f"error: {' '.join(str(err).split())}", file=sys.stderr)
            return 2
        print(f"built {built}")
    return 0


__all__ = ["build_networks", "listing", "network_line", "validate"]
