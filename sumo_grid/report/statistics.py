"""The statistics of every report table: one figure of one policy, estimated from one run
or from several runs of the same simulator.

- Several runs: the figure is computed PER RUN (a run's mean over its vehicle-episodes,
  its pooled lane occupancy and entropy), then reported as the mean over runs with a 95%
  percentile bootstrap interval across runs (``scipy.stats.bootstrap``, seeded: the same
  runs give the same table) and the interquartile mean (IQM), rliable's definition: the
  25%-trimmed mean (``scipy.stats.trim_mean``). The runs, not the vehicle-episodes, are the
  independent units: vehicles of one run share its demonstrators and its GRID model.
  With 3 runs the bootstrap has 10 distinct resample means, so the interval is the range
  of a handful of values and an ordering it supports is coarse; the IQM of 3 values
  trims nothing and equals the mean (it is shown from 4 runs on).
- One run: the mean ± s.e. over its vehicle-episodes with the percentile bootstrap
  interval over them (``metrics.summarise``, as the stage tables), marked as such.

scipy rather than rliable: rliable pulls arch and statsmodels for what is a bootstrap
and a trimmed mean here, both in scipy already.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats

from sumo_grid.envs.common import to_highway_lane
from sumo_grid.rollout import metrics
from sumo_grid.rollout.metrics import format_pm

CONFIDENCE = 0.95
RESAMPLES = 10_000
SEED = 0
"""Seed of the bootstrap across runs (fixed: tables are deterministic)."""
IQM_FROM_RUNS = 4
"""The IQM is reported from this many runs on (below it trims nothing)."""
RUNS = "runs"
EPISODES = "vehicle-episodes"


@dataclass(frozen=True)
class Estimate:
    """One figure: mean, 95% interval [low, high], IQM, over ``n`` units of ``over``
    (``RUNS`` or ``EPISODES``); ``se`` only over vehicle-episodes."""

    mean: float | None
    low: float | None
    high: float | None
    n: int
    over: str
    iqm: float | None = None
    se: float | None = None

    def cell(self, digits: int = 1) -> str:
        """Across runs ``mean [low, high]`` (with ``(IQM x)`` from ``IQM_FROM_RUNS`` runs);
        within a run ``mean ± se`` (``format_pm``)."""
        if self.over == EPISODES or self.mean is None:
            return format_pm(self.mean, self.se, digits)
        if self.low is None or self.high is None:
            return format_pm(self.mean, None, digits)
        text = f"{self.mean:.{digits}f} [{self.low:.{digits}f}, {self.high:.{digits}f}]"
        if self.n >= IQM_FROM_RUNS and self.iqm is not None:
            text += f" (IQM {self.iqm:.{digits}f})"
        return text

    def as_dict(self, prefix: str) -> dict[str, Any]:
        """Flat columns for a table's CSV: ``prefix``, ``prefix_low`` and so on."""
        return {prefix: self.mean, f"{prefix}_low": self.low, f"{prefix}_high": self.high,
                f"{prefix}_se": self.se, f"{prefix}_iqm": self.iqm, f"{prefix}_n": self.n,
                f"{prefix}_over": self.over}


def _clean(x: Any) -> float | None:
    return None if x is None or not np.isfinite(x) else float(x)


def iqm(values: np.ndarray) -> float | None:
    """Interquartile mean: the 25%-trimmed mean (rliable's IQM)."""
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    return _clean(stats.trim_mean(values, 0.25)) if len(values) else None


def across_runs(values: np.ndarray | list[float]) -> Estimate:
    """Mean over runs, percentile bootstrap 95% interval across runs (seeded ``SEED``,
    ``RESAMPLES``) and IQM, of one figure computed per run (NaN runs left out)."""
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    n = len(values)
    if n == 0:
        return Estimate(None, None, None, 0, RUNS)
    mean = float(values.mean())
    if n == 1:
        return Estimate(mean, None, None, 1, RUNS, iqm(values))
    if np.all(values == values[0]):  # no spread: the interval is the value itself
        low = high = float(values[0])
    else:
        res = stats.bootstrap((values,), np.mean, confidence_level=CONFIDENCE,
                              method="percentile", n_resamples=RESAMPLES,
                              rng=np.random.default_rng(SEED))
        low, high = float(res.confidence_interval.low), float(res.confidence_interval.high)
    return Estimate(mean, low, high, n, RUNS, iqm(values))


def run_value(episodes: pd.DataFrame, figure: str, scenario) -> float:
    """One run's figure from its vehicle-episodes: the mean of a ``metrics.FIGURES``
    column, ``entropy_bits`` of the pooled lane occupancy, or ``occupancy_paper_<k>``
    (the pooled share of paper lane k)."""
    if not len(episodes):
        return np.nan
    if figure == "entropy_bits" or figure.startswith("occupancy_paper_"):
        occ = metrics.pooled_occupancy(episodes, scenario.lanes)
        if figure == "entropy_bits":
            return float(metrics.entropy_bits(occ))
        k = int(figure.rsplit("_", 1)[1])
        return float(occ[to_highway_lane(k, scenario.lanes)])
    values = episodes[figure].to_numpy(float)
    values = values[np.isfinite(values)]
    return float(values.mean()) if len(values) else np.nan


def per_run(episodes: pd.DataFrame, figure: str, scenario, runs: list[str] | None = None
            ) -> np.ndarray:
    """``run_value`` of each run (column ``run``; ``runs``: their order, default sorted)."""
    names = sorted(set(episodes["run"])) if runs is None else runs
    return np.array([run_value(episodes[episodes["run"] == r], figure, scenario)
                     for r in names], dtype=float)


def within_run(episodes: pd.DataFrame, figure: str, scenario,
               summary: dict[str, Any] | None = None) -> Estimate:
    """Mean ± s.e. and bootstrap interval over one run's vehicle-episodes
    (``metrics.summarise``; pass ``summary`` when it is already computed)."""
    if not len(episodes):
        return Estimate(None, None, None, 0, EPISODES)
    if figure.startswith("occupancy_paper_"):
        if summary is None:
            share = run_value(episodes, figure, scenario)
            share = float(share) if np.isfinite(share) else None
        else:
            share = summary["lane_occupancy_paper"][int(figure.rsplit("_", 1)[1])]
        return Estimate(share, None, None, len(episodes), EPISODES)
    if summary is None:  # only the entry asked for: each bootstrap costs milliseconds
        summary = (metrics.summarise_lanes(episodes, scenario) if figure == "entropy_bits"
                   else {figure: metrics.summarise_figure(episodes, figure)})
    f = summary[figure]
    low, high = f.get("ci95", [None, None])
    return Estimate(f.get("mean"), low, high, len(episodes), EPISODES, se=f.get("se"))


def estimate(episodes: pd.DataFrame, figure: str, scenario,
             summary: dict[str, Any] | None = None) -> Estimate:
    """The report's estimate of ``figure`` over ``episodes`` (column ``run``): across
    runs when they come from several runs, within the run otherwise."""
    if "run" in episodes and episodes["run"].nunique() > 1:
        return across_runs(per_run(episodes, figure, scenario))
    return within_run(episodes, figure, scenario, summary)


def ratio_across(numerator: np.ndarray, denominator: np.ndarray) -> Estimate:
    """mean(numerator) / mean(denominator) over paired units (the same seeds in two
    simulators), with a percentile bootstrap 95% interval that resamples the pairs
    (seeded ``SEED``, ``RESAMPLES``): a transfer ratio and how sure it is. Pairs with a
    NaN are left out; no ratio where the denominator's mean is 0."""
    a, b = np.asarray(numerator, dtype=float), np.asarray(denominator, dtype=float)
    keep = np.isfinite(a) & np.isfinite(b)
    a, b = a[keep], b[keep]
    n = len(a)
    if n == 0 or b.mean() == 0:
        return Estimate(None, None, None, n, EPISODES)
    ratio = float(a.mean() / b.mean())
    if n == 1:
        return Estimate(ratio, None, None, 1, EPISODES)

    def statistic(x, y, axis=-1):
        return x.mean(axis=axis) / y.mean(axis=axis)

    with np.errstate(divide="ignore", invalid="ignore"):
        res = stats.bootstrap((a, b), statistic, paired=True, vectorized=True,
                              confidence_level=CONFIDENCE, method="percentile",
                              n_resamples=RESAMPLES, rng=np.random.default_rng(SEED))
    low, high = _clean(res.confidence_interval.low), _clean(res.confidence_interval.high)
    return Estimate(ratio, low, high, n, EPISODES)


def separated(a: Estimate, b: Estimate) -> int:
    """+1 where ``a``'s interval lies wholly above ``b``'s, -1 wholly below, 0 where they
    overlap or either has none (no ordering is called then)."""
    if None in (a.low, a.high, b.low, b.high):
        return 0
    if a.low > b.high:
        return 1
    if a.high < b.low:
        return -1
    return 0


def ratio(a: Estimate, b: Estimate,
          per_run: tuple[np.ndarray, np.ndarray] | None = None) -> Estimate:
    """a / b: across runs from each run's ratio where ``per_run`` holds two or more runs'
    (numerator, denominator) values, else the ratio of the means between the bounds of
    the two intervals (a.low / b.high, a.high / b.low); None where b is not positive."""
    if per_run is not None and len(per_run[0]) > 1:
        num, den = (np.asarray(v, dtype=float) for v in per_run)
        with np.errstate(divide="ignore", invalid="ignore"):
            return across_runs(np.where(den > 0, num / den, np.nan))
    if a.mean is None or b.mean is None or b.mean <= 0:
        return Estimate(None, None, None, 0, a.over)
    bounded = None not in (a.low, a.high, b.low, b.high) and b.low > 0
    return Estimate(a.mean / b.mean, a.low / b.high if bounded else None,
                    a.high / b.low if bounded else None, a.n, a.over)


def describe(n_runs: int) -> str:
    """What the report's ± and [low, high] mean for ``n_runs`` runs (one sentence)."""
    if n_runs > 1:
        coarse = (f" With {n_runs} runs a bootstrap interval is the spread of {n_runs} "
                  "numbers: an ordering it supports is coarse, and one it does not is not "
                  "evidence of no difference." if n_runs <= 3 else "")
        iqm_note = ("" if n_runs >= IQM_FROM_RUNS else
                    f" The IQM (25%-trimmed mean) equals the mean below {IQM_FROM_RUNS} runs "
                    "and is not shown.")
        return (f"Figures are computed per run and reported as the mean over the {n_runs} "
                "runs of a simulator with a 95% percentile bootstrap interval across runs "
                f"[low, high].{iqm_note}{coarse}")
    return ("One run: figures are the mean ± s.e. over its vehicle-episodes (intervals: "
            "95% percentile bootstrap over vehicle-episodes, which share the run's "
            "demonstrators and models, so they understate the spread between runs).")
