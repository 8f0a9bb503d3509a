"""The paper's claims, each with a verdict from the runs: ``reproduced``, ``refuted`` or
``inconclusive``, the figures and intervals behind it, the evaluation mode and the budget.

The rules are data: a claim is one or more comparisons of ``statistics.Estimate``s, and
a comparison is called only where the intervals separate (``statistics.separated``):

- ``compare(a, b)`` (claim: a > b): reproduced where a's interval lies wholly above b's,
  refuted where wholly below, inconclusive where they overlap or either has none;
- ``against(e, threshold)`` (claim: e > threshold, or < with ``above=False``): the same
  with a point;
- ``combine``: a claim of several parts is reproduced where every part is, refuted where
  any part is, inconclusive otherwise.

The claims (Chang et al. 2026): R_g rewards speed and penalises collisions (the grid
stage's ``pearson_speed`` above 0 and ``collision_gap_matched`` below 0, per run); lane
preferences land in R_s (``pearson_specific`` above 0 and R_g's ``lane_bias`` below the
pooled regression's); the GRID generalist's lane entropy near 2 bits (at least
``ENTROPY_NEAR_2``) and its episodes longer than BC's and AIRL's; GRID fine-tunes to the
held-out lane best (its held-out-lane absolute occupancy above every other fine-tuned
policy's); generalist pretraining beats the Right Specialist (the fine-tuned GRID's
return above the Right Specialist's).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from sumo_grid.report import statistics
from sumo_grid.report.statistics import Estimate
from sumo_grid.study import methods

REPRODUCED, REFUTED, INCONCLUSIVE = "reproduced", "refuted", "inconclusive"
ENTROPY_NEAR_2 = 1.9
"""Bits: 'near 2 bits' (uniform over 4 lanes) means at least this (the generalist
stage's target)."""


@dataclass
class Claim:
    """One claim's verdict and what it rests on."""

    claim: str
    verdict: str
    evidence: list[str] = field(default_factory=list)
    mode: str = "-"

    def markdown(self) -> str:
        """One bullet: the claim, its verdict and mode, the evidence below it."""
        lines = [f"- **{self.claim}**: {self.verdict} (mode: {self.mode})"]
        return "\n".join(lines + [f"  - {e}" for e in self.evidence])


def compare(a: Estimate, b: Estimate) -> str:
    """Verdict of 'a > b' (see the module docstring)."""
    side = statistics.separated(a, b)
    return REPRODUCED if side > 0 else REFUTED if side < 0 else INCONCLUSIVE


def against(e: Estimate, threshold: float, above: bool = True) -> str:
    """Verdict of 'e > threshold' (``above``) or 'e < threshold'."""
    point = Estimate(threshold, threshold, threshold, 1, statistics.RUNS)
    return compare(e, point) if above else compare(point, e)


def combine(verdicts: list[str]) -> str:
    """Every part reproduced: reproduced; any refuted: refuted; else inconclusive."""
    if verdicts and all(v == REPRODUCED for v in verdicts):
        return REPRODUCED
    return REFUTED if REFUTED in verdicts else INCONCLUSIVE


def interval(e: Estimate, digits: int = 2) -> str:
    """A figure with its interval and what it is over, for the evidence lines."""
    if e.mean is None:
        return "not measured"
    span = ("no interval" if e.low is None or e.high is None
            else f"95% interval [{e.low:.{digits}f}, {e.high:.{digits}f}]")
    over = e.over if e.n != 1 else e.over.removesuffix("s")
    return f"{e.mean:.{digits}f} ({span}, {e.n} {over})"


def reward_claims(grid: list[dict]) -> list[Claim]:
    """The two claims on the learned reward, from each run's grid stage metrics."""
    def est(key: str) -> Estimate:
        return statistics.across_runs([np.nan if m.get(key) is None else m[key] for m in grid])

    speed, matched, raw = est("pearson_speed"), est("collision_gap_matched"), est("collision_gap")
    truth, truth_speed = est("collision_gap_matched_truth"), est("pearson_speed_truth")
    out = [Claim("R_g rewards speed and penalises collisions",
                 combine([against(speed, 0.0), against(matched, 0.0, above=False)]),
                 [f"Pearson r of R_g with speed (rows without a crash): {interval(speed)}; "
                  f"the true general reward's own: {interval(truth_speed)}",
                  f"speed-matched collision response of R_g (crash minus other rows, same "
                  f"speed band): {interval(matched, 3)}; raw gap {interval(raw, 3)}; the "
                  f"truth's matched response {interval(truth, 3)}"], "recordings")]
    spec, bias, pooled = est("pearson_specific"), est("lane_bias"), est("pooled_lane_bias")
    out.append(Claim("Lane preferences land in R_s",
                     combine([against(spec, 0.0), compare(pooled, bias)]),
                     [f"Pearson r of R_s with the true specific (lane) reward: "
                      f"{interval(spec)}",
                      f"lane bias of R_g {interval(bias)} against the pooled (s, a) "
                      f"regression's {interval(pooled)} (lower: less lane preference left "
                      "in R_g)"], "recordings"))
    return out


Lookup = Callable[[str, str, str], Estimate]
"""(policy, figure, mode) -> its estimate in the home simulator with the run's team."""


def policy_claims(get: Lookup, modes: list[str]) -> list[Claim]:
    """The claims on the policies, one per mode."""
    out = []
    tuned = [m.name for m in methods.of_kind("finetune") if m.finetune_key]
    baselines = methods.trained_by("baselines")
    for mode in modes:
        ent = get("generalist", "entropy_bits", mode)
        length = get("generalist", "length", mode)
        base = {m.label: get(m.name, "length", mode) for m in baselines}
        theirs = " and ".join(label + "'s" for label in base)
        out.append(Claim(
            "The GRID generalist's lane entropy is near 2 bits and its episodes are longer "
            f"than {theirs}",
            combine([against(ent, ENTROPY_NEAR_2),
                     *(compare(length, e) for e in base.values())]),
            [f"entropy {interval(ent)} against {ENTROPY_NEAR_2} bits",
             f"length: GRID {interval(length, 1)}, "
             + ", ".join(f"{b} {interval(e, 1)}" for b, e in base.items())], mode))
        grid = get("finetune/grid", "held_out_abs", mode)
        others = {n: get(n, "held_out_abs", mode) for n in tuned if n != "finetune/grid"}
        others = {n: e for n, e in others.items() if e.mean is not None}
        out.append(Claim(
            "GRID fine-tunes to the held-out lane best",
            combine([compare(grid, e) for e in others.values()]) if others else INCONCLUSIVE,
            [f"held-out-lane absolute occupancy: GRID {interval(grid, 3)}"]
            + [f"{methods.label(n)} {interval(e, 3)}" for n, e in others.items()], mode))
        g, r = get("finetune/grid", "return", mode), get("finetune/right", "return", mode)
        out.append(Claim("Generalist pretraining beats the Right Specialist",
                         compare(g, r),
                         [f"return after fine-tuning: GRID {interval(g, 1)}, Right "
                          f"Specialist {interval(r, 1)}"], mode))
    return out


def side_by_side(found: dict[str, list[Claim]], across: str = "simulators",
                 where: str = "Each claim's verdict where the policies were trained and "
                              "evaluated in the same simulator (the figures are in the "
                              "sections above).") -> list[str]:
    """Markdown: each claim's verdict in every group (a simulator that trained runs, or
    a population of demonstrators in a simulator) side by side, with where it holds;
    below it the figures of every claim whose verdicts differ."""
    groups = list(found)
    rows, differing = [], []
    keys = list(dict.fromkeys((c.claim, c.mode) for g in groups for c in found[g]))
    for claim, mode in keys:
        by_group = {g: next((c for c in found[g] if (c.claim, c.mode) == (claim, mode)),
                            None) for g in groups}
        verdicts = {g: c.verdict if c else "not assessed" for g, c in by_group.items()}
        if len(set(verdicts.values())) == 1:
            holds = f"{verdicts[groups[0]]} in both" if len(groups) == 2 else \
                f"{verdicts[groups[0]]} in all"
        else:
            reproduced = [g for g in groups if verdicts[g] == REPRODUCED]
            holds = (f"reproduced in {' and '.join(reproduced)} only" if reproduced
                     else "differs")
            differing.append((claim, mode, by_group))
        rows.append({"claim": claim, "mode": mode, **verdicts, f"across {across}": holds})
    lines = [f"### Across {across}", "", where, "",
             pd.DataFrame(rows).to_markdown(index=False), ""]
    for claim, mode, by_group in differing:
        lines.append(f"- **{claim}** ({mode}) differs between the {across}:")
        for g, c in by_group.items():
            evidence = "; ".join(c.evidence) if c else "not assessed"
            lines.append(f"  - {g}: {c.verdict if c else '-'}: {evidence}")
    return [*lines, ""] if differing else lines


def gap_decomposition(episodes: pd.DataFrame, scenario, mode: str) -> list[str]:
    """GRID against the oracle, the ceiling and the pooled regression, mode ``mode``:
    each return, the differences oracle - GRID (the whole gap), oracle - ceiling ((s, a)
    representability) and ceiling - GRID (disentanglement), pooled - GRID, and GRID /
    oracle; per run where there are several. ``episodes``: the home simulator's
    vehicle-episodes with the run's team (columns ``policy``, ``mode``, ``run``)."""
    here = episodes[episodes["mode"] == mode]
    controls = [m.name for m in methods.controls()]
    present = [c for c in controls if (here["policy"] == c).any()]
    if not present:
        return [f"The controls ({', '.join(controls)}) were not trained in these runs: no "
                "gap decomposition."]
    names = ["generalist", *present]
    runs = sorted(set(here["run"]))
    per = {n: statistics.per_run(here[here["policy"] == n], "return", scenario, runs)
           for n in names}
    several = len(runs) > 1

    def est(values: np.ndarray, name: str | None = None) -> Estimate:
        if several:
            return statistics.across_runs(values)
        if name is not None:
            return statistics.estimate(here[here["policy"] == name], "return", scenario)
        return Estimate(float(values[0]) if np.isfinite(values[0]) else None, None, None,
                        1, statistics.RUNS)

    lines = [f"- {methods.label(n)} return: {interval(est(per[n], n), 1)}" for n in names]
    diffs = [("oracle", "generalist", "whole gap (oracle - GRID)"),
             ("oracle", "ceiling", "(s, a) representability (oracle - ceiling)"),
             ("ceiling", "generalist", "disentanglement (ceiling - GRID)"),
             ("pooled", "generalist", "without disentanglement (pooled - GRID)")]
    for a, b, title in diffs:
        if a in per and b in per:
            lines.append(f"- {title}: {interval(est(per[a] - per[b]), 1)}")
    if "oracle" in per:
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = est(np.where(per["oracle"] != 0, per["generalist"] / per["oracle"],
                                 np.nan))
        lines.append(f"- GRID / oracle return: {interval(ratio, 2)}")
    return lines
