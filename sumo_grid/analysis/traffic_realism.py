"""Both simulators' background traffic beside real highway traffic (the highD dataset).

    python -m sumo_grid.analysis.traffic_realism [--scenario 4lane] [--seeds 5]
                                                 [--lane-changes highway-env]
                                                 [--out docs/results/traffic_realism.md]

For each simulator (SUMO, and the highway-env twin with its default background) this runs
one episode per seed of the scenario with every agent IDLE, its defaults unchanged but
for the background's lane-change profile (``--lane-changes``, ``scenario.lane_changes``), and
reads at every decision the background (``env.background()``: lane, front position, speed
of every vehicle that is not an agent) and its lanes by vehicle (``env.background_lanes()``):

- lane changes per vehicle-km and per vehicle-minute: a vehicle's lane compared decision
  to decision (as ``analysis.twin_traffic`` and ``analysis.parity_report`` count them),
  over the distance the background drove (speed x decision period, summed);
- time headway (s): every background vehicle's bumper gap to the background vehicle ahead
  in its lane over its own speed (``analysis.twin_traffic.headways``), pooled; 10/50/90 %
  quantiles, and the share below 1 s;
- speed by lane (m/s): mean and 10/50/90 % quantiles per lane, lane 0 the rightmost.

``HIGHD`` holds what the dataset's paper publishes as numbers in its abstract. No published
number for its time-headway or speed-by-lane distributions was found, so the table leaves
those cells empty rather than reading values off a plot or from memory.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

import sumo_grid
from sumo_grid.analysis.twin_traffic import headways
from sumo_grid.atomic import write_text_atomic
from sumo_grid.envs.common import Action
from sumo_grid.scenario.lane_changes import DEFAULT, PROFILES

SIMULATORS = ("sumo", "highway")
QUANTILES = (0.1, 0.5, 0.9)

HIGHD: dict[str, Any] = {
    "source": ("R. Krajewski, J. Bock, L. Kloeker, L. Eckstein, \"The highD Dataset: A Drone "
               "Dataset of Naturalistic Vehicle Trajectories on German Highways for "
               "Validation of Highly Automated Driving Systems\", IEEE 21st International "
               "Conference on Intelligent Transportation Systems (ITSC), 2018, pp. 2118-2125, "
               "doi:10.1109/ITSC.2018.8569552 (abstract)"),
    "vehicles": 110_000,
    "km": 45_000,
    "lane_changes": 5_600,
    "hours": 16.5,
}
"""highD's published totals: 16.5 h of recordings at six locations near Cologne, 110,000
vehicles, 45,000 km driven, 5,600 complete lane changes."""


def highd_rate() -> float:
    """highD's complete lane changes per vehicle-km."""
    return HIGHD["lane_changes"] / HIGHD["km"]


def measure(scenario: str, simulator: str, seeds: range, **overrides: Any) -> dict[str, Any]:
    """The statistics of one simulator's background over ``seeds`` (IDLE agents)."""
    env = sumo_grid.make_env(scenario, simulator, seed=seeds[0], **overrides)
    changes = vehicle_s = vehicle_m = 0.0
    time_gaps: list[np.ndarray] = []
    by_lane: dict[int, list[np.ndarray]] = {}
    decisions = 0
    try:
        dt = env.scenario.timing.decision_period
        length = env.scenario.population.vtype.length
        for seed in seeds:
            env.reset(seed=seed)
            before = env.background_lanes()
            while env.agents:
                env.step(dict.fromkeys(env.agents, int(Action.IDLE)))
                decisions += 1
                now = env.background_lanes()
                common = before.keys() & now.keys()
                changes += sum(now[v] != before[v] for v in common)
                before = now
                bg = env.background()
                vehicle_s += len(bg) * dt
                vehicle_m += float(bg[:, 2].sum()) * dt
                time_gaps.append(headways(bg, length)[1])
                for lane in np.unique(bg[:, 0]).astype(int):
                    by_lane.setdefault(int(lane), []).append(bg[bg[:, 0] == lane, 2])
    finally:
        env.close()
    thw = np.concatenate(time_gaps)
    speeds = {k: np.concatenate(v) for k, v in sorted(by_lane.items())}
    return {
        "decisions": decisions,
        "vehicle_km": vehicle_m / 1000.0,
        "vehicle_minutes": vehicle_s / 60.0,
        "lane_changes": int(changes),
        "per_km": changes / (vehicle_m / 1000.0) if vehicle_m else 0.0,
        "per_minute": changes / (vehicle_s / 60.0) if vehicle_s else 0.0,
        "thw": np.quantile(thw, QUANTILES).tolist(),
        "thw_below_1s": float((thw < 1.0).mean()),
        "thw_samples": int(thw.size),
        "speed_by_lane": {k: (float(v.mean()), *np.quantile(v, QUANTILES).tolist())
                          for k, v in speeds.items()},
        "share_by_lane": {k: v.size / sum(s.size for s in speeds.values())
                          for k, v in speeds.items()},
    }


def study(scenario: str, seeds: range, **overrides: Any) -> dict[str, dict[str, Any]]:
    """Both simulators: ``{simulator: statistics}``."""
    return {sim: measure(scenario, sim, seeds, **overrides) for sim in SIMULATORS}


def table(result: dict[str, dict[str, Any]], scenario: str, seeds: range,
          lane_changes: str = DEFAULT) -> str:
    """The comparison as markdown."""
    sumo, twin = result["sumo"], result["highway"]

    def q(v: list[float]) -> str:
        return " / ".join(f"{x:.2f}" for x in v)

    rows = [
        ("vehicle-km driven (background)", f"{HIGHD['km']:,}",
         f"{sumo['vehicle_km']:.0f}", f"{twin['vehicle_km']:.0f}"),
        ("complete lane changes", f"{HIGHD['lane_changes']:,}",
         str(sumo["lane_changes"]), str(twin["lane_changes"])),
        ("lane changes per vehicle-km", f"{highd_rate():.3f}",
         f"{sumo['per_km']:.3f}", f"{twin['per_km']:.3f}"),
        ("lane changes per vehicle-minute", "",
         f"{sumo['per_minute']:.3f}", f"{twin['per_minute']:.3f}"),
        ("time headway 10 / 50 / 90 % (s)", "", q(sumo["thw"]), q(twin["thw"])),
        ("time headway below 1 s (share)", "", f"{sumo['thw_below_1s']:.3f}",
         f"{twin['thw_below_1s']:.3f}"),
    ]
    lanes = sorted(set(sumo["speed_by_lane"]) | set(twin["speed_by_lane"]))
    for lane in lanes:
        cells = []
        for r in (sumo, twin):
            s = r["speed_by_lane"].get(lane)
            cells.append("" if s is None else f"{s[0]:.1f} ({q(list(s[1:]))}); "
                         f"{r['share_by_lane'][lane]:.2f} of samples")
        rows.append((f"speed in lane {lane}: mean (10 / 50 / 90 %), m/s", "", *cells))
    lines = [
        f"Scenario `{scenario}`, every agent IDLE, seeds {seeds.start}-{seeds.stop - 1} "
        f"(one episode each; {sumo['decisions']} SUMO and {twin['decisions']} twin "
        f"decisions), the scenario's defaults unchanged but for the background's "
        f"lane-change profile, `{lane_changes}`. Lane 0 is the rightmost. Time "
        f"headway: bumper gap to the vehicle ahead in the lane over the follower's speed, "
        f"{sumo['thw_samples']} SUMO and {twin['thw_samples']} twin samples "
        "(vehicle-decisions).", "",
        "| statistic | highD | SUMO | twin (highway-env) |", "|---|---|---|---|",
    ]
    lines += [f"| {' | '.join(r)} |" for r in rows]
    lines += ["", f"highD: {HIGHD['source']}: {HIGHD['hours']} h, {HIGHD['vehicles']:,} "
              f"vehicles, {HIGHD['km']:,} km, {HIGHD['lane_changes']:,} complete lane changes, "
              f"so {highd_rate():.3f} lane changes per vehicle-km. No published number for "
              "highD's time-headway or speed-by-lane distributions was found, so those cells "
              "are left empty rather than read off a plot. Ours counts a lane change "
              "whenever a vehicle's lane differs from one decision (1 s) to the next, which "
              "a change under way that is aborted and driven back also makes; highD counts "
              "complete changes.",
              "", f"Per vehicle-km, SUMO's background changes lanes "
              f"{sumo['per_km'] / highd_rate():.1f}x as often as highD's drivers and the "
              f"twin's {twin['per_km'] / highd_rate():.1f}x. " + (
                  "No default was changed for this table: SUMO's lane-change settings were "
                  "matched to the twin's MOBIL drivers (`docs/results/parity/`), not to "
                  "highD" if lane_changes == DEFAULT else
                  f"The `{lane_changes}` profile (`sumo_grid/scenario/lane_changes.py`) was "
                  "calibrated on this scenario to bring both within 1.5x of highD's rate") +
              ", and highD's recordings (about 420 m stretches of German motorways near "
              "Cologne, cars and trucks) are not the scenario's 4-lane road of identical "
              "cars."]
    return "\n".join(lines) + "\n"


def main() -> None:
    """Run both simulators and write the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="4lane")
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--lane-changes", default=DEFAULT, choices=list(PROFILES),
                        help="the background's lane-change profile (scenario.lane_changes)")
    parser.add_argument("--out", type=Path, default=Path("docs/results/traffic_realism.md"))
    args = parser.parse_args()
    seeds = range(args.seeds)
    result = study(args.scenario, seeds, lane_changes=args.lane_changes)
    flag = "" if args.lane_changes == DEFAULT else f" --lane-changes {args.lane_changes}"
    text = (f"# Background traffic beside highD\n\n"
            f"`python -m sumo_grid.analysis.traffic_realism --scenario {args.scenario} "
            f"--seeds {args.seeds}{flag}`\n\n"
            + table(result, args.scenario, seeds, args.lane_changes))
    print(text)
    write_text_atomic(args.out, text)


if __name__ == "__main__":
    main()
