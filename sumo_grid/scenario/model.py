"""Typed scenario: what a scenario XML file says, after validation.

Lane indices are SUMO's throughout: 0 is the rightmost lane, counting to the driver's left.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sumo_grid.scenario.lane_changes import DEFAULT as DEFAULT_LANE_CHANGES
from sumo_grid.scenario.lane_changes import profile as lane_change_profile

# highway-env's Kinematics defaults (highway_env/envs/common/observation.py: x within
# 5 MAX_SPEED, v within 2 MAX_SPEED; Vehicle.MAX_SPEED 40 m/s, lane width 4 m).
DEFAULT_FEATURE_RANGES: dict[str, tuple[float, float]] = {
    "x": (-200.0, 200.0),
    "vx": (-80.0, 80.0),
    "vy": (-80.0, 80.0),
}


MAX_AGENTS = 1000
"""Controlled vehicles per scenario at most."""
MAX_DENSITY = 100.0
"""Background vehicles per km and lane beyond which the road is a standing queue (5 m cars
with 5 m gaps fill 100 per km)."""


LIMITS: dict[str, tuple[float, float]] = {
    "timing.step_length": (0.001, 1.0),  # SUMO's smallest step is 1 ms
    "timing.decision_period": (0.001, 60.0),
    "timing.duration": (0.001, 3600.0),
    "timing.warmup": (0.0, 3600.0),
    # decision_period / step_length: the twin simulates each substep in Python (about 3 ms
    # with 4lane's 64 vehicles), so 1000 keep a decision within seconds; the default is 10.
    "timing.substeps": (1, 1000),
    "traffic.density": (0.0, MAX_DENSITY),
    "traffic.speed_min": (0.0, 70.0),
    "traffic.speed_max": (0.0, 70.0),
    "traffic.vehicles": (1, 100_000),
    "vtype.length": (0.5, 30.0),
    "vtype.width": (0.5, 5.0),
    "vtype.accel": (0.1, 20.0),
    "vtype.decel": (0.1, 20.0),
    "vtype.max_speed": (1.0, 100.0),
    "population.initial_speed": (0.0, 100.0),
    "population.spawn_min": (0.0, 1e6),
    "population.spawn_max": (0.0, 1e6),
    "population.spacing": (0.0, 1000.0),
    "group.count": (1, MAX_AGENTS),
    "population.seed": (0, 2**32 - 1),
    "group.seed": (0, 2**32 - 1),
    "group.lane_weight": (0.0, 1e6),
    "route.share": (0.0, 1.0),
    # reward.<component>: each component's coefficient range, from REWARD_TABLE (below).
    "reward.min_headway": (0.01, 100.0),
    "reward.speed_min": (0.0, 100.0),
    "reward.speed_max": (0.0, 100.0),
    "observation.vehicles": (1, 100),
    "observation.perception": (1.0, 2000.0),
    "range.min": (-1e5, 1e5),
    "range.max": (-1e5, 1e5),
    "actions.target_speeds": (0.0, 100.0),
}
"""Accepted range of every numeric attribute (``element.attribute``: (min, max)), enforced
at load. Generous for real use (1000 agents, 100 vehicles/km/lane, an hour per episode),
but a value beyond it would hang a reset or exhaust memory."""
MAX_TARGET_SPEEDS = 10
"""Rungs of the speed ladder at most."""
DENSITY_MIN_GAP = 5.0
"""minGap (m) of the background type that ``density=`` traffic generates (``envs.sumo``)."""
SUMO_MIN_GAP = 2.5
"""SUMO's minGap (m) of a vehicle type that states none."""


def spacing_problem(spacing: float, min_gap: float) -> str | None:
    """Why agents kept ``spacing`` m from the background cannot all be inserted in SUMO,
    which inserts no vehicle closer than its follower's minGap; None when they can."""
    if spacing >= min_gap:
        return None
    return (f"spacing {spacing:g} m is below minGap {min_gap:g} m of the background's "
            "vehicle types: SUMO inserts no vehicle closer to its follower than the "
            "follower's minGap, so an agent placed in such a gap would be refused")


def substeps_problem(timing: Timing) -> str | None:
    """Why ``timing`` has too many substeps per decision (``LIMITS["timing.substeps"]``),
    or None when it is within the bound."""
    hi = LIMITS["timing.substeps"][1]
    n = timing.decision_period / timing.step_length
    if n <= hi + 1e-6:
        return None
    return (f"decision_period {timing.decision_period:g} s / step_length "
            f"{timing.step_length:g} s = {n:.0f} substeps per decision, at most {hi:g} "
            "(sumo_grid/scenario/model.py LIMITS: the twin simulates every substep)")


SUBSTEPS_REMEDY = "raise step_length or shorten decision_period"


def check_limit(key: str, value: float) -> float:
    """``value`` if it lies within ``LIMITS[key]``; ``ValueError`` naming the range if not."""
    lo, hi = LIMITS[key]
    if not (math.isfinite(value) and lo <= value <= hi):
        raise ValueError(f"{key.split('.')[-1]}={value!r} is outside [{lo:g}, {hi:g}] "
                         "(sumo_grid/scenario/model.py LIMITS)")
    return value


@dataclass(frozen=True)
class Split:
    """Where the road divides into a choice of routes (``networks/exit``: the off-ramp).

    The lane a vehicle holds when its front reaches ``x`` decides its branch: the network's
    lane connections lead each trunk lane onto exactly one branch.
    """

    trunk: str
    """The edge that divides."""
    x: float
    """SUMO x of the split: where the trunk's lanes end and the branches' begin."""
    branches: dict[str, tuple[int, ...]]
    """Branch edge -> the trunk lanes (0 = rightmost) that lead onto it."""
    beyond: dict[str, tuple[str, ...]] = field(default_factory=dict)
    """Branch edge -> the edges a branch goes on through, in driving order (a ramp of two
    edges: its second); absent: the branch ends the route."""

    def path(self, branch: str) -> tuple[str, ...]:
        """The edges from the split to the end of ``branch``'s route, ``branch`` first."""
        return (branch, *self.beyond.get(branch, ()))

    def route_of(self, edge: str) -> str:
        """The branch whose path ``edge`` is on; "" on the trunk or before it."""
        return next((b for b in self.branches if edge in self.path(b)), "")

    def branch_of(self, lane: int) -> str:
        """The branch that trunk lane ``lane`` leads onto."""
        for edge, lanes in self.branches.items():
            if lane in lanes:
                return edge
        raise ValueError(f"trunk lane {lane} leads onto no branch of {self.trunk}")


@dataclass(frozen=True)
class LaneEnd:
    """Where the rightmost lanes of an edge end on a route (``networks/merge``: the on-ramp's
    acceleration lane), the other lanes going on in the lanes of the same scenario number.

    A vehicle still in an ending lane (by its target lane, which SUMO changes at once) when
    its front reaches ``x`` has driven into the lane's end: it crashes, in both simulators
    (highway-env's merge-v0 puts an obstacle there)."""

    edge: str
    """The edge whose lanes end."""
    lanes: tuple[int, ...]
    """Scenario lanes that end there (0 = rightmost)."""
    x: float
    """SUMO x where they end: the edge's end."""
    next: str
    """The edge the other lanes go on onto."""


@dataclass(frozen=True)
class Network:
    """The road network a scenario drives on, as read from its ``.net.xml``."""

    net_file: Path
    edges: dict[str, int]
    """Number of lanes of every normal (non-internal) edge."""
    edge_lengths: dict[str, float]
    lane_width: float
    """Width of the lanes of the population's route (m)."""
    left_lane_y: float
    """SUMO y of the leftmost lane's centre line on the population's route (straight roads)."""
    straight: bool
    """True when the network is one straight multi-lane road without junctions or ramps."""
    features: tuple[str, ...] = ()
    """Features a straight highway does not have (ramps, junctions, lane drops), if any."""
    edge_speeds: dict[str, float] = field(default_factory=dict)
    """Speed limit (m/s) of every normal edge."""
    split: Split | None = None
    """The choice of route, on a network whose one edge divides into single-edge branches."""
    lane_offset: dict[str, int] = field(default_factory=dict)
    """Scenario lane of every edge's SUMO lane 0 (absent: 0), internal junction edges
    included. Scenario lanes are the trunk's lanes, counted from its rightmost, and follow
    the lane connections: the mainline of ``exit`` continues trunk lanes 1-3, so its SUMO
    lane 0 is scenario lane 1 (whatever the branches' shapes)."""
    internal: dict[str, str] = field(default_factory=dict)
    """Internal junction edge -> the normal edge it leads onto: a vehicle on it counts as
    on that edge (it has passed the end of the one before)."""
    connections: dict[tuple[str, str], tuple[tuple[int, int], ...]] = field(
        default_factory=dict)
    """(from edge, to edge) -> the (from lane, to lane) pairs SUMO's lane connections join
    (normal edges, SUMO lane indices)."""
    edge_lines: dict[str, int] = field(default_factory=dict)
    """Line of every normal edge's element in the ``.net.xml``."""
    lane_widths: dict[str, float] = field(default_factory=dict)
    """Width (m) of the narrowest lane of every normal edge."""
    lane_geometry: dict[str, tuple[tuple[float, float, float], ...]] = field(
        default_factory=dict)
    """(x start, x end, SUMO y) of every lane of every edge, by SUMO lane index, on a
    network whose lanes all run straight west to east (empty otherwise)."""
    lane_end: LaneEnd | None = None
    """The lanes that end on the route (an on-ramp's acceleration lane), if any."""
    barriers: dict[str, tuple[int, ...]] = field(default_factory=dict)
    """Edge -> the SUMO lanes k from which no car may change to lane k + 1 nor back (the
    lanes' changeLeft / changeRight exclude the passenger class): the ramp beside the
    approach of ``merge``."""

    def route_length(self, route: tuple[str, ...]) -> float:
        """Length (m) of ``route``: the sum of its edges' lengths."""
        return float(sum(self.edge_lengths[e] for e in route))

    def route_lanes(self, route: tuple[str, ...]) -> int:
        """Scenario lanes along ``route``: those of its narrowest edge, or on a route through
        a lane end, every lane of it (the ramp's lane 0 and the lanes that go on)."""
        if self.lane_end is not None and self.lane_end.edge in route:
            return max(self.lane_offset.get(e, 0) + self.edges[e] for e in route)
        return min(self.edges[e] for e in route)

    def lane_range(self, edge: str, lane: int) -> tuple[int, int]:
        """(first, end): the scenario lanes a vehicle in scenario lane ``lane`` of ``edge``
        may drive to: the edge's lanes, up to the barriers on either side of it."""
        first, end = self.scenario_lanes(edge)
        offset = self.lane_offset.get(edge, 0)
        for k in self.barriers.get(edge, ()):
            if k + offset < lane:
                first = max(first, k + offset + 1)
            else:
                end = min(end, k + offset + 1)
        return first, end

    def lane_extent(self, route: tuple[str, ...], lane: int) -> tuple[float, float]:
        """(start, end) m along ``route`` of scenario lane ``lane``: the whole route, or on a
        route through a lane end up to that end for the lanes that end there."""
        if (self.lane_end is not None and self.lane_end.edge in route
                and lane in self.lane_end.lanes):
            k = route.index(self.lane_end.edge)
            return 0.0, self.route_length(route[: k + 1])
        return 0.0, self.route_length(route)

    def scenario_lanes(self, edge: str) -> tuple[int, int]:
        """(first, end): the scenario lanes ``first .. end - 1`` of ``edge``."""
        first = self.lane_offset.get(edge, 0)
        return first, first + self.edges[edge]


@dataclass(frozen=True)
class Timing:
    """Simulation clock: substep length, decision period, episode duration and warm-up (s)."""

    step_length: float = 0.1
    decision_period: float = 1.0
    duration: float = 40.0
    warmup: float = 0.0
    """Seconds the background laid out at t = 0 drives before a seeded reset places the
    agents (both simulators); 0 puts everyone on the road at once."""

    @property
    def substeps(self) -> int:
        """Simulation steps per decision."""
        return max(1, round(self.decision_period / self.step_length))

    @property
    def max_steps(self) -> int:
        """Decisions per episode before truncation."""
        return max(1, round(self.duration / self.decision_period))


@dataclass(frozen=True)
class Traffic:
    """Background traffic: a SUMO route file with flows, or a density in vehicles/km/lane."""

    routes_file: Path | None = None
    density: float | None = None
    speed_min: float = 21.0
    speed_max: float = 24.0
    route: tuple[str, ...] = ()
    vehicles: int = 50
    """Background vehicles on the road: both simulators place this many along ``route`` at
    t = 0 (highway-env has no flows; SUMO's flows then keep about as many on the road)."""
    vtype: str = "background"
    """SUMO vehicle type of the background placed at t = 0: the type of the route file's
    first flow (``density=`` traffic: the generated ``background`` type)."""
    min_gap: float = DENSITY_MIN_GAP
    """The largest minGap (m) among the background's vehicle types: the least spacing
    SUMO can insert an agent with (``spacing_problem``)."""
    lane_changes: str = DEFAULT_LANE_CHANGES
    """The background's lane-change profile in both simulators (``scenario.lane_changes``):
    ``highway-env`` (the route file's own LC2013 settings and upstream's MOBIL) or
    ``highd`` (calibrated to highD's lane changes per vehicle-km)."""


def background_count(density: float, network: Network, route: tuple[str, ...]) -> int:
    """Background vehicles that ``density`` (vehicles/km/lane) puts on ``route``: the one
    place this count is computed (a lane that ends counts up to its end)."""
    if network.lane_end is not None and network.lane_end.edge in route:
        metres = sum(b - a for a, b in (network.lane_extent(route, k)
                                        for k in range(network.route_lanes(route))))
        return round(density * metres / 1000.0)
    return round(density * network.route_length(route) / 1000.0 * network.route_lanes(route))


@dataclass(frozen=True)
class VehicleType:
    """Physical parameters of the controlled vehicles (highway-env's car by default)."""

    length: float = 5.0
    width: float = 2.0
    accel: float = 5.0
    decel: float = 5.0
    max_speed: float = 40.0


@dataclass(frozen=True)
class AgentSpec:
    """One controlled vehicle and its personal preferences."""

    name: str
    index: int
    preferred_lane: int | None = None
    preferred_route: tuple[str, ...] = ()
    start_lane: int | None = None


@dataclass(frozen=True)
class Population:
    """The controlled vehicles, where they start and how they are built."""

    agents: tuple[AgentSpec, ...]
    route: tuple[str, ...]
    vtype: VehicleType = field(default_factory=VehicleType)
    initial_speed: float = 25.0
    spawn_min: float = 200.0
    spawn_max: float = 600.0
    spacing: float = 30.0
    """Minimum free distance (m) ahead of and behind an agent when it is inserted."""


@dataclass(frozen=True)
class RewardConfig:
    """Reward coefficients and the speed range of the high-speed component."""

    high_speed: float = 1.0
    collision: float = -0.5
    lane_preference: float = 0.1
    route_preference: float = 0.0
    headway: float = 0.0
    """Coefficient of the headway component (negative: a penalty for following closely)."""
    min_headway: float = 1.5
    """Time headway (s) below which the headway component is paid."""
    speed_min: float = 20.0
    speed_max: float = 30.0
    normalize: bool = False
    """Map the weighted sum onto [0, 1] like highway-env's ``normalize_reward``."""


@dataclass(frozen=True)
class RewardComponent:
    """One reward component: the reward is the coefficient-weighted sum of them, each
    coefficient the ``RewardConfig`` field (and the scenario XSD's ``<reward>``
    attribute) of the component's name."""

    name: str
    side: str
    """``general`` (shared by every driver) or ``specific`` (the agent's own preference)."""
    computed: str
    """How its value is computed each step (``envs.common.reward_components``)."""
    bounds: tuple[float, float] = (0.0, 1.0)
    """Its value's range on a step that is not a crash."""
    crash_value: float = 0.0
    """Its value on a crash step (``envs.common.crash_components``)."""
    coefficient_limits: tuple[float, float] = (-1000.0, 1000.0)
    """The coefficient's accepted range at load (``LIMITS["reward.<name>"]``)."""


REWARD_TABLE: tuple[RewardComponent, ...] = (
    RewardComponent("high_speed", "general", "forward speed mapped linearly from "
                    "[speed_min, speed_max] onto [0, 1], clipped"),
    RewardComponent("collision", "general", "1 on the step the vehicle crashes, else 0",
                    bounds=(0.0, 0.0), crash_value=1.0),
    RewardComponent("lane_preference", "specific", "1 in the agent's preferred lane after "
                    "the step, else 0"),
    RewardComponent("route_preference", "specific", "1 once the vehicle is past the split "
                    "on its preferred branch, else 0"),
    RewardComponent("headway", "general", "clip(1 - time headway / min_headway, 0, 1), "
                    "the time headway read from the observation after the step"),
)
"""The reward components, one row each, in the recordings' column order: the one table
that the scenario's coefficient limits (``LIMITS``), the crash step's values, the
recording schema's ``rc_<name>`` columns, the span of every normalisation
(``reward_span``) and the XSD check (``xsd_reward_problem``) read. A new component is
its row here, its ``RewardConfig`` field and XSD attribute, and its value in
``envs.common.reward_components``."""

REWARD_COMPONENTS: tuple[str, ...] = tuple(c.name for c in REWARD_TABLE)
GENERAL_COMPONENTS: tuple[str, ...] = tuple(c.name for c in REWARD_TABLE
                                            if c.side == "general")
"""Shared by every driver: drive briskly, keep a safe headway, do not crash."""
SPECIFIC_COMPONENTS: tuple[str, ...] = tuple(c.name for c in REWARD_TABLE
                                             if c.side == "specific")
"""The agent's own preference."""


def reward_limits(table: Sequence[RewardComponent] = REWARD_TABLE
                  ) -> dict[str, tuple[float, float]]:
    """``LIMITS``' entry of every component's coefficient (``reward.<name>``)."""
    return {f"reward.{c.name}": c.coefficient_limits for c in table}


LIMITS.update(reward_limits())
REWARD_SETTINGS: tuple[str, ...] = ("min_headway", "speed_min", "speed_max", "normalize")
"""``RewardConfig``'s fields that are not a component's coefficient."""


def crash_values(table: Sequence[RewardComponent] = REWARD_TABLE) -> dict[str, float]:
    """Every component's value on a crash step."""
    return {c.name: float(c.crash_value) for c in table}


def xsd_reward_problem(xsd: Path, table: Sequence[RewardComponent] = REWARD_TABLE
                       ) -> str | None:
    """What the scenario XSD's ``<reward>`` attributes lack or have beyond the table's
    components and ``REWARD_SETTINGS`` (None: they match)."""
    from lxml import etree

    ns = {"xs": "http://www.w3.org/2001/XMLSchema"}
    tree = etree.parse(str(xsd), etree.XMLParser(resolve_entities=False, no_network=True))
    found = set(tree.xpath("//xs:complexType[@name='reward']/xs:attribute/@name",
                           namespaces=ns))
    wanted = {c.name for c in table} | set(REWARD_SETTINGS)
    lacks, extra = sorted(wanted - found), sorted(found - wanted)
    if not lacks and not extra:
        return None
    return (f"{xsd.name}'s <reward> " + "; ".join(
        ([f"lacks {', '.join(lacks)}"] if lacks else [])
        + ([f"has {', '.join(extra)} beyond the components and settings"] if extra else [])))


def reward_span(config: RewardConfig | Mapping[str, float],
                components: Sequence[str] = REWARD_COMPONENTS,
                table: Sequence[RewardComponent] = REWARD_TABLE) -> tuple[float, float]:
    """[lo, hi] of the weighted sum of ``components``: a crash step pays each
    component's crash value; any other step each component anywhere in its bounds (a
    negative coefficient, such as the headway penalty's, at its worst end for lo). The
    one span every normalisation of the reward uses; ``config`` the scenario's
    coefficients or a mapping of them."""
    rows = [c for c in table if c.name in components]
    coef = (config if isinstance(config, Mapping)
            else {c.name: getattr(config, c.name) for c in rows})
    lo = hi = 0.0
    crash = 0.0
    for c in rows:
        k = float(coef[c.name])
        if c.bounds != (0.0, 0.0):  # a component paid on ordinary steps
            ends = (k * c.bounds[0], k * c.bounds[1])
            lo, hi = lo + min(ends), hi + max(ends)
        crash += k * c.crash_value
    if any(c.crash_value for c in rows):
        lo, hi = min(lo, crash), max(hi, crash)
    return lo, hi


def weighted_sum(coefficients: Mapping[str, float] | RewardConfig, components: Mapping[str, Any],
                 names: Sequence[str] = GENERAL_COMPONENTS) -> np.ndarray:
    """``sum_k coefficients[k] * components[k]`` over ``names`` (float64, per row): the
    true general reward of recorded rows or rollout transitions; ``coefficients`` a
    mapping or the scenario's ``RewardConfig``."""
    coef = (coefficients if isinstance(coefficients, Mapping)
            else {k: getattr(coefficients, k) for k in names})
    return sum((float(coef[k]) * np.asarray(components[k], dtype=np.float64) for k in names),
               start=np.float64(0.0))


@dataclass(frozen=True)
class ObservationConfig:
    """highway-env Kinematics observation settings."""

    vehicles: int = 5
    features: tuple[str, ...] = ("presence", "x", "y", "vx", "vy")
    ranges: dict[str, tuple[float, float]] = field(default_factory=dict)
    """Normalisation ranges; y defaults to +-lane_width * lanes like highway-env."""
    perception: float = 200.0
    see_behind: bool = False
    normalize: bool = True
    clip: bool = True


@dataclass(frozen=True)
class Scenario:
    """A validated scenario: network, traffic, population, reward and observation settings."""

    name: str
    version: int
    path: Path
    network: Network
    timing: Timing
    traffic: Traffic
    population: Population
    reward: RewardConfig = field(default_factory=RewardConfig)
    observation: ObservationConfig = field(default_factory=ObservationConfig)
    target_speeds: tuple[float, ...] = (20.0, 25.0, 30.0)
    held_out_lane: int | None = None
    description: str = ""
    lines: dict[str, int] = field(default_factory=dict)
    """Line of each top-level element of the scenario file (``network``, ``population``,
    ...), for problems found after load (the twin's refusal of a network)."""

    @property
    def agent_names(self) -> tuple[str, ...]:
        """Names of the controlled vehicles, in index order."""
        return tuple(a.name for a in self.population.agents)

    @property
    def lanes(self) -> int:
        """Number of scenario lanes on the population's route (``Network.route_lanes``)."""
        return self.network.route_lanes(self.population.route)

    def feature_ranges(self) -> dict[str, tuple[float, float]]:
        """Normalisation range of every observed feature, highway-env defaults filled in."""
        lanes_span = self.network.lane_width * self.lanes
        ranges = dict(DEFAULT_FEATURE_RANGES)
        ranges["y"] = (-lanes_span, lanes_span)
        ranges.update(self.observation.ranges)
        return ranges

    def with_overrides(self, **overrides: Any) -> Scenario:
        """Return a copy with top-level settings replaced, e.g. ``duration=10, agents=2``.

        Accepted names: every field of ``Timing``, ``RewardConfig`` and ``ObservationConfig``
        (reward fields prefixed ``reward_``), ``density`` (background vehicles/km/lane in place
        of the route file; 0 is an empty road), ``agents`` (keep the first N agents),
        ``target_speeds`` and ``lane_changes`` (the background's lane-change profile).
        """
        scenario = self
        for key, value in overrides.items():
            scenario = _apply_override(scenario, key, value)
        return scenario


def _apply_override(s: Scenario, key: str, value: Any) -> Scenario:
    timing_fields = {f.name for f in dataclasses.fields(Timing)}
    obs_fields = {f.name for f in dataclasses.fields(ObservationConfig)}
    reward_fields = {f.name for f in dataclasses.fields(RewardConfig)}
    if key in timing_fields:
        value = check_limit(f"timing.{key}", float(value))
        timing = dataclasses.replace(s.timing, **{key: value})
        problem = substeps_problem(timing)
        if problem:
            raise ValueError(f"{problem}; {SUBSTEPS_REMEDY}")
        return dataclasses.replace(s, timing=timing)
    if key.startswith("reward_") and key[len("reward_") :] in reward_fields:
        reward = dataclasses.replace(s.reward, **{key[len("reward_") :]: value})
        return dataclasses.replace(s, reward=reward)
    if key in ("vehicles", "perception"):
        check_limit(f"observation.{key}", float(value))
    if key in obs_fields:
        observation = dataclasses.replace(s.observation, **{key: value})
        return dataclasses.replace(s, observation=observation)
    if key == "density":
        # Replaces the route file: background flows of this many vehicles/km/lane (0: none).
        density = float(value)
        if not 0 <= density <= MAX_DENSITY:
            raise ValueError(f"density={density}: must lie in [0, {MAX_DENSITY}] vehicles/km/"
                             "lane (0 is an empty road)")
        problem = spacing_problem(s.population.spacing, DENSITY_MIN_GAP)
        if density and problem:
            raise ValueError(f"density={density:g}: {problem}")
        traffic = dataclasses.replace(
            s.traffic, routes_file=None, density=density, vtype="background",
            vehicles=background_count(density, s.network, s.traffic.route),
            min_gap=DENSITY_MIN_GAP)
        return dataclasses.replace(s, traffic=traffic)
    if key == "lane_changes":
        lane_change_profile(str(value))  # a ValueError naming the profiles
        return dataclasses.replace(s, traffic=dataclasses.replace(s.traffic,
                                                                  lane_changes=str(value)))
    if key == "agents":
        n = int(value)
        if not 1 <= n <= len(s.population.agents):
            raise ValueError(f"agents={n}: the scenario has {len(s.population.agents)} agents")
        pop = dataclasses.replace(s.population, agents=s.population.agents[:n])
        return dataclasses.replace(s, population=pop)
    if key == "target_speeds":
        return dataclasses.replace(s, target_speeds=tuple(float(v) for v in value))
    valid = sorted(
        timing_fields
        | obs_fields
        | {f"reward_{r}" for r in reward_fields}
        | {"density", "agents", "target_speeds", "lane_changes"}
    )
    raise TypeError(f"unknown scenario override {key!r}; valid names: {', '.join(valid)}")
