"""Everything both simulators must agree on, defined once.

Action meanings, the lane convention, the target-speed ladder, the Kinematics observation
builder with its normalisation, and the reward components with their general/specific
split. ``sumo.py`` and ``highway.py`` only turn their simulator's state into the arrays this
module takes; the meaning of an observation or a reward never lives in a simulator file.

Common frame (highway-env's): ``x`` runs along the road in the driving direction, ``y``
runs to the driver's RIGHT, with the leftmost lane's centre at ``y = 0``; positions are
vehicle centres. Scenario lane indices are SUMO's (0 = rightmost).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from gymnasium import spaces

from sumo_grid.scenario.model import (
    GENERAL_COMPONENTS,
    REWARD_COMPONENTS,
    SPECIFIC_COMPONENTS,
    AgentSpec,
    RewardConfig,
    Scenario,
    crash_values,
    reward_span,
)


class Action(IntEnum):
    """highway-env's DiscreteMetaAction. Left and right are the driver's."""

    LANE_LEFT = 0
    IDLE = 1
    LANE_RIGHT = 2
    FASTER = 3
    SLOWER = 4




# --- lanes -------------------------------------------------------------------------------

def lane_after(lane: int, action: int, lanes: int, first: int = 0) -> int:
    """Target lane (scenario numbering, 0 = rightmost) after ``action``; never off the road.

    The road's lanes are ``first .. lanes - 1`` (after a split the mainline of ``exit``
    keeps lanes 1-3 and the ramp lane 0).
    """
    if action == Action.LANE_LEFT:
        return min(lane + 1, lanes - 1)
    if action == Action.LANE_RIGHT:
        return max(lane - 1, first)
    return lane


def to_highway_lane(lane: int, lanes: int) -> int:
    """Scenario (SUMO) lane index -> highway-env lane index (0 = leftmost). Self-inverse."""
    return lanes - 1 - lane


from_highway_lane = to_highway_lane


# --- speeds ------------------------------------------------------------------------------

@dataclass(frozen=True)
class SpeedLadder:
    """highway-env's MDPVehicle target speeds: FASTER/SLOWER step from the CURRENT speed."""

    speeds: tuple[float, ...]
    """The scenario's target speeds (``Scenario.target_speeds``), increasing."""

    def index_of(self, speed: float) -> int:
        """Nearest ladder index of ``speed`` (highway-env's ``speed_to_index``)."""
        if len(self.speeds) == 1:
            return 0
        lo, hi = self.speeds[0], self.speeds[-1]
        x = (speed - lo) / (hi - lo)
        return int(np.clip(np.round(x * (len(self.speeds) - 1)), 0, len(self.speeds) - 1))

    def next_index(self, index: int, speed: float, action: int) -> int:
        """Ladder index after ``action``, given the current target ``index`` and ``speed``."""
        if action == Action.FASTER:
            return min(self.index_of(speed) + 1, len(self.speeds) - 1)
        if action == Action.SLOWER:
            return max(self.index_of(speed) - 1, 0)
        return index


# --- observation -------------------------------------------------------------------------

def observation_space(scenario: Scenario) -> spaces.Box:
    """The Kinematics matrix space: ``vehicles x features``, float32."""
    obs = scenario.observation
    bound = 1.0 if (obs.normalize and obs.clip) else np.inf
    return spaces.Box(-bound, bound, shape=(obs.vehicles, len(obs.features)), dtype=np.float32)


def action_space() -> spaces.Discrete:
    """Five meta-actions, see ``Action``."""
    return spaces.Discrete(len(Action))


class KinematicsObserver:
    """highway-env's KinematicObservation, computed from arrays.

    Ego row absolute, others relative to the ego, sorted by longitudinal distance, within
    ``perception`` metres (Euclidean), vehicles behind dropped unless ``see_behind`` (as in
    highway-env, "behind" means more than two ego lengths back), normalised then clipped;
    rows of absent vehicles are zeros. On a network with a split the ego's x is measured
    from the split, as highway-env's ExitObservation (exit-v0) measures it from the exit
    lane: negative before, positive after, so that a policy and GRID's rewards can tell
    the exit lane from the ramp it becomes. On a network where an on-ramp's lane ends
    (``merge``) it is measured from that end: how far the ramp's traffic has left.
    """

    def __init__(self, scenario: Scenario) -> None:
        obs = scenario.observation
        self.count = obs.vehicles
        self.perception2 = obs.perception**2
        self.see_behind = obs.see_behind
        self.normalize, self.clip = obs.normalize, obs.clip
        self.behind = -2.0 * scenario.population.vtype.length
        ranges = scenario.feature_ranges()
        lo = np.array([ranges[f][0] for f in ("x", "y", "vx", "vy")])
        hi = np.array([ranges[f][1] for f in ("x", "y", "vx", "vy")])
        # lmap(v, [lo, hi], [-1, 1]) = v * scale + shift, for the columns x, y, vx, vy.
        self._scale = 2.0 / (hi - lo)
        self._shift = -1.0 - 2.0 * lo / (hi - lo)
        table = {"presence": 0, "x": 1, "y": 2, "vx": 3, "vy": 4}
        self._columns = [table[f] for f in obs.features]
        self._all_columns = self._columns == [0, 1, 2, 3, 4]
        net = scenario.network
        self._ego_x0 = (net.split.x if net.split is not None
                        else net.lane_end.x if net.lane_end is not None else 0.0)

    def observe(self, ego: np.ndarray, others: np.ndarray) -> np.ndarray:
        """Observation of a vehicle with state ``ego`` = (x, y, vx, vy) among ``others``.

        ``others`` is an (n, 4) array of the same quantities for the surrounding vehicles
        (the ego itself excluded); any superset of the perceived vehicles will do.
        """
        return self.observe_many(np.asarray(ego)[None], [others])[0]

    def observe_many(self, egos: np.ndarray, others: Sequence[np.ndarray]) -> np.ndarray:
        """The observations of several vehicles in one pass: ``(len(egos), vehicles,
        features)`` float32, row i what ``observe(egos[i], others[i])`` gives.

        The surroundings are padded into one (agents, most seen, 4) array, so the filter,
        the sort and the normalisation are a few array operations for the whole population
        instead of a dozen per agent (at 100 agents they were a third of a SUMO step). The
        arithmetic per element is the same as one agent at a time, so the result is
        bit-identical: a stable sort with excluded vehicles keyed at +inf keeps the kept
        ones in the order a stable sort of the kept ones alone gives.
        """
        egos = np.asarray(egos, dtype=float).reshape(-1, 4)
        n = len(egos)
        out = np.zeros((n, self.count, 5))
        out[:, 0, 0] = 1.0
        out[:, 0, 1:] = egos
        out[:, 0, 1] -= self._ego_x0
        present = np.ones(n, dtype=np.int64)
        sizes = np.array([len(o) for o in others], dtype=np.int64).reshape(n)
        most = int(sizes.max(initial=0))
        if self.count > 1 and most:
            valid = np.arange(most) < sizes[:, None]
            padded = np.zeros((n, most, 4))
            padded[valid] = np.concatenate([o for o in others if len(o)])
            rel = padded - egos[:, None, :]
            dx = rel[..., 0]
            keep = valid & (dx * dx + rel[..., 1] * rel[..., 1] < self.perception2)
            if not self.see_behind:
                keep &= dx > self.behind
            order = np.argsort(np.where(keep, np.abs(dx), np.inf), axis=1,
                               kind="stable")[:, : self.count - 1]
            taken = np.take_along_axis(keep, order, axis=1)
            k = order.shape[1]
            out[:, 1 : 1 + k, 0] = taken
            out[:, 1 : 1 + k, 1:] = np.where(taken[..., None],
                                              np.take_along_axis(rel, order[..., None], 1), 0.0)
            present += taken.sum(axis=1)
        if self.normalize:
            body = out[..., 1:]
            body *= self._scale
            body += self._shift
            if self.clip:
                np.minimum(body, 1.0, out=body)
                np.maximum(body, -1.0, out=body)
            body[np.arange(self.count) >= present[:, None]] = 0.0  # absent rows stay zeros
        if not self._all_columns:
            out = out[..., self._columns]
        return out.astype(np.float32)


# --- infos ------------------------------------------------------------------------------

def components_of(info: dict[str, float]) -> dict[str, float]:
    """The reward components of an agent's info (its flat ``rc_<name>`` entries), by name."""
    return {k: float(info[f"rc_{k}"]) for k in REWARD_COMPONENTS}


# --- routes, as the infos' integer codes ----------------------------------------------

def route_names(scenario: Scenario) -> tuple[str, ...]:
    """The names behind the infos' route codes (``info["route"]``, ``info["preferred_route"]``):
    code 0 is "" (before the split, on a network without one, or no preference), code k
    the k-th branch of the split in ``Split.branches`` order (``networks/exit``: 1 ramp,
    2 mainline). ``route_names(scenario)[code]`` reads a code back as the recordings
    write it."""
    split = scenario.network.split
    return ("", *(split.branches if split is not None else ()))


# --- reward ------------------------------------------------------------------------------

def on_preferred_route(route: str, agent: AgentSpec) -> bool:
    """Whether a vehicle that took branch ``route`` at the split ("" before it) is on the
    agent's preferred route.

    Before the split every route shares the trunk, so no vehicle is on a preferred route
    yet: the component is paid from the first decision at which the vehicle's front has
    passed the split onto its preferred branch, and on every decision after that (the one
    at which it leaves the network included, as the lane component is).
    """
    return bool(route) and route in agent.preferred_route


def in_lane(lanes: np.ndarray | list[int], lane: int) -> np.ndarray:
    """1.0 for each step whose lane is ``lane``, else 0.0: the occupancy rule of every
    figure (``rollout.metrics``' ``steps_lane_<k>`` and ``held_out_abs``) and of the
    fine-tuning task. A crash step counts in the lane the car was in: both simulators
    report the last lane there. (The reward has its own crash-step rule:
    ``crash_components``.)"""
    return (np.asarray(lanes) == int(lane)).astype(np.float64)


def crash_components() -> dict[str, float]:
    """The reward's crash-step rule: a crashed vehicle earns only the collision
    component on its last step, in both simulators (its speed and lane at the moment of
    the crash are not comparable between SUMO, which removes the vehicle mid-step, and
    highway-env, where it skids to a halt): each component's ``crash_value`` in
    ``scenario.model.REWARD_TABLE``."""
    return crash_values()


def reward_components(
    forward_speed: float,
    lane: int,
    on_preferred_route: bool,
    crashed: bool,
    agent: AgentSpec,
    config: RewardConfig,
    headway: float = 0.0,
) -> dict[str, float]:
    """The five reward components of one agent for one decision; ``headway`` is the
    agent's headway component (``headway_component``, computed for all agents at once).

    A crashed vehicle earns ``crash_components()`` on its last step.
    """
    if crashed:
        return crash_components()
    scaled = (forward_speed - config.speed_min) / (config.speed_max - config.speed_min)
    return {
        "high_speed": min(max(float(scaled), 0.0), 1.0),
        "collision": 0.0,
        "lane_preference": float(agent.preferred_lane is not None and lane == agent.preferred_lane),
        "route_preference": float(bool(agent.preferred_route) and on_preferred_route),
        "headway": float(headway),
    }


def combine_reward(
    components: dict[str, float], config: RewardConfig
) -> tuple[float, float, float]:
    """(reward, general, specific): the coefficient-weighted sum and its two parts.

    With ``config.normalize`` the sum is mapped from its span (``reward_span``) onto
    [0, 1] as in highway-env; the offset goes to the general part, so
    ``general + specific == reward`` holds either way.
    """
    coef = {k: getattr(config, k) for k in REWARD_COMPONENTS}  # a component: a coefficient
    general = sum(coef[k] * components[k] for k in GENERAL_COMPONENTS)
    specific = sum(coef[k] * components[k] for k in SPECIFIC_COMPONENTS)
    if config.normalize:
        lo, hi = reward_span(config)
        span = hi - lo
        general, specific = (general - lo) / span, specific / span
    return general + specific, general, specific


# --- headway, read from an observation ---------------------------------------------------

class HeadwayReader:
    """The one leader gap: the leader in the ego's lane read from Kinematics observations
    (the same in both simulators, since both build the same observation), for the env's
    headway component, the drivers, the metrics and GRID's diagnostics::

        leader_m  = leader's x - ego x                        (front to front)
        gap_m     = leader_m - vehicle length                 (bumper to bumper)
        headway_s = max(gap_m, 0) / max(ego speed, 1 m/s)

    the leader being the nearest present vehicle ahead whose lateral offset is under half
    a lane (the observation holds only vehicles within perception); +inf where none is
    seen. ``features``: the observation features it needs (``GAP_FEATURES`` for the gap
    alone, ``FEATURES`` for the headway too)."""

    GAP_FEATURES = ("presence", "x", "y")
    FEATURES = ("presence", "x", "y", "vx")

    def __init__(self, scenario: Scenario, features: tuple[str, ...] = FEATURES) -> None:
        observed = list(scenario.observation.features)
        missing = [f for f in features if f not in observed]
        if missing:
            raise ValueError(f"the {'headway' if 'vx' in features else 'leader gap'} is "
                             f"read from {', '.join(features)} in the observation; the "
                             f"scenario's observation lacks {missing}")
        self._col = {f: observed.index(f) for f in self.FEATURES if f in observed}
        self._range = scenario.feature_ranges()
        self._normalized = bool(scenario.observation.normalize)
        self._half_lane = 0.5 * float(scenario.network.lane_width)
        self._length = float(scenario.population.vtype.length)

    def metres(self, obs: np.ndarray, feature: str) -> np.ndarray:
        """Column ``feature`` of observation rows, un-normalised to metres (m/s)."""
        v = obs[..., self._col[feature]].astype(np.float64)
        if not self._normalized:
            return v
        lo, hi = self._range[feature]
        return (v + 1.0) * 0.5 * (hi - lo) + lo

    def leader_m(self, obs: np.ndarray) -> np.ndarray:
        """Metres from the ego to its leader, front to front, for each observation
        (T, V, F); +inf where no leader is seen."""
        present = obs[:, 1:, self._col["presence"]] > 0.5
        dx, dy = self.metres(obs[:, 1:], "x"), self.metres(obs[:, 1:], "y")
        ahead = present & (dx > 0) & (np.abs(dy) < self._half_lane)
        return np.where(ahead, dx, np.inf).min(axis=1)

    def gap_m(self, obs: np.ndarray) -> np.ndarray:
        """Bumper gap (m) to the leader for each observation (T, V, F); +inf where no
        leader is seen."""
        return self.leader_m(obs) - self._length

    def headway_s(self, obs: np.ndarray) -> np.ndarray:
        """Time headway (s) for each observation (T, V, F); +inf where no leader is seen."""
        speed = np.maximum(self.metres(obs[:, 0], "vx"), 1.0)
        return np.maximum(self.gap_m(obs), 0.0) / speed


def headway_component(headway_s: np.ndarray, min_headway: float) -> np.ndarray:
    """The headway reward component, ``clip(1 - headway / min_headway, 0, 1)``: 0 at a
    headway of ``min_headway`` seconds or more (or no leader seen), 1 bumper to bumper.
    Trained agents crash mostly by driving into their leader, and the collision component
    arrives once, at the end; this one pays every step of the approach."""
    return np.clip(1.0 - np.asarray(headway_s, dtype=np.float64) / min_headway, 0.0, 1.0)
