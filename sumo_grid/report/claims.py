"""The paper's claims, each with a verdict from the runs: ``reproduced``, ``refuted`` or
``inconclusive``, the paper's figure beside it, the figures and intervals behind it, the
evaluation mode and the budget.

The rules are data: a claim is one or more comparisons of ``statistics.Estimate``s, and
a comparison is called only where the intervals separate (``statistics.separated``):

- ``compare(a, b)`` (claim: a > b): reproduced where a's interval lies wholly above b's,
  refuted where wholly below, inconclusive where they overlap or either has none;
- ``against(e, threshold)`` (claim: e > threshold, or < with ``above=False``): the same
  with a point;
- ``combine``: a claim of several parts is reproduced where every part is, refuted where
  any part is, inconclusive otherwise.

The claims (Chang et al. 2026, arXiv:2606.18537; its Table 1 figures are the methods'
``published`` records in ``study.methods``, highway-env, 3 vehicles, 50 seeds):

- on the learned reward, per run's grid stage: R_g rewards speed (``pearson_speed`` above
  0); R_g penalises collisions (``collision_gap_matched`` below 0); lane preferences land
  in R_s (``pearson_specific`` above 0 and R_g's ``lane_bias`` below the pooled
  regression's);
- on the generalists, per mode: GRID's return above BC's and above AIRL's, and its
  episodes longer than BC's and AIRL's (each with GRID / baseline as a ratio beside the
  paper's +16.4% and +20.5% return, +19.6% and +24.7% length); GRID's episodes longer than
  the demonstrators' (the paper: 37.9 against its IPPO experts' 33.0 steps); GRID's lane
  entropy near 2 bits (at least ``ENTROPY_NEAR_2``) and at least the oracle's own (the
  true general reward has no lane term either); BC's and AIRL's most-occupied lane is
  paper lane 1 (``PAPER_MOST_OCCUPIED``); AIRL's return below BC's;
- on fine-tuning to the held-out lane, per mode: the fine-tuned GRID's held-out-lane
  occupancy, return and length each above BC's, AIRL's, the Right and the Wrong
  Specialist's; the fine-tuned GRID and BC both above the Right Specialist on the
  held-out lane; the Wrong Specialist above BC and AIRL there, and below GRID;
  generalist pretraining beats the Right Specialist (the fine-tuned GRID's return above
  the Right Specialist's).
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
PAPER_MOST_OCCUPIED: dict[str, tuple[int, float]] = {"bc": (1, 0.361), "airl": (1, 0.375)}
"""The paper's lane bias of the baselines: (most-occupied paper lane, its share of the
steps), BC 36.1% and AIRL 37.5% in lane 1 (Chang et al. 2026, lane occupancy of Table 1's
generalists)."""


@dataclass
class Claim:
    """One claim's verdict and what it rests on."""

    claim: str
    verdict: str
    evidence: list[str] = field(default_factory=list)
    mode: str = "-"
    paper: str = "-"
    """The paper's figure for it (``-`` where the paper states it without one)."""
    figures: dict[str, Estimate] = field(default_factory=dict)
    """The estimates the verdict compares, by what they are (the claim's subject
    first): what a reader of several runs' claims (``analysis.budget_ladder``) plots."""

    def markdown(self) -> str:
        """One bullet: the claim, the paper's figure, its verdict and mode, the evidence
        below it."""
        lines = [f"- **{self.claim}** (paper: {self.paper}): {self.verdict} "
                 f"(mode: {self.mode})"]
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
    """The three claims on the learned reward, from each run's grid stage metrics."""
    def est(key: str) -> Estimate:
        return statistics.across_runs([np.nan if m.get(key) is None else m[key] for m in grid])

    speed, matched, raw = est("pearson_speed"), est("collision_gap_matched"), est("collision_gap")
    truth, truth_speed = est("collision_gap_matched_truth"), est("pearson_speed_truth")
    out = [Claim("R_g rewards speed", against(speed, 0.0),
                 [f"Pearson r of R_g with speed (rows without a crash): {interval(speed)}; "
                  f"the true general reward's own: {interval(truth_speed)}"], "recordings",
                 "stated, no figure", {"R_g, speed r": speed, "truth, speed r": truth_speed}),
           Claim("R_g penalises collisions", against(matched, 0.0, above=False),
                 [f"speed-matched collision response of R_g (crash minus other rows, same "
                  f"speed band): {interval(matched, 3)}; raw gap {interval(raw, 3)}; the "
                  f"truth's matched response {interval(truth, 3)}"], "recordings",
                 "stated, no figure", {"R_g, matched response": matched,
                                       "truth, matched response": truth})]
    spec, bias, pooled = est("pearson_specific"), est("lane_bias"), est("pooled_lane_bias")
    out.append(Claim("Lane preferences land in R_s",
                     combine([against(spec, 0.0), compare(pooled, bias)]),
                     [f"Pearson r of R_s with the true specific (lane) reward: "
                      f"{interval(spec)}",
                      f"lane bias of R_g {interval(bias)} against the pooled (s, a) "
                      f"regression's {interval(pooled)} (lower: less lane preference left "
                      "in R_g)"], "recordings", "stated, no figure",
                     {"R_s, lane r": spec, "R_g, lane bias": bias,
                      "pooled, lane bias": pooled}))
    return out


def paper_figure(method: str, figure: str) -> float | None:
    """The paper's Table 1 mean of ``method``'s ``figure`` (None where it has none)."""
    record = methods.METHODS.get(method)
    return record.published[figure][0] if record and figure in record.published else None


def paper_pair(a: str, b: str, figure: str, digits: int = 1) -> str:
    """The paper's figures of two methods and a over b as a percentage, e.g.
    ``34.7 vs 29.8: +16.4%``."""
    pa, pb = paper_figure(a, figure), paper_figure(b, figure)
    if pa is None or pb is None:
        return "-"
    return f"{pa:.{digits}f} vs {pb:.{digits}f}: {100 * (pa / pb - 1):+.1f}%"


def ratio_line(a: Estimate, b: Estimate, names: tuple[str, str], figure: str,
               paper: float | None) -> str:
    """Evidence: a / b with its interval (``statistics.ratio``) beside the paper's ratio,
    and whether our interval holds the paper's."""
    r = statistics.ratio(a, b)
    text = f"{names[0]} / {names[1]} {figure}: {interval(r, 3)}"
    if paper is not None:
        if r.low is None or r.high is None:
            text += f"; the paper's {paper:.3f} (no interval here to hold it)"
        else:
            text += (f"; the paper's {paper:.3f} is "
                     f"{'inside' if r.low <= paper <= r.high else 'outside'} it")
    return text


Lookup = Callable[[str, str, str], Estimate]
"""(policy, figure, mode) -> its estimate in the home simulator with the run's team
(policy: a policy or a method name: ``ippo`` for the IPPO experts, a reference's name)."""


def headline_claims(get: Lookup, mode: str, demonstrators: tuple[str, str] | None,
                    lanes: int) -> list[Claim]:
    """The generalists' claims in ``mode``: return and length against BC and AIRL,
    length against the demonstrators (``(method name, label)``, None where the run has
    none), lane entropy, BC's and AIRL's most-occupied lane, AIRL against BC."""
    out = []
    baselines = [m.name for m in methods.trained_by("baselines")]  # a new one joins here
    for figure, claim, digits in (("return", "GRID's return is above {}'s", 1),
                                  ("length", "GRID's episodes are longer than {}'s", 1)):
        grid = get("generalist", figure, mode)
        for other in baselines:
            theirs = get(other, figure, mode)
            pa, pb = paper_figure("generalist", figure), paper_figure(other, figure)
            out.append(Claim(
                claim.format(methods.label(other)), compare(grid, theirs),
                [f"{figure}: GRID {interval(grid, digits)}, {methods.label(other)} "
                 f"{interval(theirs, digits)}",
                 ratio_line(grid, theirs, ("GRID", methods.label(other)), figure,
                            pa / pb if pa and pb else None)], mode,
                paper_pair("generalist", other, figure),
                {"GRID": grid, methods.label(other): theirs}))
    grid_len = get("generalist", "length", mode)
    paper_demo = paper_figure("ippo", "length")
    if demonstrators is None:
        out.append(Claim("GRID's episodes are longer than the demonstrators'", INCONCLUSIVE,
                         ["the runs have no evaluation rows of their demonstrators"], mode,
                         f"37.9 vs {paper_demo}", {"GRID": grid_len}))
    else:
        name, who = demonstrators
        demo = get(name, "length", mode)
        out.append(Claim(
            "GRID's episodes are longer than the demonstrators'", compare(grid_len, demo),
            [f"length: GRID {interval(grid_len, 1)}, {who} {interval(demo, 1)}",
             ratio_line(grid_len, demo, ("GRID", who), "length",
                        (paper_figure("generalist", "length") or 0) / paper_demo
                        if paper_demo else None)], mode,
            f"{paper_figure('generalist', 'length')} vs the IPPO experts' {paper_demo}",
            {"GRID": grid_len, who: demo}))
    ent, oracle = get("generalist", "entropy_bits", mode), get("oracle", "entropy_bits", mode)
    paper_ent = paper_figure("generalist", "entropy_bits")
    out.append(Claim("GRID's lane entropy is near 2 bits", against(ent, ENTROPY_NEAR_2),
                     [f"entropy {interval(ent)} against {ENTROPY_NEAR_2} bits"], mode,
                     f"{paper_ent} bits", {"GRID": ent}))
    out.append(Claim("GRID's lane entropy is at least the oracle's",
                     compare(ent, oracle) if oracle.mean is not None else INCONCLUSIVE,
                     [f"entropy: GRID {interval(ent)}, oracle (PPO on the true general "
                      f"reward, which has no lane term) {interval(oracle)}"], mode,
                     f"{paper_ent} bits; no oracle in the paper",
                     {"GRID": ent, "oracle": oracle}))
    for base in PAPER_MOST_OCCUPIED:  # the paper names these two
        lane, share = PAPER_MOST_OCCUPIED[base]
        occ = [get(base, f"occupancy_paper_{k}", mode) for k in range(lanes)]
        means = [e.mean for e in occ]
        if None in means or lane >= lanes:
            verdict, found = INCONCLUSIVE, "not measured"
        else:
            verdict = combine([compare(occ[lane], e) for k, e in enumerate(occ) if k != lane])
            top = int(np.argmax(means))
            found = f"most occupied: paper lane {top} ({means[top]:.3f})"
        out.append(Claim(
            f"{methods.label(base)}'s most-occupied lane is paper lane {lane}", verdict,
            [f"{found}; share per paper lane: "
             + ", ".join(f"{k}: {interval(e, 3)}" for k, e in enumerate(occ))], mode,
            f"lane {lane}, {100 * share:.1f}% of the steps",
            {f"paper lane {k}": occ[k] for k in sorted(range(lanes), key=lambda k: k != lane)}))
    bc, airl = get("bc", "return", mode), get("airl", "return", mode)
    out.append(Claim("AIRL's return is below BC's", compare(bc, airl),
                     [f"return: BC {interval(bc, 1)}, AIRL {interval(airl, 1)}; length: BC "
                      f"{interval(get('bc', 'length', mode), 1)}, AIRL "
                      f"{interval(get('airl', 'length', mode), 1)}"], mode,
                     paper_pair("airl", "bc", "return"), {"BC": bc, "AIRL": airl}))
    return out


FINETUNED: tuple[str, ...] = ("finetune/bc", "finetune/airl", "finetune/right",
                              "finetune/wrong")
"""The fine-tuned policies GRID's fine-tuned policy is compared with."""


def finetune_claims(get: Lookup, mode: str) -> list[Claim]:
    """The fine-tuning claims in ``mode`` (held-out lane, return, length)."""
    out = []
    for figure, claim, digits in (
            ("held_out_abs", "GRID fine-tunes to the held-out lane best", 3),
            ("return", "GRID's return after fine-tuning is the highest", 1),
            ("length", "GRID's episodes after fine-tuning are the longest", 1)):
        grid = get("finetune/grid", figure, mode)
        others = {n: get(n, figure, mode) for n in FINETUNED}
        others = {n: e for n, e in others.items() if e.mean is not None}
        parts = {n: compare(grid, e) for n, e in others.items()}
        out.append(Claim(
            claim, combine(list(parts.values())) if parts else INCONCLUSIVE,
            [f"{figure.replace('_', ' ')}: GRID {interval(grid, digits)}"]
            + [f"{methods.label(n)} {interval(e, digits)} (GRID above it: {parts[n]}; paper "
               f"{paper_pair('finetune/grid', n, figure, digits)})"
               for n, e in others.items()], mode,
            ", ".join(f"{methods.label(n)} {paper_figure(n, figure)}"
                      for n in ("finetune/grid", *FINETUNED)),
            {"GRID": grid} | {methods.label(n): e for n, e in others.items()}))

    def held(name: str) -> Estimate:
        return get(name, "held_out_abs", mode)

    right = held("finetune/right")
    out.append(Claim(
        "GRID and BC, fine-tuned, beat the Right Specialist on the held-out lane",
        combine([compare(held("finetune/grid"), right), compare(held("finetune/bc"), right)]),
        [f"held-out lane: GRID {interval(held('finetune/grid'), 3)}, BC "
         f"{interval(held('finetune/bc'), 3)}, Right Specialist {interval(right, 3)}"], mode,
        f"GRID {paper_figure('finetune/grid', 'held_out_abs')}, BC "
        f"{paper_figure('finetune/bc', 'held_out_abs')}, Right "
        f"{paper_figure('finetune/right', 'held_out_abs')}",
        {"GRID": held("finetune/grid"), "BC": held("finetune/bc"), "Right Specialist": right}))
    wrong = held("finetune/wrong")
    out.append(Claim(
        "The Wrong Specialist is a better prior than BC and AIRL (held-out lane)",
        combine([compare(wrong, held("finetune/bc")), compare(wrong, held("finetune/airl"))]),
        [f"held-out lane: Wrong Specialist {interval(wrong, 3)}, BC "
         f"{interval(held('finetune/bc'), 3)}, AIRL {interval(held('finetune/airl'), 3)}"],
        mode, f"Wrong {paper_figure('finetune/wrong', 'held_out_abs')}, BC "
              f"{paper_figure('finetune/bc', 'held_out_abs')}, AIRL "
              f"{paper_figure('finetune/airl', 'held_out_abs')}",
        {"Wrong Specialist": wrong, "BC": held("finetune/bc"), "AIRL": held("finetune/airl")}))
    out.append(Claim(
        "The Wrong Specialist is a worse prior than GRID (held-out lane)",
        compare(held("finetune/grid"), wrong),
        [f"held-out lane: GRID {interval(held('finetune/grid'), 3)}, Wrong Specialist "
         f"{interval(wrong, 3)}"], mode, paper_pair("finetune/grid", "finetune/wrong",
                                                    "held_out_abs", 3),
        {"GRID": held("finetune/grid"), "Wrong Specialist": wrong}))
    g, r = get("finetune/grid", "return", mode), get("finetune/right", "return", mode)
    out.append(Claim("Generalist pretraining beats the Right Specialist", compare(g, r),
                     [f"return after fine-tuning: GRID {interval(g, 1)}, Right "
                      f"Specialist {interval(r, 1)}"], mode,
                     paper_pair("finetune/grid", "finetune/right", "return"),
                     {"GRID": g, "Right Specialist": r}))
    return out


def policy_claims(get: Lookup, modes: list[str],
                  demonstrators: tuple[str, str] | None = ("ippo", "IPPO experts"),
                  lanes: int = 4) -> list[Claim]:
    """The claims on the policies, per mode (``headline_claims``, ``finetune_claims``)."""
    return [c for mode in modes
            for c in headline_claims(get, mode, demonstrators, lanes) + finetune_claims(get, mode)]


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
        paper = next((c.paper for c in by_group.values() if c is not None), "-")
        rows.append({"claim": claim, "paper": paper, "mode": mode, **verdicts,
                     f"across {across}": holds})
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
