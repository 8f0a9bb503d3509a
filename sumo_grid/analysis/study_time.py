"""The study's time per stage, measured on finished runs and projected to other budgets.

    python -m sumo_grid.analysis.study_time RUN... [--budget paper,study] [--out FILE.md]

For every stage: the wall and CPU minutes of each run's ``timing.json``, averaged over the
runs of each simulator, and the stage's work in its own unit, computed from the run's
configuration by ``stage_work`` (the same quantities the stages report: training env
steps, recorded episodes, ...). The projection to each ``--budget`` preset scales each stage's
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

A run that has not finished (a long budget stopped, or still going) gets a section of its
own: each stage under way with the share of its work logged so far and the measured rate
(``in_progress``: PPO updates from ``updates.csv``, GRID epochs from the grid stage's
TensorBoard log), the stages not started, and the tables its finished stages wrote.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from sumo_grid.study.layout import STAGE_ORDER, RunLayout, stage_rank


@dataclass(frozen=True)
class Work:
    """A stage's work in its dominant unit."""

    amount: float
    unit: str


def stage_work(cfg: Any, n_envs: int | None = None) -> dict[str, Work]:
    """Each stage's work under the composed run configuration ``cfg``; ``n_envs``: the
    env processes (default: as the stages resolve ``ippo.n_envs`` on this machine)."""
    from sumo_grid.rl import training
    from sumo_grid.rl.ppo_settings import env_steps, ppo_settings
    from sumo_grid.rollout.modes import eval_modes

    envs = int(n_envs) if n_envs else training.n_processes(cfg.ippo.n_envs)

    def ppo_steps(overrides: Any) -> int:
        return env_steps(ppo_settings(cfg.ippo, overrides), envs)

    recorded = len(training.recorded_levels(cfg)) * int(cfg.record.episodes)
    epochs, fits, width = grid_shape(cfg)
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


def grid_shape(cfg: Any) -> tuple[int, int, int]:
    """The grid stage's epochs per fit, fits (GRID seeds x fitted presets) and R_g width
    under the composed run configuration ``cfg``."""
    from sumo_grid.grid.config import load_preset

    gcfg = cfg.grid
    preset = load_preset(str(gcfg.preset), dict(gcfg.overrides) if gcfg.overrides else {})
    fits = len(gcfg.seeds) * len(dict.fromkeys([str(gcfg.preset), *map(str, gcfg.compare)]))
    return int(preset.epochs), fits, int(preset.general.hidden)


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
        # A stage that finished before timing.json summed its sittings ("sittings") holds
        # the last one only: for ippo, add the training's logged wall time.
        resumed = (stage == "ippo" and "sittings" not in record
                   and _resumed_training(layout))
        if resumed:
            wall += _training_wall(layout)
            cpu = float("nan")  # the earlier invocations' CPU time was not recorded
        rows.append({"run": run_dir.name, "simulator": str(cfg.simulator), "stage": stage,
                     "wall_s": wall, "cpu_s": cpu, "resumed": resumed,
                     "work": work[stage].amount, "unit": work[stage].unit,
                     "budget": str(cfg.get("budget", "?")), "scenario": str(cfg.scenario),
                     "n_envs": n_envs})
    return pd.DataFrame(rows)


TRAINING_STAGES = ("ippo", "generalist", "baselines", "finetune")
"""The stages whose work is PPO env steps, logged per update in ``updates.csv``."""


def _step_logs(layout: RunLayout, stage: str) -> tuple[list[pd.DataFrame], str]:
    """A stage's logs of its steps, one frame per log with each step's wall ``seconds``,
    and what a step is: a PPO update (``updates.csv``, which also holds ``env_steps``) or
    a GRID epoch (the grid stage's TensorBoard scalars, timed by their wall clock: a fit's
    first epoch has no start stamp, so each fit's log counts from its second epoch on)."""
    folder = layout.stage(stage)
    if not folder.is_dir():
        return [], ""
    if stage in TRAINING_STAGES:
        return [pd.read_csv(f) for f in sorted(folder.rglob("updates.csv"))], "PPO update"
    if stage != "grid":
        return [], ""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    logs = []
    for fit in sorted(p for p in (folder / "tb").glob("*") if p.is_dir()):
        events = EventAccumulator(str(fit), size_guidance={"scalars": 0})
        events.Reload()
        if "losses/total" in events.Tags().get("scalars", []):
            stamps = pd.Series([e.wall_time for e in events.Scalars("losses/total")])
            logs.append(pd.DataFrame({"seconds": stamps.diff().dropna()}))
    return logs, "GRID epoch"


def in_progress(run_dir: Path) -> pd.DataFrame:
    """One row per stage of ``run_dir`` that started and has not finished (no
    ``timing.json``) and logs its steps (the PPO stages, the grid stage): the steps and
    wall seconds logged so far, the share of the stage's work they are, the measured rate
    and the time left at that rate. A stage that cannot finish in one sitting is published
    this way: what finished and its rate."""
    from omegaconf import OmegaConf

    layout = RunLayout(run_dir)
    cfg = OmegaConf.create(layout.config())
    work = stage_work(cfg, _n_envs(layout))
    rows = []
    for stage in (*TRAINING_STAGES, "grid"):
        logs, step = _step_logs(layout, stage)
        logs = [f for f in logs if len(f)]
        if layout.timing(stage).is_file() or not logs:
            continue
        seconds = pd.concat([f["seconds"] for f in logs])
        if stage == "grid":  # each epoch of each fit is an equal share of the work
            epochs, fits, _ = grid_shape(cfg)
            done = len(seconds) / (epochs * fits)
        else:
            done = float(sum(f["env_steps"].max() for f in logs)) / work[stage].amount
        wall = float(seconds.sum())
        rows.append({"run": run_dir.name, "simulator": str(cfg.simulator),
                     "budget": str(cfg.get("budget", "?")), "stage": stage,
                     "step": step, "steps": len(seconds), "done": done,
                     "wall (min)": wall / 60, "median s/step": float(seconds.median()),
                     "unit": work[stage].unit, "of": work[stage].amount,
                     "per s": done * work[stage].amount / wall,
                     "left (min)": wall * (1 - done) / done / 60})
    return pd.DataFrame(rows)


def not_started(run_dir: Path) -> list[str]:
    """The timed stages of ``run_dir`` that have neither finished (``timing.json``) nor
    logged a step (``_step_logs``), in pipeline order; the ippo stage of a run
    recording the rule-based drivers is off, not waiting."""
    from omegaconf import OmegaConf

    from sumo_grid.policies.drivers import records_drivers

    layout = RunLayout(run_dir)
    cfg = OmegaConf.create(layout.config())
    off = {"ippo"} if records_drivers(cfg) else set()
    return [n for n in STAGE_ORDER if n not in off and not layout.timing(n).is_file()
            and not any(len(f) for f in _step_logs(layout, n)[0])]


def stage_tables(run_dir: Path) -> list[tuple[str, str, str]]:
    """(stage, file name, markdown) of every table a finished stage of ``run_dir`` wrote
    at its top level (e.g. ippo's ``lane_occupancy.md``): what an unfinished run has to
    show so far."""
    layout = RunLayout(run_dir)
    return [(n, f.name, f.read_text().strip()) for n in STAGE_ORDER
            if layout.timing(n).is_file() for f in sorted(layout.stage(n).glob("*.md"))]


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


def table(frame: pd.DataFrame, budgets: str | list[str] | None) -> pd.DataFrame:
    """Per simulator, budget and stage: mean wall and CPU minutes over the runs and, for
    each of ``budgets`` (presets), the stage's work there, its ratio to the run's and the
    projected CPU and wall minutes there. Runs of different budgets are never averaged
    together."""
    from sumo_grid.launch import compose

    targets = [budgets] if isinstance(budgets, str) else list(budgets or [])
    rows = []
    for (sim, run_budget, stage), g in frame.groupby(["simulator", "budget", "stage"],
                                                     sort=False):
        row = {"simulator": sim, "budget": run_budget, "stage": stage, "runs": len(g),
               "wall (min)": g["wall_s"].mean() / 60, "CPU (min)": g["cpu_s"].mean() / 60,
               "unit": g["unit"].iloc[0] + (" (resumed: wall from updates.csv, CPU "
                                            "not recorded)" if g["resumed"].any() else ""),
               "work": g["work"].iloc[0]}
        used = g["cpu_s"].sum(min_count=1) / g["wall_s"].sum()  # cores kept busy
        for budget in targets:
            target = stage_work(compose([f"scenario={g['scenario'].iloc[0]}",
                                         f"simulator={sim}", f"budget={budget}"]),
                                int(g["n_envs"].iloc[0]) if g["n_envs"].notna().all()
                                else None)[stage]
            ratio = target.amount / g["work"].iloc[0] if g["work"].iloc[0] else float("nan")
            # Without CPU time (a resumed stage) the wall time scales on its own.
            wall = row["wall (min)"] * ratio if pd.isna(used) else \
                row["CPU (min)"] * ratio / used
            row |= {f"{budget} work": target.amount, f"{budget} ratio": ratio,
                    f"{budget} CPU (min)": row["CPU (min)"] * ratio,
                    f"{budget} wall (min)": wall}
        rows.append(row)
    out = pd.DataFrame(rows)
    if out.empty:
        return out
    out["_rank"] = out["stage"].map(stage_rank)
    return out.sort_values(["simulator", "budget", "_rank"]).drop(columns="_rank")\
        .reset_index(drop=True)


def totals(tab: pd.DataFrame) -> pd.DataFrame:
    """The per-simulator and per-budget sums of the time columns (NaN where a stage has
    no figure: a total without it would pass for the whole)."""
    cols = [c for c in tab.columns if c.endswith("(min)")]
    groups = tab.groupby(["simulator", "budget"], sort=False)[cols]
    return groups.sum(min_count=1).where(~groups.apply(lambda g: g.isna().any()))\
        .reset_index()


def markdown(frame: pd.DataFrame, budgets: list[str] | None, command: str, note: str = "",
             progress: pd.DataFrame | None = None,
             waiting: dict[str, list[str]] | None = None,
             tables: dict[str, list[tuple[str, str, str]]] | None = None) -> str:
    """The results page; ``note``: how the runs were run (the machine's load), under the
    heading. For the runs that have not finished: ``progress``, the ``in_progress`` rows;
    ``waiting``, per run, the stages not started (``not_started``); ``tables``, per run,
    its finished stages' tables (``stage_tables``)."""
    progress = pd.DataFrame() if progress is None else progress
    runs = sorted({*frame.get("run", []), *progress.get("run", [])})
    lines = ["# The study's time per stage", "",
             f"Generated by `{command}` from {len(runs)} run(s) ({', '.join(runs)}).", "",
             *([note, ""] if note else [])]
    if not frame.empty:
        lines += ["## Finished stages", "", *_finished_section(frame, budgets or [])]
    unfinished = sorted({*progress.get("run", []), *(r for r, n in (waiting or {}).items()
                                                       if n)})
    if not unfinished:
        return "\n".join(lines)
    lines += ["## Runs that have not finished", ""]
    if not progress.empty:
        fmt = progress.copy()
        fmt["of"] = fmt["of"].map(lambda v: f"{v:.3g}")
        lines += ["Stages under way, from each stage's own log: its `updates.csv` files (wall "
                  "seconds per PPO update, each learner's) or, for the grid stage, its "
                  "TensorBoard scalars (one per epoch of each fit). `done` is the share of "
                  "the stage's work (`of`, in `unit`) logged so far, `per s` the work per "
                  "wall second, and the time left is the rest of the work at that rate (for "
                  "the grid stage an upper bound: early stopping can end a fit sooner).", "",
                  fmt.to_markdown(index=False, floatfmt=".3g"), ""]
    for run in unfinished:
        if (waiting or {}).get(run):
            lines += [f"Not started in {run}: {', '.join(waiting[run])}.", ""]
        for stage, name, text in (tables or {}).get(run, []):
            lines += [f"### {run}, finished stage {stage}: `{stage}/{name}`", "", text, ""]
    return "\n".join(lines)


def _finished_section(frame: pd.DataFrame, budgets: list[str]) -> list[str]:
    """The page's lines for the finished stages: the measured table, one projection table
    per budget of ``budgets``, the totals."""
    tab = table(frame, budgets)
    fmt = tab.copy()
    for c in fmt.columns:
        if c.endswith("(min)") or c.endswith("ratio"):
            fmt[c] = fmt[c].map(lambda v: f"{v:.1f}")
        elif c.endswith("work"):
            fmt[c] = fmt[c].map(lambda v: f"{v:.3g}")
    keys = ["simulator", "budget", "stage"]
    measured_cols = [*keys, "runs", "wall (min)", "CPU (min)", "unit", "work"]
    lines = [f"Budget {', '.join(sorted(set(frame['budget'])))}: wall and CPU minutes per "
             "stage from each run's `timing.json`, the mean over the runs of a simulator. "
             "CPU time counts the stage's process and its finished env workers; on a shared "
             "machine wall time also holds the waits for the cores.", "",
             fmt[measured_cols].to_markdown(index=False), ""]
    for budget in budgets:
        cols = [f"{budget} work", f"{budget} ratio", f"{budget} CPU (min)",
                f"{budget} wall (min)"]
        lines += [f"Projected to `budget={budget}`: each stage's CPU time scaled by its "
                  f"work there over its work in the run (work in the stage's unit; method: "
                  "`sumo_grid/analysis/study_time.py`'s docstring), the wall time by the "
                  "stage's own CPU/wall ratio.", "",
                  fmt[[*keys, "CPU (min)", *cols]].to_markdown(index=False), ""]
    lines += ["Totals over the finished stages, per simulator and budget (minutes):", "",
              totals(tab).to_markdown(index=False, floatfmt=".1f"), ""]
    return lines


def main(argv: list[str] | None = None) -> int:
    """The command line: one ``error:`` line and exit 2 on bad input."""
    parser = argparse.ArgumentParser(prog="python -m sumo_grid.analysis.study_time",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path,
                        help="run directories (finished, or with a training stage under way)")
    parser.add_argument("--budget", default=None,
                        help="project to these budget presets (comma-separated)")
    parser.add_argument("--out", type=Path, default=None, help="write the page here")
    parser.add_argument("--note", default="", help="how the runs were run, for the page")
    args = parser.parse_args(argv)
    budgets = [b.strip() for b in (args.budget or "").split(",") if b.strip()]
    missing = [str(r) for r in args.runs if not RunLayout(r).run_json.is_file()]
    if missing:
        print(f"error: no run.json in {', '.join(missing)}. Fix: give run directories "
              "(out=...) of finished runs", file=sys.stderr)
        return 2
    frame = pd.concat([measured(r) for r in args.runs], ignore_index=True)
    progress = pd.concat([in_progress(r) for r in args.runs], ignore_index=True)
    if frame.empty and progress.empty:
        print("error: the runs have no finished stage (no timing.json) and no stage under "
              "way (no updates.csv or GRID log). Fix: run the study first", file=sys.stderr)
        return 2
    command = "python -m sumo_grid.analysis.study_time " + " ".join(
        # The paths as given (the command regenerates the page: bundles under docs/ too),
        # but never an absolute path of this machine.
        [*(f"runs/{r.name}" if r.is_absolute() else r.as_posix() for r in args.runs),
         *(["--budget", args.budget] if args.budget else [])])
    from sumo_grid.launch import UsageError

    try:
        waiting = {r.name: not_started(r) for r in args.runs}
        unfinished = {r.name for r in args.runs if waiting[r.name]} | set(
            progress.get("run", []))
        text = markdown(frame, budgets, command, args.note, progress, waiting,
                        {r.name: stage_tables(r) for r in args.runs if r.name in unfinished})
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
