"""The Sensitivity check that opens every study report: can this benchmark tell a good
driver from a bad one, and are its demonstrators and its oracle good drivers?

A study's verdicts are only as good as its benchmark. On a reward where surviving is
worth most of a step (``4lane`` v3: collision -7 on a span of [-7, 1], so a surviving
step is worth 0.875 of the span and speed at most 0.125) a driver that slows to the
lowest target speed and holds its lane ties the best one, and "GRID reaches the oracle"
says nothing about driving. Per simulator that trained runs, from the runs' own
evaluation rows (the built-in references of ``evaluate.references``, the demonstrators,
the oracle control) and the demonstrators' stage's expert bar:

1. the reference ladder separates with disjoint 95% intervals: random < IDLE <
   overtaker and careful lane keeper < overtaker;
2. the crawler (``policies.builtin.Crawler``) returns at most ``CRAWLER_AT_MOST`` of
   the overtaker's;
3. the demonstrators are experts: every agent in its own lane for at least
   ``EXPERT_BAR["own_lane"]`` of its steps, crashing in at most
   ``EXPERT_BAR["crash_rate"]`` of its episodes (``rollout.metrics.EXPERT_BAR``), with a
   return above IDLE's and the crawler's (disjoint intervals);
4. the oracle (PPO on the true general reward, the generalists' budget) returns at least
   ``ORACLE_AT_LEAST`` of the overtaker's, greedy.

Ratios are of means; their interval is across runs (each run's ratio) where there are
several, else the bounds of the two figures' intervals (low / high, high / low). A ratio
threshold is judged on the ratio itself; an ordering only where the intervals separate.
The thresholds are the benchmark's definition, not fitted to any run.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from sumo_grid.report import statistics
from sumo_grid.report.statistics import Estimate
from sumo_grid.rollout.metrics import EXPERT_BAR
from sumo_grid.study import methods
from sumo_grid.study.layout import RunLayout

CRAWLER_AT_MOST = 0.75
"""The crawler's return may be at most this share of the overtaker's."""
ORACLE_AT_LEAST = 0.9
"""The oracle's greedy return must be at least this share of the overtaker's."""
LADDER: tuple[tuple[str, str], ...] = (("random", "idle"), ("idle", "overtaking"),
                                       ("careful", "overtaking"))
"""(worse, better) pairs of built-in references whose return intervals must separate."""
PASS, FAIL, UNMEASURED = "pass", "fail", "not measured"


@dataclass(frozen=True)
class Check:
    """One line of the check: what is asked, pass / fail / not measured, the figures."""

    name: str
    result: str
    figures: str

    def markdown(self) -> str:
        """One bullet: the result first."""
        return f"- **{self.result.upper()}**: {self.name}: {self.figures}"


def figure(e: Estimate, digits: int = 1) -> str:
    """A figure with its 95% interval and what it is over."""
    if e.mean is None:
        return "not measured"
    span = ("no interval" if e.low is None or e.high is None
            else f"[{e.low:.{digits}f}, {e.high:.{digits}f}]")
    return f"{e.mean:.{digits}f} {span} ({e.n} {e.over})"


def ladder_checks(returns: Mapping[str, Estimate], crawler_share: Estimate) -> list[Check]:
    """Lines 1 and 2: the ladder's orderings (``LADDER``) and the crawler's share of the
    overtaker's return (``crawler_share``, e.g. ``statistics.ratio``)."""
    out = []
    for lo, hi in LADDER:
        a, b = returns.get(hi), returns.get(lo)
        if a is None or b is None or a.mean is None or b.mean is None:
            result = UNMEASURED
        else:
            result = PASS if statistics.separated(a, b) > 0 else FAIL
        out.append(Check(f"{methods.label(lo)} < {methods.label(hi)} (disjoint intervals)",
                         result, f"{methods.label(lo)} "
                         f"{figure(b) if b else 'not evaluated'}, {methods.label(hi)} "
                         f"{figure(a) if a else 'not evaluated'}"))
    crawler, top = returns.get("crawler"), returns.get("overtaking")
    share = crawler_share.mean
    result = UNMEASURED if share is None else PASS if share <= CRAWLER_AT_MOST else FAIL
    out.append(Check(f"crawler's return at most {CRAWLER_AT_MOST} of the overtaker's", result,
                     f"{figure(crawler_share, 2)}; crawler "
                     f"{figure(crawler) if crawler else 'not evaluated'}, overtaker "
                     f"{figure(top) if top else 'not evaluated'}"))
    return out


def expert_check(label: str, own_lane: Mapping[str, float], crash: Mapping[str, float],
                 demo: Estimate, idle: Estimate, crawler: Estimate,
                 stage_bar: str | None = None) -> Check:
    """Line 3: every agent's own-lane share and crash rate against ``EXPERT_BAR``, and the
    demonstrators' return above IDLE's and the crawler's (disjoint intervals).
    ``stage_bar``: the demonstrators' stage's own verdict, shown beside."""
    if not own_lane or demo.mean is None:
        return Check(f"the demonstrators ({label}) are experts", UNMEASURED,
                     "no evaluation rows of the demonstrators in these runs")
    parts = {
        "own lane": all(v >= EXPERT_BAR["own_lane"] for v in own_lane.values()),
        "crash": all(v <= EXPERT_BAR["crash_rate"] for v in crash.values()),
        "above IDLE": statistics.separated(demo, idle) > 0,
        "above the crawler": statistics.separated(demo, crawler) > 0}
    agents = ", ".join(f"{a} {own_lane[a]:.2f} / {crash[a]:.2f}" for a in own_lane)
    failed = [k for k, ok in parts.items() if not ok]
    text = (f"own lane / crash rate per agent (bar >= {EXPERT_BAR['own_lane']} / <= "
            f"{EXPERT_BAR['crash_rate']}): {agents}; return {figure(demo)} against IDLE "
            f"{figure(idle)} and the crawler {figure(crawler)}"
            + (f"; fails on {', '.join(failed)}" if failed else "")
            + (f"; {stage_bar}" if stage_bar else ""))
    return Check(f"the demonstrators ({label}) are experts", FAIL if failed else PASS, text)


def oracle_check(share: Estimate, oracle: Estimate, overtaker: Estimate, mode: str,
                 others: str = "") -> Check:
    """Line 4: the oracle's share of the overtaker's return in ``mode`` (``others``: the
    other modes' figures, shown, not judged)."""
    name = f"oracle's {mode} return at least {ORACLE_AT_LEAST} of the overtaker's"
    if oracle.mean is None:
        return Check(name, UNMEASURED, "the oracle control was not trained in these runs "
                     "(generalist.controls)")
    result = PASS if share.mean is not None and share.mean >= ORACLE_AT_LEAST else FAIL
    return Check(name, result, f"{figure(share, 2)}; oracle {figure(oracle)}, overtaker "
                               f"{figure(overtaker)}{others}")


def verdict(checks: list[Check]) -> str:
    """``pass`` where every line passes, ``fail`` where any fails, else ``not measured``."""
    results = {c.result for c in checks}
    return FAIL if FAIL in results else PASS if results == {PASS} else UNMEASURED


def _per_run(rows: pd.DataFrame, scenario, runs: list[str]) -> np.ndarray:
    return statistics.per_run(rows, "return", scenario, runs)


def demonstrators_of(config: Mapping[str, Any]) -> tuple[str, str] | None:
    """The method whose evaluation rows are a run's demonstrators, and their name: the
    IPPO experts (``ippo``), or with ``record.demonstrators=drivers`` recorded at a last
    epsilon of 0 the overtaker (the same ``Overtaking`` driver per agent); None for
    drivers recorded with random actions (no evaluation rows are theirs)."""
    record = config.get("record", {})
    if str(record.get("demonstrators", "ippo")) != "drivers":
        return "ippo", "IPPO experts"
    if float((record.get("epsilons") or [0.0])[-1]) == 0.0:
        return "overtaking", "rule-based drivers (the overtaker per agent)"
    return None


def stage_bar(run_dir: Any, config: Mapping[str, Any]) -> str | None:
    """The demonstrators' stage's own expert verdict (ippo stage, or the record stage for
    the drivers), as text; None where it did not run."""
    drivers = str(config.get("record", {}).get("demonstrators", "ippo")) == "drivers"
    path = RunLayout(run_dir).metrics("record" if drivers else "ippo")
    if not path.is_file():
        return None
    import json

    metrics = json.loads(path.read_text())
    checks = (metrics.get("drivers") or {}).get("checks") if drivers else metrics.get("checks")
    if not checks or "expert" not in checks:
        return None
    stage = "record" if drivers else "ippo"
    return f"the {stage} stage's expert bar: {'passed' if checks['expert'] else 'failed'}"


def simulator_checks(data: pd.DataFrame, scenario, runs: list[Any]) -> list[Check]:
    """Every line for one simulator: ``data`` its home rows (policies trained and
    evaluated there and the references, the run's team), ``runs`` its runs (``dir``,
    ``info``)."""
    names = sorted(set(data["run"])) if "run" in data and len(data) else []
    modes = [m for m in ("greedy", "sampled") if m in set(data.get("mode", []))]
    refs = data[data["trained_in"] == "none"]
    refs = refs[refs["mode"] == modes[0]] if modes else refs  # references ignore the mode

    def est(rows: pd.DataFrame) -> Estimate:
        return statistics.estimate(rows, "return", scenario)

    returns = {m: est(refs[refs["method"] == m]) for m in set(refs["method"])}
    empty = Estimate(None, None, None, 0, statistics.RUNS)
    top = returns.get("overtaking", empty)
    top_runs = _per_run(refs[refs["method"] == "overtaking"], scenario, names)
    crawl = refs[refs["method"] == "crawler"]
    out = ladder_checks(returns, statistics.ratio(returns.get("crawler", empty), top,
                                       (_per_run(crawl, scenario, names), top_runs)))
    config = runs[0].info.get("config", {}) if runs else {}
    found = demonstrators_of(config)
    label = found[1] if found else "rule-based drivers with random actions"
    demo = data[data["method"] == found[0]] if found else data.iloc[:0]
    demo = demo[demo["mode"] == modes[0]] if modes else demo
    preferred = {a.name: a.preferred_lane for a in scenario.population.agents}
    own, crash = {}, {}
    for agent, rows in demo.groupby("vehicle"):
        lane = preferred.get(agent)
        if lane is None:
            continue
        shares = [r[f"steps_lane_{lane}"].sum() / max(r["length"].sum(), 1)
                  for _, r in rows.groupby("run")]
        own[agent] = float(np.mean(shares))
        crash[agent] = float(np.mean([r["crashed"].mean() for _, r in rows.groupby("run")]))
    bars = [b for r in runs if (b := stage_bar(r.dir, r.info.get("config", {})))]
    out.append(expert_check(label, own, crash, est(demo), returns.get("idle", empty),
                            returns.get("crawler", empty),
                            "; ".join(dict.fromkeys(bars)) or None))
    oracle = data[data["policy"] == "oracle"]
    shares = {}
    for mode in modes or ["greedy"]:
        mine = oracle[oracle["mode"] == mode]
        shares[mode] = (est(mine), statistics.ratio(est(mine), top,
                                         (_per_run(mine, scenario, names), top_runs)))
    first, *rest = list(shares)
    others = "".join(f"; {m}: {figure(shares[m][1], 2)} (shown, not judged)" for m in rest
                     if shares[m][0].mean is not None)
    out.append(oracle_check(shares[first][1], shares[first][0], top, first, others))
    return out


def section(runs: list[Any], home_rows: Mapping[str, pd.DataFrame], scenario) -> list[str]:
    """The report's opening section: per simulator (``home_rows``: simulator -> its home
    rows with the run's team), every line, and one plain sentence of the study's result.
    ``runs``: the report's runs (``simulator``, ``dir``, ``info``)."""
    lines = ["## Sensitivity", "",
             "Can this benchmark tell a good driver from a bad one, and are the "
             "demonstrators and the oracle good drivers? Return per vehicle-episode, the "
             "true general reward normalised to [0, 1] per step; figures with their 95% "
             f"interval. Thresholds: crawler at most {CRAWLER_AT_MOST} of the overtaker, "
             f"oracle at least {ORACLE_AT_LEAST} of it, the demonstrators' expert bar own "
             f"lane >= {EXPERT_BAR['own_lane']} and crash rate <= "
             f"{EXPERT_BAR['crash_rate']} per agent.", ""]
    failed, unmeasured = [], []
    for sim, data in home_rows.items():
        checks = simulator_checks(data, scenario, [r for r in runs if r.simulator == sim])
        result = verdict(checks)
        names = ", ".join(c.name for c in checks if c.result == result)
        (failed if result == FAIL else unmeasured if result == UNMEASURED else []).append(
            f"{sim} ({names})")
        lines += [f"### {sim}: {result.upper()}", "", *[c.markdown() for c in checks], ""]
    if failed:
        lines.insert(2, f"**This study fails the Sensitivity check** in {'; '.join(failed)}. "
                        "Its claims below are judged on a benchmark that does not show that "
                        "it separates good driving from bad, or whose demonstrators or "
                        "oracle do not drive well: read their verdicts as statements about "
                        "this benchmark and budget, not about the methods.\n")
    elif unmeasured:
        lines.insert(2, "**This study's Sensitivity check is incomplete**: not measured in "
                        f"{'; '.join(unmeasured)}. Evaluate the crawler and the other "
                        "references (evaluate.references) and train the oracle "
                        "(generalist.controls) to complete it.\n")
    else:
        lines.insert(2, "This study passes the Sensitivity check in every simulator.\n")
    return lines
