"""The twin's background traffic, compiled and batched against upstream: the statistics side
by side.

    python -m sumo_grid.analysis.twin_traffic [--scenario 4lane] [--seeds 10] [--duration 40]
                                    [--out docs/results/twin_traffic_equivalence.md]

For each model of the highway twin's background (``traffic="upstream"``: highway-env's
``IDMVehicle`` objects; ``traffic="batched"``: ``envs.twin_traffic``'s numpy batch;
``traffic="compiled"``: its compiled loop, ``envs.twin_kernel``, which moves the agents
too) and each policy
(every agent IDLE; uniformly random actions from a generator seeded per episode) this runs
one episode per seed and reads, at every decision:

- the background's mean speed (m/s), over vehicles and decisions;
- background lane changes per vehicle-minute (lanes compared decision to decision, as
  ``sumo_grid.analysis.parity_report.lane_changes`` counts them);
- the headway distribution: bumper gap (m) and time gap (s, gap / follower speed) of every
  background vehicle to the background vehicle ahead in its lane, pooled; 10/50/90 %
  quantiles;
- the agents' crash rate: the share of agent-episodes that end in a crash;

and the share of (seed, policy) episodes whose background and observations are identical to
upstream's at every decision. ``compare`` checks each model's statistics against
upstream's within the tolerance ``TOLERANCE`` states (and why); the test runs it small.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

import sumo_grid
from sumo_grid.atomic import write_text_atomic
from sumo_grid.envs.common import Action

MODELS = ("upstream", "batched", "compiled")
CANDIDATES = MODELS[1:]
"""The models held against upstream."""
POLICIES = ("idle", "random")
QUANTILES = (0.1, 0.5, 0.9)

TOLERANCE: dict[str, tuple[str, float, str]] = {
    "mean_speed": ("relative", 0.01, "1 % (0.2 m/s): about twice the seed-to-seed standard "
                   "deviation of an episode's mean speed (seed sd), so a systematic error of "
                   "the model in the speed it keeps is caught even on a few seeds"),
    "lane_changes": ("relative", 0.15, "15 %: lane changes are rare (a few hundred in 10 "
                     "episodes; seed sd is about 40 % of the rate), so this is the smallest "
                     "systematic change in MOBIL's rate that stands out of that noise over "
                     "10 seeds"),
    "gap": ("relative", 0.05, "5 % on each quantile of the bumper gap: IDM's gap keeping "
            "(DISTANCE_WANTED, TIME_WANTED) shows in the low quantile"),
    "time_gap": ("relative", 0.05, "5 % on each quantile of the time gap"),
    "crash_rate": ("absolute", 0.1, "0.1: the tolerance the SUMO/twin parity uses for crash "
                   "rates (docs/results/parity); seed sd is 0.3-0.4"),
}
"""Statistic -> (kind, tolerance, why)."""


def run(scenario: str, model: str, policy: str, seeds: range, **overrides: Any
        ) -> tuple[dict[str, Any], list[list[np.ndarray]]]:
    """The statistics of one model under one policy over ``seeds``, and per seed the
    trace (background rows and observations, decision by decision) for the identity check."""
    env = sumo_grid.make_env(scenario, "highway", seed=seeds[0], traffic=model, **overrides)
    speeds, gaps, time_gaps = [], [], []
    per_seed: dict[str, list[float]] = {"mean_speed": [], "lane_changes": [], "crash_rate": []}
    changes = minutes = 0.0
    crashed = agent_episodes = 0
    traces = []
    try:
        dt = env.scenario.timing.decision_period
        for seed in seeds:
            rng = np.random.default_rng([seed, 7])
            env.reset(seed=seed)
            mark = (len(speeds), changes, minutes, crashed, len(env.agents))
            before = env.background_lanes()
            trace = []
            agent_episodes += len(env.agents)
            while env.agents:
                actions = ({a: int(rng.integers(env.action_space(a).n)) for a in env.agents}
                           if policy == "random" else dict.fromkeys(env.agents, int(Action.IDLE)))
                obs, _, terms, _, _ = env.step(actions)
                crashed += sum(bool(t) for t in terms.values())
                bg = env.background()
                now = env.background_lanes()
                common = before.keys() & now.keys()
                changes += sum(now[v] != before[v] for v in common)
                minutes += len(common) * dt / 60.0
                before = now
                speeds.append(bg[:, 2])
                g, tg = headways(bg, env.scenario.population.vtype.length)
                gaps.append(g)
                time_gaps.append(tg)
                order = np.lexsort((bg[:, 1], bg[:, 0]))
                trace.append(bg[order])
                trace.extend(obs[a] for a in sorted(obs))
            traces.append(trace)
            per_seed["mean_speed"].append(float(np.concatenate(speeds[mark[0]:]).mean()))
            seed_minutes = minutes - mark[2]
            per_seed["lane_changes"].append((changes - mark[1]) / seed_minutes
                                            if seed_minutes else 0.0)
            per_seed["crash_rate"].append((crashed - mark[3]) / mark[4])
    finally:
        env.close()
    gap, time_gap = np.concatenate(gaps), np.concatenate(time_gaps)
    stats = {
        "mean_speed": float(np.concatenate(speeds).mean()),
        "lane_changes": changes / minutes if minutes else 0.0,
        "gap": np.quantile(gap, QUANTILES).tolist(),
        "time_gap": np.quantile(time_gap, QUANTILES).tolist(),
        "crash_rate": crashed / agent_episodes,
        "samples": int(gap.size),
        "changes": int(changes),
        "seed_sd": {k: float(np.std(v, ddof=1)) if len(v) > 1 else 0.0
                    for k, v in per_seed.items()},
    }
    return stats, traces


def headways(background: np.ndarray, length: float) -> tuple[np.ndarray, np.ndarray]:
    """Bumper gap (m) and time gap (s) of every background vehicle to the next one ahead in
    its lane, from ``env.background()`` rows (lane, front, speed)."""
    bg = background[np.lexsort((background[:, 1], background[:, 0]))]
    same = bg[1:, 0] == bg[:-1, 0]
    gap = (bg[1:, 1] - length - bg[:-1, 1])[same]
    speed = bg[:-1, 2][same]
    return gap, gap / np.maximum(speed, 0.1)


def identical(a: list[np.ndarray], b: list[np.ndarray]) -> bool:
    """Whether two traces are the same, array for array."""
    return len(a) == len(b) and all(x.shape == y.shape and np.array_equal(x, y)
                                    for x, y in zip(a, b, strict=True))


def study(scenario: str, seeds: range, **overrides: Any) -> dict[str, Any]:
    """Every model under both policies: ``{policy: {model: stats}}`` plus, per policy,
    ``identical``: per candidate model, how many episodes were identical to upstream's."""
    out: dict[str, Any] = {}
    for policy in POLICIES:
        runs = {m: run(scenario, m, policy, seeds, **overrides) for m in MODELS}
        out[policy] = {m: runs[m][0] for m in MODELS}
        out[policy]["identical"] = {m: sum(identical(a, b) for a, b in zip(
            runs["upstream"][1], runs[m][1], strict=True)) for m in CANDIDATES}
    return out


def compare(result: dict[str, Any]) -> list[str]:
    """Every statistic of a candidate model outside its tolerance of upstream's, as a
    sentence (empty: equivalent)."""
    failures = []
    for policy in POLICIES:
        up = result[policy]["upstream"]
        for model in CANDIDATES:
            ba = result[policy][model]
            for key, (kind, tol, _) in TOLERANCE.items():
                for i, (u, b) in enumerate(zip(np.atleast_1d(up[key]),
                                               np.atleast_1d(ba[key]), strict=True)):
                    err = abs(b - u) if kind == "absolute" else abs(b - u) / max(abs(u), 1e-9)
                    if err > tol:
                        failures.append(f"{policy} {key}[{i}]: upstream {u:.4g}, {model} "
                                        f"{b:.4g} ({kind} difference {err:.3g} > {tol})")
    return failures


def table(result: dict[str, Any], seeds: range) -> str:
    """The comparison as markdown."""
    lines = [f"Seeds {seeds.start}-{seeds.stop - 1}, one episode each per model and policy. "
             "*Seed sd*: the standard deviation of the per-seed value over the seeds "
             "(upstream), the scale a real difference would have to beat.",
             "", "| policy | statistic | upstream | batched | compiled | tolerance | seed sd |",
             "|---|---|---|---|---|---|---|"]
    for policy in POLICIES:
        res = result[policy]
        up = res["upstream"]
        for key, (kind, tol, _) in TOLERANCE.items():
            fmt = (lambda v: " / ".join(f"{x:.3f}" for x in v)) if isinstance(
                up[key], list) else (lambda v: f"{v:.4f}")
            sd = up["seed_sd"].get(key)
            lines.append(f"| {policy} | {key} | " + " | ".join(fmt(res[m][key]) for m in MODELS)
                         + f" | {kind} {tol} | {'' if sd is None else f'{sd:.4f}'} |")
        lines.append(f"| {policy} | headway samples / lane changes | " + " | ".join(
            f"{res[m]['samples']} / {res[m]['changes']}" for m in MODELS) + " | | |")
        lines.append(f"| {policy} | episodes identical to upstream's | | " + " | ".join(
            f"{res['identical'][m]} of {len(seeds)}" for m in CANDIDATES) + " | | |")
    lines += ["", "Quantiles are 10 / 50 / 90 %. Tolerances:", ""]
    lines += [f"- {key}: {why}" for key, (_, _, why) in TOLERANCE.items()]
    failures = compare(result)
    lines += ["", "Within every tolerance." if not failures else
              "Outside a tolerance: " + "; ".join(failures)]
    return "\n".join(lines) + "\n"


def main() -> None:
    """Run the study and write its table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="4lane")
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--duration", type=float, default=None)
    parser.add_argument("--out", type=Path,
                        default=Path("docs/results/twin_traffic_equivalence.md"))
    args = parser.parse_args()
    overrides = {} if args.duration is None else {"duration": args.duration}
    seeds = range(args.seeds)
    result = study(args.scenario, seeds, **overrides)
    text = (f"# Twin background: batched and compiled against upstream\n\n"
            f"`python -m sumo_grid.analysis.twin_traffic"
            f" --scenario {args.scenario} --seeds {args.seeds}"
            + (f" --duration {args.duration:g}" if args.duration is not None else "")
            + "`\n\n" + table(result, seeds))
    print(text)
    write_text_atomic(args.out, text)


if __name__ == "__main__":
    main()
