"""Every reported figure of a policy, computed from agent-step rows (``run_episodes``
rows or recordings), with the paper's definitions (Chang et al. 2026, arXiv:2606.18537,
evaluation appendix; highway-env's reward normalisation).

Per vehicle-episode (``vehicle_episodes``): a vehicle's episode ends when it crashes,
leaves the road or time runs out, and its figures are

- ``return``: the ground-truth GENERAL reward, normalised per step with highway-env's
  ``normalize_reward`` formula applied to the general part only: the weighted sum of the
  general components (``high_speed * rc_high_speed + collision * rc_collision + headway
  * rc_headway``) mapped linearly from its span (``reward_span``: a crash step, the
  collision coefficient, to a step at full speed with no leader close) onto [0, 1],
  summed over the vehicle's steps. A perfect 40 s episode at 1 Hz
  returns 40, the paper's scale;
- ``raw_return``: the sum of the environment's reward R_p (general + specific, unscaled);
  ``general_raw_return``, ``specific_return``: its two parts;
- ``length``: decisions the vehicle took; ``crashed``: 1 if its episode ended in a crash;
- ``mean_speed``: mean speed after its steps, the crash step left out (the two simulators
  report incomparable speeds there: SUMO removes the car, highway-env skids it to a halt);
- ``steps_lane_<k>``: steps whose row lane is SUMO lane k (0 = rightmost; on the crash step
  both simulators report the last lane the car was in), so the counts add up to ``length``;
- ``held_out_abs``: steps in the scenario's held-out lane / the episode's maximum steps
  (the paper's "Lane-3 absolute occupancy").
- on a network with a choice of route (rows with a ``route`` column): ``route_taken``, the
  branch the vehicle took at the split ("" if its episode ended before it), and
  ``took_preferred``: 1 if that is its ``preferred_route``, 0 if not, NaN when it has no
  preference or never reached the split. ``summarise`` adds ``preferred_route_taken``
  (mean / s.e. / interval of ``took_preferred``) and ``route_share`` (the share of the
  vehicle-episodes past the split on each branch).

Aggregates (``summarise``), over the vehicle-episodes of one policy in one simulator:
mean, standard error (ddof 1) and a percentile bootstrap 95% interval
(``scipy.stats.bootstrap``, seeded) of each figure; LANE OCCUPANCY IS POOLED PER STEP over
all vehicle-episodes (steps in lane k / all steps, the paper's appendix: long episodes
weigh more), reported in SUMO numbering (``lane_occupancy_sumo``) and in the paper's
numbering (``lane_occupancy_paper``: highway-env's, 0 = leftmost); ``entropy_bits`` is
the entropy of that pooled occupancy in bits (2.0 = uniform over 4 lanes), with a
bootstrap interval over vehicle-episodes.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats

from sumo_grid.data.schema import EPISODE_KEYS
from sumo_grid.envs.common import (
    GENERAL_COMPONENTS,
    HeadwayReader,
    in_lane,
    reward_span,
    to_highway_lane,
)
from sumo_grid.scenario.model import Scenario, weighted_sum

FIGURES: tuple[str, ...] = ("return", "raw_return", "length", "crash_rate", "mean_speed",
                            "held_out_abs")
"""Per vehicle-episode figures ``summarise`` reports as mean / s.e. / 95% interval."""
BOOTSTRAP_RESAMPLES = 2000


def as_frame(rows: pd.DataFrame | Iterable[dict[str, Any]]) -> pd.DataFrame:
    """Rows as a DataFrame (a DataFrame is passed through)."""
    return rows if isinstance(rows, pd.DataFrame) else pd.DataFrame(list(rows))


def normalised_general(rows: pd.DataFrame, scenario: Scenario) -> np.ndarray:
    """Per-step general reward (the weighted sum of the general components) mapped from
    its span (``reward_span`` of ``GENERAL_COMPONENTS``) onto [0, 1]."""
    coef = scenario.reward
    lo, hi = reward_span(coef, GENERAL_COMPONENTS)
    if hi <= lo:
        raise ValueError(f"the general reward's span [{lo}, {hi}] is empty: give high_speed "
                         "a coefficient above the collision's to normalise it")
    general = weighted_sum(coef, {k: rows[f"rc_{k}"].to_numpy(float)
                                  for k in GENERAL_COMPONENTS})
    return (general - lo) / (hi - lo)


def vehicle_episodes(rows: pd.DataFrame | Iterable[dict[str, Any]], scenario: Scenario,
                     by: Sequence[str] = ()) -> pd.DataFrame:
    """One row per vehicle-episode: grouped by ``by`` (e.g. policy, simulator) and
    (seed, episode, agent). ``scenario`` is the one the rows were driven in (its reward
    coefficients, lanes, held-out lane and maximum steps)."""
    frame = as_frame(rows)
    keys = [*by, *EPISODE_KEYS]
    lanes = scenario.lanes
    if frame.empty:
        return pd.DataFrame(columns=[*keys, *FIGURES])
    frame = frame.assign(_norm=normalised_general(frame, scenario),
                         _speed=frame["speed"].where(~frame["crashed"].astype(bool)))
    lane = frame["lane"].to_numpy(int)
    for k in range(lanes):
        frame[f"steps_lane_{k}"] = in_lane(lane, k).astype(np.int64)
    grouped = frame.groupby(keys, sort=True)
    out = grouped.agg(
        p=("p", "first"), preferred_lane=("preferred_lane", "first"),
        **{"return": ("_norm", "sum")}, raw_return=("reward", "sum"),
        general_raw_return=("general_reward", "sum"), specific_return=("specific_reward", "sum"),
        length=("t", "size"), crashed=("crashed", "any"), mean_speed=("_speed", "mean"),
        **{f"steps_lane_{k}": (f"steps_lane_{k}", "sum") for k in range(lanes)},
    ).reset_index()
    out["crashed"] = out["crashed"].astype(float)
    out["crash_rate"] = out["crashed"]
    held = scenario.held_out_lane
    max_steps = scenario.timing.max_steps
    out["held_out_abs"] = (out[f"steps_lane_{held}"] / max_steps if held is not None
                           else np.nan)
    out["max_steps"] = max_steps
    if "route" in frame:
        routes = frame.assign(_route=frame["route"].replace("", np.nan)).groupby(
            keys, sort=True).agg(preferred_route=("preferred_route", "first"),
                                 route_taken=("_route", "last")).reset_index(drop=True)
        out["preferred_route"] = routes["preferred_route"].to_numpy()
        out["route_taken"] = routes["route_taken"].fillna("").to_numpy()
        known = (out["preferred_route"] != "") & (out["route_taken"] != "")
        out["took_preferred"] = np.where(
            known, (out["route_taken"] == out["preferred_route"]).astype(float), np.nan)
    return out


def entropy_bits(occupancy: np.ndarray, axis: int = -1) -> np.ndarray:
    """Entropy in bits of occupancy shares along ``axis`` (0 log 0 = 0)."""
    p = np.asarray(occupancy, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(p > 0, -p * np.log2(np.where(p > 0, p, 1.0)), 0.0)
    return terms.sum(axis=axis)


def pooled_occupancy(episodes: pd.DataFrame, lanes: int) -> np.ndarray:
    """Steps in each SUMO lane / all steps, pooled over the vehicle-episodes."""
    steps = np.array([episodes[f"steps_lane_{k}"].sum() for k in range(lanes)], dtype=float)
    total = steps.sum()
    return steps / total if total > 0 else np.full(lanes, np.nan)


def standard_error(values: np.ndarray) -> float:
    """Standard error of the mean (ddof 1); NaN for fewer than two values."""
    values = np.asarray(values, dtype=float)
    values = values[~np.isnan(values)]
    return float(values.std(ddof=1) / np.sqrt(len(values))) if len(values) > 1 else np.nan


def bootstrap_interval(values: np.ndarray, seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap 95% interval of the mean (``scipy.stats.bootstrap``)."""
    values = np.asarray(values, dtype=float)
    values = values[~np.isnan(values)]
    if len(values) < 2:
        return np.nan, np.nan
    if np.all(values == values[0]):  # no spread: the interval is the value itself
        return float(values[0]), float(values[0])
    res = stats.bootstrap((values,), np.mean, confidence_level=0.95, method="percentile",
                          n_resamples=BOOTSTRAP_RESAMPLES, rng=np.random.default_rng(seed))
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def _entropy_interval(episodes: pd.DataFrame, lanes: int, seed: int = 0
                      ) -> tuple[float, float]:
    if len(episodes) < 2:
        return np.nan, np.nan
    data = tuple(episodes[f"steps_lane_{k}"].to_numpy(float) for k in range(lanes))

    def pooled_entropy(*steps, axis=-1):
        totals = np.stack([s.sum(axis=axis) for s in steps], axis=-1)
        return entropy_bits(totals / totals.sum(axis=-1, keepdims=True))

    res = stats.bootstrap(data, pooled_entropy, paired=True, vectorized=True,
                          confidence_level=0.95, method="percentile",
                          n_resamples=BOOTSTRAP_RESAMPLES, rng=np.random.default_rng(seed))
    low, high = res.confidence_interval
    return float(low), float(high)


def _clean(x: float) -> float | None:
    return None if x is None or not np.isfinite(x) else float(x)


def summarise_figure(episodes: pd.DataFrame, name: str) -> dict[str, Any]:
    """Mean, s.e. and bootstrap 95% interval of one per vehicle-episode column (JSON-ready;
    undefined values are None): one entry of ``summarise``."""
    values = episodes[name].to_numpy(float) if len(episodes) else np.array([])
    finite = values[~np.isnan(values)]
    low, high = bootstrap_interval(finite)
    return {"mean": _clean(finite.mean()) if len(finite) else None,
            "se": _clean(standard_error(finite)), "ci95": [_clean(low), _clean(high)]}


def summarise_lanes(episodes: pd.DataFrame, scenario: Scenario) -> dict[str, Any]:
    """The lane entries of ``summarise``: pooled occupancy in both numberings and its
    entropy with a bootstrap interval."""
    lanes = scenario.lanes
    occ = pooled_occupancy(episodes, lanes) if len(episodes) else np.full(lanes, np.nan)
    low, high = _entropy_interval(episodes, lanes)
    return {"lane_occupancy_sumo": [_clean(v) for v in occ],
            "lane_occupancy_paper": [_clean(occ[to_highway_lane(k, lanes)])
                                     for k in range(lanes)],
            "entropy_bits": {"mean": _clean(float(entropy_bits(occ))),
                             "ci95": [_clean(low), _clean(high)]}}


def summarise(episodes: pd.DataFrame, scenario: Scenario) -> dict[str, Any]:
    """Aggregates over vehicle-episodes (JSON-ready; undefined values are None)."""
    out: dict[str, Any] = {"vehicle_episodes": len(episodes)}
    for name in FIGURES:
        out[name] = summarise_figure(episodes, name)
    out |= summarise_lanes(episodes, scenario)
    out["held_out_lane_sumo"] = scenario.held_out_lane
    if "took_preferred" in episodes and scenario.network.split is not None:
        out["preferred_route_taken"] = summarise_figure(episodes, "took_preferred")
        past = episodes["route_taken"][episodes["route_taken"] != ""]
        out["route_share"] = {b: _clean(float((past == b).mean())) if len(past) else None
                              for b in scenario.network.split.branches}
    return out


def summarise_by(episodes: pd.DataFrame, scenario: Scenario, by: Sequence[str]
                 ) -> dict[str, Any]:
    """``summarise`` per group of ``by`` columns, keyed by the values joined with '/'."""
    return {"/".join(str(v) for v in (key if isinstance(key, tuple) else (key,))):
            summarise(group, scenario)
            for key, group in episodes.groupby(list(by), sort=True)}


def gaps_m(rows: pd.DataFrame | Iterable[dict[str, Any]], scenario: Scenario) -> np.ndarray:
    """Bumper gap (m) to the leader (``common.HeadwayReader.gap_m``, the one leader gap),
    read from each row's observation (the one its action was chosen from), for rows that
    saw one."""
    frame = as_frame(rows)
    obs_cfg = scenario.observation
    features = list(obs_cfg.features)
    if frame.empty or not set(HeadwayReader.GAP_FEATURES) <= set(features):
        return np.array([])
    obs = np.stack(frame["obs"].to_numpy()).reshape(len(frame), obs_cfg.vehicles,
                                                    len(features))
    gap = HeadwayReader(scenario, HeadwayReader.GAP_FEATURES).gap_m(obs)
    return gap[np.isfinite(gap)]


def format_pm(mean: float | None, se: float | None = None, digits: int = 2) -> str:
    """The one way a figure is printed: ``mean ± se`` (``mean`` alone without an s.e.,
    '-' where the mean is undefined: None or NaN)."""
    if mean is None or mean != mean:
        return "-"
    if se is None or se != se:
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} ± {se:.{digits}f}"


def format_figure(figure: dict[str, Any], digits: int = 2) -> str:
    """``format_pm`` of a ``summarise`` figure (its ``mean`` and ``se``)."""
    return format_pm(figure.get("mean"), figure.get("se"), digits)


EXPERT_BAR: dict[str, float] = {"own_lane": 0.7, "crash_rate": 0.35}
"""The demonstrators' expert bar: in its own lane at least 70% of its steps (pooled),
crashing in at most 35% of its episodes, and faster than the random policy."""


def own_lane_share(episodes: pd.DataFrame, lane: int) -> float:
    """Steps in SUMO lane ``lane`` / all steps, pooled over ``episodes``."""
    return float(episodes[f"steps_lane_{lane}"].sum() / episodes["length"].sum())


def expert_checks(own_lane: float | None, crash_rate: float | None,
                  mean_speed: float | None, random_speed: float | None) -> dict[str, bool]:
    """The expert bar's three checks for one driver and whether it passes all three."""
    checks = {"own_lane": (own_lane or 0.0) >= EXPERT_BAR["own_lane"],
              "crash_rate": crash_rate is not None and crash_rate <= EXPERT_BAR["crash_rate"],
              "faster_than_random": (mean_speed or 0.0) > (random_speed or 0.0)}
    return checks | {"expert": all(checks.values())}
