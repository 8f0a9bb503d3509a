"""The built-in reference ladder of a scenario in both simulators: does its reward tell a
crawler from a good driver?

Every reference of ``evaluate.references`` (random, IDLE, the crawler, the careful lane
keeper, the overtaker) drives the scenario's whole team on the evaluation seeds of run
seed ``--seed`` through the one evaluation recipe (``rollout.evaluation.evaluate_teams``,
scored by ``rollout.metrics`` as every table), in each simulator; the page shows each
return with its 95% bootstrap interval over vehicle-episodes and the Sensitivity check's
lines but the oracle's (``report.sensitivity.simulator_checks``: the ladder, the crawler's
share, and the rule-based drivers, the overtaker per agent, against the expert bar)::

    python -m sumo_grid.analysis.reference_ladder --scenario 4lane_paper --episodes 20 \\
        --out docs/results/reference_ladder_4lane_paper.md
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import pandas as pd

from sumo_grid.atomic import write_text_atomic, write_with_atomic
from sumo_grid.conf.schema import EvaluateConfig
from sumo_grid.envs import SIMULATORS
from sumo_grid.envs.pool import EnvPool, EnvSpec
from sumo_grid.policies.builtin import builtin_team
from sumo_grid.report import sensitivity, statistics
from sumo_grid.rollout.evaluation import evaluate_teams
from sumo_grid.seeding import evaluation_seeds
from sumo_grid.study import methods


def ladder(scenario: str, simulator: str, seeds: list[int], references: list[str],
           n_envs: int = 1) -> tuple[pd.DataFrame, object]:
    """Every reference's vehicle-episodes in ``simulator`` (column ``policy``), and the
    scenario they ran in."""
    with EnvPool(EnvSpec(scenario, simulator), n_envs) as pool:
        teams = {name: builtin_team(name, pool.scenario) for name in references}
        _, episodes = evaluate_teams(pool, teams, seeds, deterministic=True)
        # The evaluate stage's columns, which the Sensitivity check reads.
        return episodes.rename(columns={"agent": "vehicle"}).assign(
            method=episodes["policy"], simulator=simulator, trained_in="none",
            mode="greedy", run="ladder"), pool.scenario


def coefficients(scenario) -> str:
    """The reward's non-zero coefficients, e.g. ``high_speed 1, collision -0.5``."""
    r = scenario.reward
    terms = {"high_speed": r.high_speed, "collision": r.collision,
             "lane_preference": r.lane_preference, "route_preference": r.route_preference,
             "headway": r.headway}
    return ", ".join(f"{k} {v:g}" for k, v in terms.items() if v)


def page(episodes: pd.DataFrame, scenario, seeds: list[int], command: str,
         wall: dict[str, float]) -> str:
    """The markdown page: one table per simulator and the ladder's check lines."""
    lines = [f"# Reference ladder: `{scenario.name}` v{scenario.version}", "",
             f"Regenerate with `{command}`.", "",
             f"Each built-in reference drives all {len(scenario.population.agents)} controlled "
             f"vehicles on the {len(seeds)} evaluation seeds of run seed 0 (the same seeds in "
             "each simulator), scored on the scenario's general reward normalised to [0, 1] "
             f"per step (coefficients: {coefficients(scenario)}); mean ± s.e. [95% bootstrap "
             "interval] over vehicle-episodes.", ""]
    for sim, here in episodes.groupby("simulator", sort=False):
        rows, returns = [], {}
        for name in dict.fromkeys(here["policy"]):
            mine = here[here["policy"] == name]
            returns[name] = statistics.within_run(mine, "return", scenario)
            e = returns[name]
            row = {"reference": methods.label(name),
                   "return": f"{e.mean:.1f} ± {e.se:.1f} [{e.low:.1f}, {e.high:.1f}]"}
            for fig, title, digits in (("length", "length", 1), ("crash_rate", "crash rate", 2),
                                       ("mean_speed", "speed (m/s)", 1)):
                f = statistics.within_run(mine, fig, scenario)
                row[title] = f"{f.mean:.{digits}f} ± {f.se:.{digits}f}"
            row["vehicle-episodes"] = len(mine)
            rows.append(row)
        # The check's lines but the oracle's, the drivers (the overtaker per agent, as
        # record.demonstrators=drivers records them) standing for the demonstrators.
        drivers = SimpleNamespace(simulator=sim, dir=Path("."), info={"config": {
            "record": {"demonstrators": "drivers", "epsilons": [0.0]}}})
        checks = [c for c in sensitivity.simulator_checks(here, scenario, [drivers])
                  if not c.name.startswith("oracle")]
        lines += [f"## {sim} ({wall[sim]:.0f} s): {sensitivity.verdict(checks).upper()}", "",
                  pd.DataFrame(rows).to_markdown(index=False), "",
                  *[c.markdown() for c in checks], ""]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """The command line: one ``error:`` line and exit 2 on bad input."""
    parser = argparse.ArgumentParser(prog="python -m sumo_grid.analysis.reference_ladder",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="4lane_paper")
    parser.add_argument("--episodes", type=int, default=20, help="evaluation seeds")
    parser.add_argument("--seed", type=int, default=0, help="run seed of the evaluation seeds")
    parser.add_argument("--simulators", default=",".join(SIMULATORS))
    parser.add_argument("--n-envs", type=int, default=1)
    parser.add_argument("--out", type=Path, required=True, help="markdown page (CSV beside)")
    args = parser.parse_args(argv)
    sims = [s for s in args.simulators.split(",") if s]
    unknown = [s for s in sims if s not in SIMULATORS]
    if unknown or args.episodes < 1:
        print(f"error: --simulators {args.simulators} --episodes {args.episodes}: choose from "
              f"{', '.join(SIMULATORS)} and at least 1 episode", file=sys.stderr)
        return 2
    seeds = evaluation_seeds(args.seed, args.episodes)
    frames, wall, scenario = [], {}, None
    try:
        for sim in sims:
            t0 = time.perf_counter()
            frame, scenario = ladder(args.scenario, sim, seeds, EvaluateConfig().references,
                                     args.n_envs)
            wall[sim] = time.perf_counter() - t0
            frames.append(frame)
    except (FileNotFoundError, ValueError) as err:
        print(f"error: {' '.join(str(err).split())}", file=sys.stderr)
        return 2
    episodes = pd.concat(frames, ignore_index=True)
    command = ("python -m sumo_grid.analysis.reference_ladder --scenario "
               f"{args.scenario} --episodes {args.episodes} --out {args.out}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(args.out, page(episodes, scenario, seeds, command, wall))
    numbers = episodes.drop(columns=[c for c in episodes.columns if c.startswith("obs")],
                            errors="ignore")
    write_with_atomic(args.out.with_suffix(".csv"),
                      lambda tmp: numbers.to_csv(tmp, index=False))
    print(f"ladder: {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
