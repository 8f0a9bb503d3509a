"""Background traffic right after a seeded reset: the t = 0 layout against a long warm-up.

    python -m sumo_grid.analysis.reset_traffic [--scenario 4lane] [--seeds 20] [--warmup 120]
                                     [--out docs/results/reset_traffic.md]

A seeded reset lays the background out along the road at t = 0 (``envs.placement``)
instead of filling an empty road from the route file's flows for ``--warmup`` seconds.
For each seed this reads the background (``env.background()``) right after
``reset(seed)`` in three set-ups: ``warmed-up`` (SUMO, no layout, flows only, then the
long warm-up: the old reset and the reference), ``layout`` (SUMO as shipped) and ``twin``
(highway-env as shipped), and reports vehicles on the road, per-lane density and the speed
distribution, pooled over the seeds. ``--before`` adds the row of an older version's
resets (the same quantities, read from that version's SUMO after each ``reset(seed)``).
It prints a markdown table and writes it to ``--out``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np

import sumo_grid
from sumo_grid.atomic import write_text_atomic
from sumo_grid.scenario.model import Scenario

SETUPS = ("warmed-up", "layout", "twin")


def reference(scenario: Scenario, warmup: float) -> Scenario:
    """The old seeded reset: an empty road filled by the flows for ``warmup`` seconds."""
    traffic = dataclasses.replace(scenario.traffic, vehicles=0)
    timing = dataclasses.replace(scenario.timing, warmup=warmup)
    return dataclasses.replace(scenario, traffic=traffic, timing=timing)


def snapshots(scenario: Scenario, setup: str, seeds: range, warmup: float
              ) -> tuple[list[np.ndarray], float]:
    """The background after ``reset(seed)`` for every seed, and the mean reset time (s)."""
    sc, sim = {"warmed-up": (reference(scenario, warmup), "sumo"),
               "layout": (scenario, "sumo"), "twin": (scenario, "highway")}[setup]
    env = sumo_grid.make_env(sc, sim, seed=seeds[0])
    try:
        out, start = [], time.perf_counter()
        for seed in seeds:
            env.reset(seed=seed)
            out.append(env.background())
        return out, (time.perf_counter() - start) / len(seeds)
    finally:
        env.close()


def statistics(rows: list[np.ndarray], scenario: Scenario) -> dict[str, float]:
    """Vehicles on the road, density per lane (vehicles/km) and speed quantiles, pooled."""
    km = scenario.network.route_length(scenario.population.route) / 1000.0
    lanes = scenario.lanes
    counts = np.array([len(r) for r in rows], dtype=float)
    per_lane = np.array([np.bincount(r[:, 0].astype(int), minlength=lanes)[:lanes]
                         for r in rows], dtype=float) / km
    speeds = np.concatenate([r[:, 2] for r in rows])
    out = {"vehicles": float(counts.mean()), "vehicles_sd": float(counts.std(ddof=1))
           if len(counts) > 1 else 0.0}
    out.update({f"lane_{k}": float(per_lane[:, k].mean()) for k in range(lanes)})
    out.update({"speed_mean": float(speeds.mean()), "speed_sd": float(speeds.std()),
                "speed_p10": float(np.quantile(speeds, 0.1)),
                "speed_p90": float(np.quantile(speeds, 0.9))})
    return out


def table(stats: dict[str, dict[str, float]], costs: dict[str, float], lanes: int) -> str:
    """Markdown: one row per set-up."""
    head = ("| set-up | vehicles (sd) | " + " | ".join(f"lane {k} /km" for k in range(lanes))
            + " | speed mean | sd | p10 | p90 | reset (ms) |")
    out = [head, "|" + "---|" * (7 + lanes)]
    for name, s in stats.items():
        out.append(f"| {name} | {s['vehicles']:.1f} ({s['vehicles_sd']:.1f}) | "
                   + " | ".join(f"{s[f'lane_{k}']:.2f}" for k in range(lanes))
                   + f" | {s['speed_mean']:.2f} | {s['speed_sd']:.2f} | {s['speed_p10']:.2f}"
                   f" | {s['speed_p90']:.2f} | {1000 * costs[name]:.1f} |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> str:
    """Measure every set-up, print the table and write it."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="4lane")
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--warmup", type=float, default=120.0,
                        help="seconds of flows that fill the empty road of the reference")
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--before", type=Path, default=None,
                        help="JSON {'rows': [per seed: [[lane, position, speed], ...]], "
                             "'cost': seconds} read from an older version's resets: its row")
    args = parser.parse_args(argv)
    scenario = sumo_grid.load_scenario(args.scenario)
    seeds = range(args.seeds)
    stats, costs = {}, {}
    if args.before is not None:
        old = json.loads(args.before.read_text())
        stats["before"] = statistics([np.array(r, dtype=float).reshape(-1, 3)
                                      for r in old["rows"]], scenario)
        costs["before"] = float(old["cost"])
    for setup in SETUPS:
        rows, costs[setup] = snapshots(scenario, setup, seeds, args.warmup)
        stats[setup] = statistics(rows, scenario)
    text = (f"Background right after `reset(seed)`, scenario `{scenario.name}` version "
            f"{scenario.version}, seeds 0-{args.seeds - 1}; warmed-up = the old reset "
            f"(empty road, {args.warmup:g} s of flows); reset times on a shared, loaded "
            "machine." + (" before = the resets of an older version (--before)."
                          if args.before is not None else "") + "\n\n"
            + table(stats, costs, scenario.lanes) + "\n")
    print(text)
    if args.out is not None:
        write_text_atomic(args.out, text)
    return text


if __name__ == "__main__":
    main()
