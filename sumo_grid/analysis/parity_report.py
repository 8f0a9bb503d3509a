"""Run the same fixed policies in SUMO and in the highway-env twin and compare what happens.

    python -m sumo_grid.analysis.parity_report --scenario 4lane --episodes 10 [--out outputs/parity]

Policies (``sumo_grid.policies``): IDLE, always FASTER, uniformly random, and the
lane-keeping rule (go to the preferred lane, then hold it at the top of the ladder). Each
runs ``--episodes`` episodes per simulator from the same seeds with the one episode runner
(``sumo_grid.rollout.run_episodes``): each agent draws from its own generator seeded by
(seed, agent index), so both simulators see the same action streams. Writes
``parity.md`` (tables, the background-parity verdict against the margins, where the two
differ and why), ``parity.json`` (the summary, for a later ``--before``) and ``parity.png``
into ``--out``. ``--before OLD/parity.json`` adds a before/after table of the gaps.

Per agent-episode: return, general and specific return, length (decisions until crash,
leaving or the end), crashed or not, mean speed, lane occupancy (share of decisions in each
lane, scenario numbering: 0 = rightmost), and every decision's headway (bumper-to-bumper
gap to the nearest vehicle ahead in the same lane within perception, read from the
observation the decision was made on). Every figure comes from ``sumo_grid.rollout.metrics``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

import sumo_grid
from sumo_grid.atomic import write_json_atomic, write_text_atomic
from sumo_grid.rollout import builtin_team, metrics, run_episodes
from sumo_grid.scenario.lane_changes import DEFAULT, PROFILES

SIMULATORS = ("sumo", "highway")
POLICIES = ("idle", "faster", "random", "lane_keeping")
METRICS = ("return", "general", "specific", "length", "crashed", "speed")
LABELS = {"return": "return", "general": "general return", "specific": "specific return",
          "length": "length", "crashed": "crash rate", "speed": "mean speed (m/s)"}
CRASH_MARGIN = 0.1
"""Largest crash-rate gap between the simulators that counts as alike (issue 11)."""
RETURN_MARGIN = 0.10
"""Largest relative general-return gap: |highway - SUMO| / mean(|highway|, |SUMO|)."""
WHY = {
    "crashed": "an agent that never brakes (IDLE, FASTER, the rule at top speed) crashes "
               "by running into a slower background car in its own lane unless that car "
               "changes lane first; the background's lane changes are SUMO's LC2013 "
               "(with the scenario's lcCooperative/lcKeepRight/lcSpeedGain) in one and "
               "highway-env's MOBIL (politeness 0) in the other, so how often the lane ahead "
               "opens differs with them",
    "length": "episodes end at the first crash, so length follows the crash rate",
    "return": "the return is the sum over the episode's decisions, so it follows length",
    "general": "the general return (high speed + collision) follows length and speed",
    "specific": "the specific return (lane preference) follows length and lane occupancy",
    "speed": "highway-env's speed controller approaches a ladder speed exponentially "
             "(tau 0.6 s) while SUMO reaches it at the agents' acceleration, and blocked "
             "agents slow differently behind the two car-following models",
    "lane": "agents start at the same spots in both (one placement rule, the same draws), "
            "so occupancy parts through survival (IDLE and FASTER never change lane) and "
            "through lane changes that end in a crash sooner in one simulator",
    "headway": "an agent that does not brake closes in on its leader until that car leaves "
               "the lane or it hits it, so headways follow the background's lane changes; "
               "highway-env also has no inflow (its background thins behind the agents), "
               "while SUMO's flows keep the density",
}


def collect(scenario: str, episodes: int, seed0: int, policies: tuple[str, ...],
            **overrides: Any) -> pd.DataFrame:
    """Every policy in both simulators over seeds ``seed0 .. seed0 + episodes - 1``: one
    row per agent-episode (``metrics.vehicle_episodes``) with its ``headways`` (an array)."""
    frames = []
    for sim in SIMULATORS:
        env = sumo_grid.make_env(scenario, sim, seed=seed0, **overrides)
        try:
            for name in policies:
                team = builtin_team(name, env.scenario)
                for rows in run_episodes(env, team, range(seed0, seed0 + episodes),
                                         deterministic=True):
                    ep = metrics.vehicle_episodes(rows, env.scenario)
                    frame = pd.DataFrame(rows)
                    ep["headways"] = [metrics.gaps_m(frame[frame["agent"] == a],
                                                       env.scenario) for a in ep["agent"]]
                    frames.append(ep.assign(policy=name, simulator=sim))
        finally:
            env.close()  # libsumo holds one simulation per process
    return pd.concat(frames, ignore_index=True)


COLUMNS = {"return": "raw_return", "general": "general_raw_return",
           "specific": "specific_return", "length": "length", "crashed": "crashed",
           "speed": "mean_speed"}


def lane_changes(scenario: str, seeds: range, **overrides: Any) -> dict[str, tuple[float, float]]:
    """Background lane changes per vehicle-minute to the left and to the right, per simulator,
    with IDLE agents (lanes compared decision to decision, scenario numbering)."""
    out = {}
    for sim in SIMULATORS:
        env = sumo_grid.make_env(scenario, sim, seed=seeds[0], **overrides)
        left = right = minutes = 0.0
        try:
            for seed in seeds:
                env.reset(seed=seed)
                before = env.background_lanes()
                while env.agents:
                    env.step(dict.fromkeys(env.agents, 1))
                    now = env.background_lanes()
                    for vid, lane in now.items():
                        if vid in before:
                            minutes += env.scenario.timing.decision_period / 60.0
                            left += lane > before[vid]
                            right += lane < before[vid]
                    before = now
        finally:
            env.close()
        out[sim] = (left / minutes, right / minutes) if minutes else (0.0, 0.0)
    return out


def summarise(runs: pd.DataFrame, lanes: int) -> dict[tuple[str, str], dict[str, Any]]:
    """(policy, simulator) -> mean and standard error of every metric over agent-episodes,
    lane occupancy (pooled per step), per-agent mean return and pooled headways."""
    out = {}
    for key, items in runs.groupby(["policy", "simulator"], sort=False):
        row: dict[str, Any] = {"n": len(items)}
        for metric in METRICS:
            values = items[COLUMNS[metric]].to_numpy(float)
            values = values[~np.isnan(values)]
            row[metric] = float(values.mean()) if len(values) else float("nan")
            se = metrics.standard_error(values)
            row[f"{metric}_se"] = 0.0 if np.isnan(se) else se
        row["lanes"] = metrics.pooled_occupancy(items, lanes).tolist()
        steps = items[[f"steps_lane_{k}" for k in range(lanes)]].to_numpy(float)
        shares = steps / steps.sum(axis=1, keepdims=True)
        row["lanes_se"] = (shares.std(axis=0, ddof=1) / np.sqrt(len(shares))).tolist() if len(
            shares) > 1 else [0.0] * lanes
        row["per_agent"] = {a: float(g["raw_return"].mean())
                            for a, g in items.groupby("agent", sort=True)}
        row["headways"] = np.concatenate([*items["headways"], np.array([])])
        out[key] = row
    return out


def differences(summary: dict, policies: tuple[str, ...], lanes: int) -> list[str]:
    """Lines naming every metric where the simulators differ by more than 2 standard errors
    (lane occupancy: per lane, over agent-episode shares; headway: medians 20% apart)."""
    lines, reasons = [], []
    for name in policies:
        s, h = summary[(name, "sumo")], summary[(name, "highway")]
        found = []
        for metric in METRICS:
            se = np.hypot(s[f"{metric}_se"], h[f"{metric}_se"])
            diff = h[metric] - s[metric]
            if abs(diff) > max(2 * se, 1e-9):
                found.append((metric, f"{LABELS[metric]} {s[metric]:.2f} (SUMO) vs "
                              f"{h[metric]:.2f} (highway)"))
        lane_diffs = [(k, abs(a - b), np.hypot(sa, sb)) for k, (a, b, sa, sb) in enumerate(
            zip(s["lanes"], h["lanes"], s["lanes_se"], h["lanes_se"], strict=True))]
        apart = [f"lane {k} {d:.2f}" for k, d, se in lane_diffs if d > max(2 * se, 1e-9)]
        if apart:
            found.append(("lane", "lane occupancy apart by " + ", ".join(apart)))
        ms, mh = (float(np.median(x)) if len(x) else np.nan
                  for x in (s["headways"], h["headways"]))
        if np.isfinite(ms) and np.isfinite(mh) and abs(mh - ms) > 0.2 * ms:
            found.append(("headway", f"median headway {ms:.0f} m (SUMO) vs {mh:.0f} m "
                          "(highway)"))
        if found:
            lines.append(f"- **{name}**: " + "; ".join(text for _, text in found) + ".")
            reasons += [m for m, _ in found if m not in reasons]
        else:
            lines.append(f"- **{name}**: no difference beyond two standard errors.")
    order = [m for m in (*METRICS, "lane", "headway") if m in reasons]
    if order:
        lines += ["", "Why:", ""]
        lines += [f"- {LABELS.get(m, m)}: {WHY[m]}." for m in order]
    return lines


def margins(summary: dict, policies: tuple[str, ...]) -> dict[str, dict[str, float]]:
    """Per policy: the crash-rate gap, the relative general-return gap and whether each is
    within its margin (``CRASH_MARGIN``, ``RETURN_MARGIN``)."""
    out = {}
    for name in policies:
        s, h = summary[(name, "sumo")], summary[(name, "highway")]
        crash = abs(h["crashed"] - s["crashed"])
        scale = 0.5 * (abs(h["general"]) + abs(s["general"]))
        general = abs(h["general"] - s["general"]) / scale if scale > 0 else 0.0
        out[name] = {"crash_gap": crash, "general_gap": general,
                     "crash_ok": crash <= CRASH_MARGIN, "general_ok": general <= RETURN_MARGIN}
    return out


def margin_lines(summary: dict, policies: tuple[str, ...], episodes: int) -> list[str]:
    """The background-parity verdict, one sentence per policy and one overall, computed."""
    found = margins(summary, policies)
    within = [p for p, m in found.items() if m["crash_ok"] and m["general_ok"]]
    lines = [f"Background parity: {len(within)} of {len(policies)} policies within both "
             f"margins (crash rate at most {CRASH_MARGIN:g} apart, general return at most "
             f"{100 * RETURN_MARGIN:g}% apart) over {episodes} seeds.", ""]
    for name, m in found.items():
        s, h = summary[(name, "sumo")], summary[(name, "highway")]
        lines.append(
            f"- {name}: crash rate {s['crashed']:.2f} (SUMO) vs {h['crashed']:.2f} (highway), "
            f"gap {m['crash_gap']:.2f} ({'within' if m['crash_ok'] else 'outside'}); general "
            f"return {s['general']:.1f} vs {h['general']:.1f}, gap "
            f"{100 * m['general_gap']:.0f}% ({'within' if m['general_ok'] else 'outside'}).")
    return lines


def to_json(summary: dict, scenario: sumo_grid.Scenario, episodes: int, seed0: int) -> dict:
    """The summary as JSON (headways as their median), for a later before/after report."""
    rows = []
    for (policy, sim), row in summary.items():
        hw = row["headways"]
        rows.append({"policy": policy, "simulator": sim,
                     **{k: v for k, v in row.items() if k != "headways"},
                     "headways": float(np.median(hw)) if len(hw) else None})
    return {"scenario": scenario.name, "version": scenario.version, "episodes": episodes,
            "seed0": seed0, "rows": rows}


def from_json(data: dict) -> dict:
    """``to_json``'s inverse: the summary keyed by (policy, simulator)."""
    return {(r["policy"], r["simulator"]): {**r, "headways": np.array(
        [] if r["headways"] is None else [r["headways"]])} for r in data["rows"]}


def before_after(before: dict, after: dict, policies: tuple[str, ...]) -> list[str]:
    """A table of the simulator gaps before and after, with a computed sentence."""
    b_meta, a_meta = before["meta"], after["meta"]
    b, a = margins(before["summary"], policies), margins(after["summary"], policies)
    out = [f"Before: `{b_meta['scenario']}` version {b_meta['version']}, {b_meta['episodes']} "
           f"seeds; after: version {a_meta['version']}, {a_meta['episodes']} seeds.", "",
           "| policy | crash SUMO / highway, before | after | crash gap before -> after | "
           "general SUMO / highway, before | after | general gap before -> after |",
           "|" + "---|" * 7]
    for name in policies:
        sb, hb = before["summary"][(name, "sumo")], before["summary"][(name, "highway")]
        sa, ha = after["summary"][(name, "sumo")], after["summary"][(name, "highway")]
        out.append(f"| {name} | {sb['crashed']:.2f} / {hb['crashed']:.2f} | "
                   f"{sa['crashed']:.2f} / {ha['crashed']:.2f} | {b[name]['crash_gap']:.2f} -> "
                   f"{a[name]['crash_gap']:.2f} | {sb['general']:.1f} / {hb['general']:.1f} | "
                   f"{sa['general']:.1f} / {ha['general']:.1f} | "
                   f"{100 * b[name]['general_gap']:.0f}% -> {100 * a[name]['general_gap']:.0f}% |")
    count = {k: sum(m["crash_ok"] and m["general_ok"] for m in v.values())
             for k, v in (("before", b), ("after", a))}
    narrowed = [p for p in policies if a[p]["crash_gap"] < b[p]["crash_gap"]]
    out += ["", f"Policies within both margins: {count['before']} of {len(policies)} before, "
            f"{count['after']} after; the crash-rate gap narrowed for "
            f"{', '.join(narrowed) or 'none'}."]
    return out


def markdown(summary: dict, policies: tuple[str, ...], lanes: int, scenario: str,
             episodes: int, seed0: int,
             changes: dict[str, tuple[float, float]] | None = None) -> str:
    """The report: two tables, the parity verdict and the differences with their reasons."""
    def pm(row: dict, metric: str, digits: int = 2) -> str:
        return f"{row[metric]:.{digits}f} ± {row[f'{metric}_se']:.{digits}f}"

    agents = sorted(next(iter(summary.values()))["per_agent"])
    head = ("| policy | sim | return | general | specific | length | crash rate | "
            "mean speed | median headway (m) |")
    out = [f"Scenario `{scenario}`, {episodes} episodes per policy and simulator, seeds "
           f"{seed0}-{seed0 + episodes - 1}; mean ± s.e. over agent-episodes.", "",
           head, "|" + "---|" * 9]
    for name in policies:
        for sim in SIMULATORS:
            r = summary[(name, sim)]
            hw = f"{np.median(r['headways']):.0f}" if len(r["headways"]) else "-"
            out.append(f"| {name} | {sim} | {pm(r, 'return')} | {pm(r, 'general')} | "
                       f"{pm(r, 'specific')} | {pm(r, 'length', 1)} | {pm(r, 'crashed')} | "
                       f"{pm(r, 'speed', 1)} | {hw} |")
    out += ["", "| policy | sim | " + " | ".join(f"lane {k}" for k in range(lanes)) + " | "
            + " | ".join(f"{a} return" for a in agents) + " |",
            "|" + "---|" * (2 + lanes + len(agents))]
    for name in policies:
        for sim in SIMULATORS:
            r = summary[(name, sim)]
            out.append(f"| {name} | {sim} | " + " | ".join(f"{v:.2f}" for v in r["lanes"])
                       + " | " + " | ".join(f"{r['per_agent'][a]:.1f}" for a in agents) + " |")
    out += ["", *margin_lines(summary, policies, episodes)]
    if changes:
        out += ["", "Background lane changes per vehicle-minute (IDLE agents), left / right: "
                + "; ".join(f"{sim} {lt:.2f} / {rt:.2f}" for sim, (lt, rt) in changes.items())
                + "."]
    out += ["", "Lanes in scenario numbering (0 = rightmost). Where the two differ (more "
            "than two standard errors), and why:", ""]
    out += differences(summary, policies, lanes)
    return "\n".join(out) + "\n"


def plot(summary: dict, policies: tuple[str, ...], lanes: int, path: Path) -> None:
    """Bars per metric (SUMO vs highway, per policy), lane occupancy and headway histograms."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 3, figsize=(14, 11))
    x = np.arange(len(policies))
    colours = {"sumo": "tab:blue", "highway": "tab:orange"}
    for ax, metric in zip(axes.flat[:6], METRICS, strict=True):
        for k, sim in enumerate(SIMULATORS):
            means = [summary[(p, sim)][metric] for p in policies]
            errs = [summary[(p, sim)][f"{metric}_se"] for p in policies]
            ax.bar(x + (k - 0.5) * 0.38, means, 0.38, yerr=errs, label=sim, color=colours[sim])
        ax.set_xticks(x, policies)
        ax.set_title(LABELS[metric])
    axes.flat[0].legend()
    ax = axes.flat[6]
    width = 0.8 / (2 * len(policies))
    for i, p in enumerate(policies):
        for k, sim in enumerate(SIMULATORS):
            offset = (2 * i + k - len(policies)) * width
            ax.bar(np.arange(lanes) + offset, summary[(p, sim)]["lanes"], width,
                   color=colours[sim], alpha=0.4 + 0.6 * (i + 1) / len(policies))
    ax.set_xticks(np.arange(lanes), [f"lane {k}" for k in range(lanes)])
    ax.set_title("lane occupancy (policies left to right)")
    for ax, sim in zip(axes.flat[7:], SIMULATORS, strict=True):
        bins = np.linspace(0, 200, 41)
        for p in policies:
            gaps = summary[(p, sim)]["headways"]
            if len(gaps):
                ax.hist(gaps, bins=bins, histtype="step", density=True, label=p)
        ax.set_title(f"headway distribution, {sim} (m)")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main(argv: list[str] | None = None) -> Path:
    """Parse arguments, run both simulators, write ``parity.md`` and ``parity.png``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="4lane")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0, help="first seed")
    parser.add_argument("--out", type=Path, default=Path("outputs/parity"))
    parser.add_argument("--policies", nargs="+", default=list(POLICIES), choices=POLICIES)
    parser.add_argument("--duration", type=float, default=None,
                        help="episode length override (s), for quick runs")
    parser.add_argument("--lane-changes", default=DEFAULT, choices=list(PROFILES),
                        help="the background's lane-change profile (scenario.lane_changes)")
    parser.add_argument("--lane-change-seeds", type=int, default=10,
                        help="IDLE episodes that count the background's lane changes (0: skip)")
    parser.add_argument("--from-json", type=Path, default=None,
                        help="render the report from a saved parity.json instead of running "
                             "(no figure: the headways are kept as medians only)")
    parser.add_argument("--before", type=Path, default=None,
                        help="parity.json of an earlier run (e.g. an older scenario version): "
                             "adds a before/after table")
    args = parser.parse_args(argv)
    overrides: dict[str, Any] = {} if args.duration is None else {"duration": args.duration}
    if args.lane_changes != DEFAULT:
        overrides["lane_changes"] = args.lane_changes
    policies = tuple(args.policies)
    scenario = sumo_grid.load_scenario(args.scenario)
    lanes = scenario.lanes
    if args.from_json is not None:
        now = json.loads(args.from_json.read_text())
        summary, changes = from_json(now), now.get("lane_changes")
        episodes, seed0 = now["episodes"], now["seed0"]
    else:
        runs = collect(args.scenario, args.episodes, args.seed, policies, **overrides)
        summary = summarise(runs, lanes)
        changes = (lane_changes(args.scenario, range(args.seed,
                                                     args.seed + args.lane_change_seeds),
                                **overrides) if args.lane_change_seeds > 0 else None)
        episodes, seed0 = args.episodes, args.seed
        now = {**to_json(summary, scenario, episodes, seed0), "lane_changes": changes}
    text = markdown(summary, policies, lanes, args.scenario, episodes, seed0, changes)
    if args.lane_changes != DEFAULT:
        text = (f"Background lane-change profile `{args.lane_changes}` "
                f"(`--lane-changes {args.lane_changes}`, `sumo_grid/scenario/lane_changes.py`).\n\n"
                + text)
    if args.before is not None:
        old = json.loads(args.before.read_text())
        text += "\n" + "\n".join(before_after(
            {"meta": old, "summary": from_json(old)}, {"meta": now, "summary": summary},
            policies)) + "\n"
    args.out.mkdir(parents=True, exist_ok=True)
    report = args.out / "parity.md"
    write_text_atomic(report, text)
    write_json_atomic(args.out / "parity.json", now)
    if args.from_json is None:
        plot(summary, policies, lanes, args.out / "parity.png")
    print(report.read_text())
    return report


if __name__ == "__main__":
    main()
