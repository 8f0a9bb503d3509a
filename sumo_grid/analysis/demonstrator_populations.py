"""Does GRID's result depend on who is recorded? The claims of studies run on different
demonstrator populations (``record.demonstrators``: IPPO or the rule-based drivers), side
by side, with each population's own figures against the expert bar.

    python -m sumo_grid.analysis.demonstrator_populations runs/4lane-sumo-seed0 ... \\
        runs/4lane-sumo-drivers-seed0 ... --out docs/results/demonstrator_populations.md

The runs are grouped by (population, simulator); each group's claims are computed as the
cross-simulator report computes them (``report.crosssim.claims_by_simulator``: per run,
then the mean with a 95% bootstrap interval across runs), and ``report.claims.side_by_side``
puts the verdicts next to each other, repeating the figures of every claim whose verdict
differs.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import pandas as pd

from sumo_grid.study.layout import RunLayout


def population(run_dir: Path) -> str:
    """The run's demonstrators (a run from before the choice existed recorded IPPO)."""
    config = json.loads(RunLayout(run_dir).run_json.read_text())["config"]
    return str(config.get("record", {}).get("demonstrators", "ippo"))


def demonstrator_rows(run_dir: Path) -> list[dict[str, Any]]:
    """One row per agent: the run's demonstrators against the expert bar (the ippo
    stage's evaluation, or the record stage's for the drivers)."""
    layout = RunLayout(run_dir)
    kind = population(run_dir)
    if kind == "drivers":
        judged = json.loads(layout.metrics("record").read_text())["drivers"]
    else:
        judged = json.loads(layout.metrics("ippo").read_text())
    config = json.loads(layout.run_json.read_text())["config"]
    ours, idle = judged["evaluation"][kind], judged["evaluation"]["idle"]
    preferred = pd.read_csv(layout.population_csv).set_index("agent")["preferred_lane"]
    rows = []
    for agent, m in ours.items():
        rows.append({"population": kind, "simulator": config["simulator"],
                     "seed": config["seed"], "agent": agent,
                     "own lane": m["lane_occupancy_sumo"][int(preferred[agent])],
                     "crash rate": m["crash_rate"]["mean"], "mean speed": m["mean_speed"]["mean"],
                     "return": m["return"]["mean"], "IDLE's return": idle[agent]["return"]["mean"],
                     "expert bar": judged["checks"]["expert"]})
    return rows


def page(run_dirs: list[Path], command: str) -> str:
    """The markdown page."""
    from sumo_grid.report import claims
    from sumo_grid.report.crosssim import claims_by_simulator
    from sumo_grid.report.runs import load_run, pooled, team_size
    from sumo_grid.scenario import load_scenario

    groups: dict[str, list[Path]] = {}
    for d in run_dirs:
        groups.setdefault(population(d), []).append(d)
    found: dict[str, list[claims.Claim]] = {}
    text: list[str] = []
    for kind, dirs in groups.items():
        runs = [load_run(d) for d in dirs]
        frame = pooled(runs)
        scenario = load_scenario(runs[0].scenario)
        by_sim, lines = claims_by_simulator(runs, frame, scenario, team_size(frame))
        found |= {f"{kind}, {sim}": c for sim, c in by_sim.items()}
        text += [f"## Demonstrators: {kind}", "", *lines]
    bar = pd.DataFrame([r for d in run_dirs for r in demonstrator_rows(d)])
    budgets = sorted({str(json.loads(RunLayout(d).run_json.read_text())["config"].get(
        "budget", "?")) for d in run_dirs})
    return "\n".join([
        "# GRID's claims on two demonstrator populations", "",
        f"Command: `{command}`", "",
        f"Runs: {len(run_dirs)} ({', '.join(f'{k}: {len(v)}' for k, v in groups.items())}); "
        f"budget {', '.join(budgets)}. IPPO: the ippo stage's learners, recorded at its kept "
        "checkpoints. drivers: one rule-based overtaking driver per agent keeping that "
        "agent's preferred lane, recorded at the record.epsilons levels of random actions "
        "(no IPPO trained; BC and AIRL imitate the drivers).", "",
        "## The demonstrators against the expert bar", "",
        "Each run's demonstrators (IPPO's final learners; the drivers at the expert "
        "demonstrations' level) on the run's evaluation seeds: own-lane share (bar 0.7), "
        "crash rate (bar 0.35), mean speed (bar: above random's), general return beside "
        "IDLE's.", "",
        bar.to_markdown(index=False, floatfmt=".2f"), "",
        *claims.side_by_side(found, across="populations",
                             where="Each claim's verdict per demonstrator population and "
                                   "training simulator (the figures follow below)."),
        *text])


def main(argv: list[str] | None = None) -> int:
    """The command line: one ``error:`` line and exit 2 on bad input."""
    parser = argparse.ArgumentParser(
        prog="python -m sumo_grid.analysis.demonstrator_populations",
        description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, help="finished run directories")
    parser.add_argument("--out", type=Path, default=None, help="write the page here")
    args = parser.parse_args(argv)
    missing = [str(r) for r in args.runs if not RunLayout(r).results.is_file()]
    if missing:
        print(f"error: no evaluate/results.parquet in {', '.join(missing)}. Fix: give "
              "finished runs (their evaluate stage done)", file=sys.stderr)
        return 2
    command = ("python -m sumo_grid.analysis.demonstrator_populations "
               + " ".join(f"runs/{r.name}" for r in args.runs)
               + (f" --out {args.out}" if args.out else ""))
    text = page(args.runs, command)
    if args.out is None:
        print(text)
        return 0
    from sumo_grid.atomic import write_text_atomic

    write_text_atomic(args.out, text + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
