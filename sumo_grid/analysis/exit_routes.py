"""Route preferences on ``exit``: what IPPO learnt, what was recorded, where GRID put it.

    python -m sumo_grid.analysis.exit_routes RUN_DIR [--out docs/results/exit/README.md]

RUN_DIR is a run of ``python -m sumo_grid.run scenario=exit`` with at least the stages
ippo, record and grid. Reads the IPPO evaluation (``ippo/evaluation.csv``), the
recordings (``record/``) and the grid stage's ``grid/metrics.json``, and writes one
markdown page: per agent, how often it took its preferred route (of the vehicle-episodes
that reached the split), per recorded checkpoint, and GRID's per-agent ``pearson_specific``
beside the route figures of ``sumo_grid.grid.diagnostics.route_figures``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import pandas as pd

import sumo_grid
from sumo_grid.atomic import write_text_atomic
from sumo_grid.data import read_recordings
from sumo_grid.rollout.metrics import vehicle_episodes


def route_table(episodes: pd.DataFrame, by: list[str]) -> pd.DataFrame:
    """Per group: vehicle-episodes, how many reached the split, the share of those on the
    preferred route, the crash rate and the mean speed."""
    past = episodes["route_taken"] != ""
    frame = episodes.assign(_past=past)
    return frame.groupby(by, sort=True).agg(
        preferred_route=("preferred_route", "first"), episodes=("agent", "size"),
        reached_split=("_past", "sum"), took_preferred=("took_preferred", "mean"),
        on_ramp=("route_taken", lambda r: float((r == "ramp").sum()) / max(1, (r != "").sum())),
        crash_rate=("crash_rate", "mean"), mean_speed=("mean_speed", "mean"),
    ).reset_index()


def report(run: Path) -> str:
    """The markdown page for run folder ``run``."""
    scenario = sumo_grid.load_scenario("exit")
    evaluation = pd.read_csv(run / "ippo" / "evaluation.csv", keep_default_na=False,
                             na_values={"took_preferred": [""], "mean_speed": [""]})
    ev = route_table(evaluation, ["policy", "agent"])
    rows = read_recordings(run / "record")
    rec = route_table(vehicle_episodes(rows, scenario, by=["checkpoint"]),
                      ["checkpoint", "agent"])
    metrics = json.loads((run / "grid" / "metrics.json").read_text())
    block = metrics["presets"][metrics["preset"]]
    grid = pd.DataFrame([{"agent": a, **block["per_agent"][a],
                          **block.get("per_agent_route", {}).get(a, {})}
                         for a in block["per_agent"]])
    head = {k: block.get(k) for k in ("pearson_general", "ceiling_pearson_general",
                                      "pearson_specific", "pearson_reconstruction",
                                      "lane_bias", "pooled_lane_bias", "collision_gap",
                                      "collision_gap_truth")}
    timings = {s: json.loads((run / s / "timing.json").read_text())["wall_s"]
               for s in ("rollout", "ippo", "record", "grid")
               if (run / s / "timing.json").is_file()}
    fmt = ".3f"
    return (
        "# Route preferences on `exit`: IPPO, recordings, GRID\n\n"
        "Produced by `python -m sumo_grid.analysis.exit_routes RUN_DIR` from one run of the "
        "pipeline (command and settings in docs/notes/exit.md). Agents 0-1 prefer the ramp, 2-3 "
        "the mainline; `took_preferred` is the share of the vehicle-episodes that reached "
        "the split (`reached_split`) which took the preferred branch, `on_ramp` the share "
        "that took the ramp.\n\n"
        "Stage wall times (s, shared 2-core machine under load): "
        + ", ".join(f"{k} {v:.0f}" for k, v in timings.items()) + "\n\n"
        "## IPPO evaluation (SUMO)\n\n" + ev.to_markdown(index=False, floatfmt=fmt) + "\n\n"
        "## Recordings, per checkpoint\n\n" + rec.to_markdown(index=False, floatfmt=fmt)
        + "\n\n## GRID (held-out episodes, mean over GRID seeds)\n\n"
        + pd.DataFrame([head]).to_markdown(index=False, floatfmt=fmt) + "\n\n"
        "Per agent: `pearson_specific` (R_s against the true specific reward, lane and route "
        "together), and on the rows past the split the gap mean(preferred branch) - "
        "mean(other branch) of R_s and R_g beside the truth's (route in R_s: the R_s gap "
        "near the true specific gap; not in R_g: the R_g gap near the true general gap), "
        "and R_s against the unweighted route component.\n\n"
        + grid.to_markdown(index=False, floatfmt=fmt) + "\n")


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--out", type=Path, default=Path("docs/results/exit/README.md"))
    args = parser.parse_args(argv)
    text = report(args.run)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(args.out, text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
