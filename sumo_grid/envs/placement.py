"""Where vehicles start: the one placement rule both simulators follow.

A seeded reset lays the background out along the road at t = 0 (as highway-env does), then
puts every agent into a gap of that traffic. Both rules draw from generators the
environment seeds, so SUMO and the highway-env twin start from the same spots for the same
seed. The agent rule never loops: each agent takes ONE draw over the union of the free
stretches of its candidate lanes (a spot is free when it is ``spacing + length`` from the
front of every vehicle in that lane). Only when the traffic leaves no free stretch at all
are the background vehicles around a spot drawn among those free of agents removed; the
loader refuses populations that cannot fit even on an empty road
(``scenario.loader.check_capacity``), so that spot always exists. It also refuses what SUMO
would not insert at a free spot: a ``spacing`` below the background types' minGap (SUMO
keeps every vehicle's follower that far behind it) and agents wider than their lanes.
"""

from __future__ import annotations

from collections.abc import Hashable
from dataclasses import dataclass

import numpy as np

from sumo_grid.scenario.model import Scenario


@dataclass(frozen=True)
class Placed:
    """A background vehicle laid out at t = 0."""

    lane: int
    """Scenario lane (0 = rightmost)."""
    front: float
    """Front-bumper position (m) along the traffic route."""
    speed: float
    """Initial and desired speed (m/s)."""


def background_layout(scenario: Scenario, rng: np.random.Generator) -> list[Placed]:
    """``traffic.vehicles`` background vehicles along the traffic route, jittered evenly.

    Each vehicle picks a lane uniformly (by the lane's length where a lane ends on the
    route, ``Network.lane_extent``); the m vehicles of a lane sit one per m-th of the
    route, at most a quarter gap off centre (never closer than half a gap, so nobody starts
    inside another's IDM safety distance at 4lane's density), with desired speeds uniform in
    [speed_min, speed_max]. Sorted by position.
    """
    tr = scenario.traffic
    net = scenario.network
    lanes = net.route_lanes(tr.route)
    extents = [net.lane_extent(tr.route, k) for k in range(lanes)]
    if tr.vehicles <= 0:
        return []
    if len(set(extents)) == 1:
        choice = rng.integers(lanes, size=tr.vehicles)
    else:  # a lane that ends (an on-ramp's) takes vehicles by its length
        metres = np.array([b - a for a, b in extents])
        choice = rng.choice(lanes, size=tr.vehicles, p=metres / metres.sum())
    per_lane = np.bincount(choice, minlength=lanes)
    out = []
    for lane, m in enumerate(per_lane):
        if m == 0:
            continue
        start, end = extents[lane]
        gap = (end - start) / m
        fronts = start + gap * (np.arange(m) + 0.5) + rng.uniform(-0.25, 0.25, m) * gap
        speeds = rng.uniform(tr.speed_min, tr.speed_max, m)
        out += [Placed(lane, float(x), float(v)) for x, v in zip(fronts, speeds, strict=True)]
    out.sort(key=lambda p: p.front)
    return out


def _free(lo: float, hi: float, fronts: list[float], clearance: float
          ) -> list[tuple[float, float]]:
    """Stretches of [lo, hi] at least ``clearance`` from every position in ``fronts``.

    A window of zero width (``lo == hi``) is one point: free or not.
    """
    if lo == hi:
        return [(lo, hi)] if all(abs(lo - f) >= clearance for f in fronts) else []
    out, start = [], lo
    for f in sorted(fronts):
        a, b = f - clearance, f + clearance
        if a > start:
            out.append((start, min(a, hi)))
        start = max(start, b)
        if start >= hi:
            break
    if start < hi:
        out.append((start, hi))
    return [(a, b) for a, b in out if b > a]


def _draw(rng: np.random.Generator, stretches: dict[int, list[tuple[float, float]]],
          point: bool) -> tuple[int, float] | None:
    """One draw, uniform over the union of ``stretches`` (each point counts once when the
    window is a point); None when there is nothing to draw from."""
    items = [(lane, a, b) for lane, spans in stretches.items() for a, b in spans]
    weights = np.array([1.0 if point else b - a for _, a, b in items])
    if not items or weights.sum() <= 0:
        return None
    u = float(rng.uniform(0.0, weights.sum()))
    k = min(int(np.searchsorted(np.cumsum(weights), u, side="right")), len(items) - 1)
    lane, a, b = items[k]
    offset = u - (float(np.cumsum(weights)[k - 1]) if k else 0.0)
    return lane, a if point else min(a + offset, b)


def place_agents(scenario: Scenario, rng: np.random.Generator,
                 taken: dict[int, list[tuple[float, Hashable]]]
                 ) -> tuple[dict[str, tuple[int, float]], list[Hashable]]:
    """Spots (lane, front position) for every agent, and the background to remove.

    ``taken`` maps a scenario lane to (front position, handle) of the background vehicles
    on the first edge of the population's route. Agents with a ``start_lane`` go first,
    then the others (any lane), in index order; each takes one draw from ``rng``. The
    handles returned are the background vehicles that had to make room (empty unless the
    traffic left no free stretch for some agent).
    """
    pop = scenario.population
    clearance = pop.spacing + pop.vtype.length
    lo, hi = pop.spawn_min, pop.spawn_max
    point = lo == hi
    agents = sorted(pop.agents, key=lambda a: (a.start_lane is None, a.index))
    placed: dict[int, list[float]] = {k: [] for k in range(scenario.lanes)}
    spots: dict[str, tuple[int, float]] = {}
    cleared: list[Hashable] = []
    gone: set[tuple[int, int]] = set()  # (lane, index in taken[lane]) of cleared vehicles
    for agent in agents:
        lanes = [agent.start_lane] if agent.start_lane is not None else range(scenario.lanes)
        traffic = {k: [f for i, (f, _) in enumerate(taken.get(k, [])) if (k, i) not in gone]
                   for k in lanes}
        spot = _draw(rng, {k: _free(lo, hi, placed[k] + traffic[k], clearance) for k in lanes},
                     point)
        if spot is None:  # packed traffic: make room among the spots free of agents
            spot = _draw(rng, {k: _free(lo, hi, placed[k], clearance) for k in lanes}, point)
            if spot is None:  # the loader's capacity check rules this out
                raise RuntimeError(f"no room for {agent.name} even without traffic; "
                                   "scenario.loader.check_capacity should have refused it")
            lane, x = spot
            for i, (f, handle) in enumerate(taken.get(lane, [])):
                if (lane, i) not in gone and abs(f - x) < clearance:
                    gone.add((lane, i))
                    cleared.append(handle)
        lane, x = spot
        placed[lane].append(x)
        spots[agent.name] = (lane, x)
    return spots, cleared
