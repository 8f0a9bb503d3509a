"""The study's time per stage, measured on finished runs and projected to another budget.

    python -m sumo_grid.analysis.study_time RUN... [--budget paper] [--out FILE.md]

For every stage: the wall and CPU minutes of each run's ``timing.json``, averaged over the
runs of each simulator, and the stage's work in its own unit, computed from the run's
configuration by ``stage_work`` (the same quantities the stages report: training env
steps, recorded episodes, ...). The projection to ``--budget`` scales each stage's
measured CPU time by the ratio of its work under that budget to its work in the run, so
it is linear in the stage's dominant unit and says nothing about what the unit leaves out:

- ``grid``: recorded episodes x epochs x fits (GRID seeds and compared presets) x the
  width of R_g squared over the run's (R_g's matmuls dominate; R_s and the embedding net do
  not grow with it), an upper bound where early stopping ends fits sooner;
- ``finetune``: the fine-tuned policies' PPO steps; a Wrong Specialist trained from scratch
  (only when no IPPO agent of that lane passes the expert bar) is left out;
- ``evaluate``: episodes per policy x modes (the number of policies and simulators is the
  same under every budget).

The projected wall time divides the projected CPU time by the run's own CPU/wall ratio
for that stage (how much of the machine the stage used). A shared machine inflates wall
time; CPU time is the steadier figure.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from sumo_grid.study.layout import RunLayout, stage_rank


@dataclass(frozen=True)
class Work:
    """A stage's work in its dominant unit."""

    amount: float
    unit: str


def stage_work(cfg: Any, n_envs: int | None = None) -> dict[str, Work]:
    """Each stage's work under the composed run configuration ``cfg``; ``n_envs``: the
    env processes (default: as the stages resolve ``ippo.n_envs`` on this machine)."""
    from sumo_grid.grid.config import load_preset
    from sumo_grid.rl import training
    from sumo_grid.rl.ppo_settings import env_steps, ppo_settings
    from sumo_grid.rollout.evaluation import eval_modes

    envs = int(n_envs) if n_envs else training.n_processes(cfg.ippo.n_envs)

    def ppo_steps(overrides: Any) -> int:
        return env_steps(ppo_settings(cfg.ippo, overrides), envs)

    recorded = len(training.recorded_levels(cfg)) * int(cfg.record.episodes)
    gcfg = cfg.grid
    overrides = dict(gcfg.overrides) if gcfg.overrides else {}
    preset = load_preset(str(gcfg.preset), overrides)
    width, epochs = int(preset.general.hidden), int(preset.epochs)
    fits = len(gcfg.seeds) * len(dict.fromkeys([str(gcfg.preset), *map(str, gcfg.compare)]))
    tuned = len(list(cfg.finetune.policies))
    modes = len(eval_modes(cfg))
    return {
        "rollout": Work(float(cfg.rollout.episodes), "episodes per policy"),
        "ippo": Work(float(env_steps(cfg.ippo, envs)), "training env steps"),
        "record": Work(float(recorded + int(cfg.record.expert_episodes)),
                       "recorded episodes"),
        "grid": Work(float(recorded * epochs * fits) * width ** 2,
                     "episodes x epochs x fits x width^2"),
        "generalist": Work(float(ppo_steps(cfg.generalist.ppo)
                                 * (1 + len(list(cfg.generalist.controls)))),
                           "training env steps (generalist and controls)"),
        "baselines": Work(float(ppo_steps(cfg.baselines.airl.ppo)), "AIRL env steps"),
        "finetune": Work(float(ppo_steps(cfg.finetune.ppo) * tuned),
                         "fine-tuning env steps"),
        "evaluate": Work(float(int(cfg.evaluate.episodes) * modes),
                         "episodes per policy x modes"),
    }


def measured(run_dir: Path) -> pd.DataFrame:
    """One row per stage of a finished run: its wall and CPU seconds and its work."""
    from omegaconf import OmegaConf

    layout = RunLayout(run_dir)
    info = json.loads(layout.run_json.read_text())
    cfg = OmegaConf.create(info["config"])
    n_envs = _n_envs(layout)
    work = stage_work(cfg, n_envs)
    rows = []
    for timing in layout.timings():
        stage = timing.parent.name
        record = json.loads(timing.read_text())
        if stage not in work:
            continue
        wall, cpu = float(record["wall_s"]), float(record.get("cpu_s", float("nan")))
        resumed = stage == "ippo" and _resumed_training(layout)
        if resumed:  # timing.json holds the last invocation only: add the training's wall
            wall += _training_wall(layout)
            cpu = float("nan")  # the earlier invocations' CPU time was not recorded
        rows.append({"run": run_dir.name, "simulator": str(cfg.simulator), "stage": stage,
                     "wall_s": wall, "cpu_s": cpu, "resumed": resumed,
                     "work": work[stage].amount, "unit": work[stage].unit,
                     "budget": str(cfg.get("budget", "?")), "scenario": str(cfg.scenario),
                     "n_envs": n_envs})
    return pd.DataFrame(rows)


def _resumed_training(layout: RunLayout) -> bool:
    """Whether the ippo stage's last invocation trained less than the whole run (it
    resumed, or found the training finished and only evaluated)."""
    try:
        training = json.loads(layout.metrics("ippo").read_text())["training"]
        return int(training["env_steps_this_run"]) < int(training["env_steps"])
    except (OSError, KeyError, ValueError, TypeError):
        return False


def _training_wall(layout: RunLayout) -> float:
    """Wall seconds of every update in ``ippo/updates.csv`` (each invocation's)."""
    path = layout.stage("ippo") / "updates.csv"
    return float(pd.read_csv(path)["seconds"].sum()) if path.is_file() else float("nan")


def _n_envs(layout: RunLayout) -> int | None:
    """The env processes the run's ippo stage used (its metrics), else None."""
    try:
        return int(json.loads(layout.metrics("ippo").read_text())["n_envs"])
    except (OSError, KeyError, ValueError, TypeError):
        return None


def table(frame: pd.DataFrame, budget: str | None) -> pd.DataFrame:
    """Per simulator and stage: mean wall and CPU minutes over the runs and, with
    ``budget``, the projected CPU and wall minutes there."""
    from sumo_grid.run import compose

    rows = []
    for (sim, stage), g in frame.groupby(["simulator", "stage"], sort=False):
        row = {"simulator": sim, "stage": stage, "runs": len(g),
               "wall (min)": g["wall_s"].mean() / 60, "CPU (min)": g["cpu_s"].mean() / 60,
               "unit": g["unit"].iloc[0] + (" (resumed: wall from updates.csv, CPU "
                                            "not recorded)" if g["resumed"].any() else ""),
               "work": g["work"].iloc[0]}
        if budget:
            target = stage_work(compose([f"scenario={g['scenario'].iloc[0]}",
                                         f"simulator={sim}", f"budget={budget}"]),
                                int(g["n_envs"].iloc[0]) if g["n_envs"].notna().all()
                                else None)[stage]
            ratio = target.amount / g["work"].iloc[0] if g["work"].iloc[0] else float("nan")
            used = g["cpu_s"].sum(min_count=1) / g["wall_s"].sum()  # cores kept busy
            # Without CPU time (a resumed stage) the wall time scales on its own.
            wall = row["wall (min)"] * ratio if pd.isna(used) else \
                row["CPU (min)"] * ratio / used
            row |= {f"{budget} work": target.amount, "ratio": ratio,
                    f"{budget} CPU (min)": row["CPU (min)"] * ratio,
                    f"{budget} wall (min)": wall}
        rows.append(row)
    out = pd.DataFrame(rows)
    if out.empty:
        return out
    out["_rank"] = out["stage"].map(stage_rank)
    return out.sort_values(["simulator", "_rank"]).drop(columns="_rank").reset_index(drop=True)


def totals(tab: pd.DataFrame) -> pd.DataFrame:
    """The per-simulator sums of the time columns (NaN where a stage has no figure: a
    total without it would pass for the whole)."""
    cols = [c for c in tab.columns if c.endswith("(min)")]
    return tab.groupby("simulator", sort=False)[cols].sum(min_count=1).where(
        ~tab.groupby("simulator", sort=False)[cols].apply(lambda g: g.isna().any()))\
        .reset_index()


def markdown(frame: pd.DataFrame, budget: str | None, command: str, note: str = "") -> str:
    """The results page; ``note``: how the runs were run (the machine's load), under the
    heading."""
    tab = table(frame, budget)
    budgets = ", ".join(sorted(set(frame["budget"])))
    lines = ["# The study's time per stage", "",
             f"Generated by `{command}` from {frame['run'].nunique()} finished run(s) "
             f"(budget {budgets}; {', '.join(sorted(frame['run'].unique()))}).", "",
             "Wall and CPU minutes per stage from each run's `timing.json`, the mean over "
             "the runs of a simulator. CPU time counts the stage's process and its finished "
             "env workers; on a shared machine wall time also holds the waits for the "
             "cores.", "", *([note, ""] if note else [])]
    if budget:
        lines += [f"Projected to `budget={budget}`: each stage's CPU time scaled by its work "
                  f"there over its work in the run (work in the stage's unit; method: "
                  "`sumo_grid/analysis/study_time.py`'s docstring), the wall time by the "
                  "stage's own CPU/wall ratio.", ""]
    fmt = tab.copy()
    for c in fmt.columns:
        if c.endswith("(min)") or c == "ratio":
            fmt[c] = fmt[c].map(lambda v: f"{v:.1f}")
        elif c.endswith("work"):
            fmt[c] = fmt[c].map(lambda v: f"{v:.3g}")
    lines += [fmt.to_markdown(index=False), "", "Totals per simulator (minutes):", "",
              totals(tab).to_markdown(index=False, floatfmt=".1f"), ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """The command line: one ``error:`` line and exit 2 on bad input."""
    parser = argparse.ArgumentParser(prog="python -m sumo_grid.analysis.study_time",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, help="finished run directories")
    parser.add_argument("--budget", default=None, help="project to this budget preset")
    parser.add_argument("--out", type=Path, default=None, help="write the page here")
    parser.add_argument("--note", default="", help="how the runs were run, for the page")
    args = parser.parse_args(argv)
    missing = [str(r) for r in args.runs if not RunLayout(r).run_json.is_file()]
    if missing:
        print(f"error: no run.json in {', '.join(missing)}. Fix: give run directories "
              "(out=...) of finished runs", file=sys.stderr)
        return 2
    frame = pd.concat([measured(r) for r in args.runs], ignore_index=True)
    if frame.empty:
        print("error: the runs have no finished stage (no timing.json). Fix: run the study "
              "first", file=sys.stderr)
        return 2
    command = "python -m sumo_grid.analysis.study_time " + " ".join(
        [*(f"runs/{r.name}" for r in args.runs),
         *(["--budget", args.budget] if args.budget else [])])
    from sumo_grid.run import UsageError

    try:
        text = markdown(frame, args.budget, command, args.note)
    except UsageError as err:  # a budget the config cannot compose
        print(f"error: {err}", file=sys.stderr)
        return 2
    if args.out:
        from sumo_grid.atomic import write_text_atomic

        write_text_atomic(args.out, text + "\n")
        print(f"wrote {args.out}")
    else:
        print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
