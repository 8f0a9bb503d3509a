"""The oracle's learning curve: how many generalist PPO updates until PPO on the true
general reward drives as well as the overtaker?

The Sensitivity check (``report.sensitivity``) asks the oracle control for at least
``ORACLE_AT_LEAST`` of the overtaker's greedy return, so that "GRID reaches the oracle"
means "GRID drives well". This trains the oracle exactly as the generalist stage does
(the run's ``ippo`` PPO settings with ``generalist.ppo`` on top, one policy shared by
every vehicle, the grid stage's range map of the true general reward, the run's seed)
for the largest rung, keeping a checkpoint at every rung; the learning rate and clip
range are constant, so checkpoint k is the oracle a budget of k updates trains. Each
checkpoint is then evaluated greedy on the run's evaluation seeds through the one
evaluation recipe, beside the overtaker, the crawler and IDLE::

    python -m sumo_grid.analysis.oracle_curve --run runs/oracle-curve-sumo-seed0 \\
        --rungs 20,40,80,160 --out docs/results/oracle_curve_4lane_paper.md

The run needs its record and grid stages (``stages=[record,grid]``). The training lives
in ``RUN/oracle_curve/`` and resumes there; the page, its CSV and PNG go to ``--out``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import pandas as pd
from omegaconf import OmegaConf

from sumo_grid.atomic import write_text_atomic, write_with_atomic
from sumo_grid.envs.pool import EnvPool
from sumo_grid.grid.true_general import TrueGeneralReward
from sumo_grid.policies.builtin import builtin_team
from sumo_grid.policies.team import LearnerMap
from sumo_grid.report import sensitivity, statistics
from sumo_grid.rl import training
from sumo_grid.rl.general_reward_hook import TrueGeneralRelabel
from sumo_grid.rl.ppo_settings import ppo_settings
from sumo_grid.rl.resume import run_key
from sumo_grid.rollout.evaluation import env_spec, eval_duration, eval_seeds, evaluate_teams
from sumo_grid.study.layout import RunLayout

LEARNER = "generalist"
"""The learner's name, the generalist stage's (one policy shared by every vehicle)."""

REFERENCES: tuple[str, ...] = ("overtaking", "crawler", "idle")
"""The references drawn beside the curve."""


def train_oracle(run: Path, rungs: list[int], progress: bool = False) -> tuple[Path, dict]:
    """The oracle trained for ``max(rungs)`` updates into ``run/oracle_curve/training``
    with a checkpoint at every rung (resumes there); the folder and the training
    summary."""
    cfg = OmegaConf.create(json.loads(RunLayout(run).run_json.read_text())["config"])
    layout = RunLayout(run)
    ppo = ppo_settings(cfg.ippo, cfg.generalist.ppo, learners="shared",
                       updates=max(rungs), checkpoints=sorted(rungs))
    # The generalist stage's oracle control, built as that stage builds it (an
    # investigation may not import a stage: the layering test).
    hook = TrueGeneralRelabel(TrueGeneralReward.load(layout.oracle_reward,
                                                     str(cfg.grid.reward_range)))
    folder = run / "oracle_curve" / "training"
    with EnvPool(env_spec(cfg, cfg.generalist.duration), training.n_processes(cfg.ippo.n_envs)
                 ) as pool:
        summary = training.train(
            ppo, pool, folder, seed=int(cfg.seed),
            key=run_key(cfg, ppo, f"oracle-curve/{layout.oracle_reward.read_text()}"),
            learners=LearnerMap.shared(list(pool.possible_agents), LEARNER), relabel=hook,
            trainer="oracle", progress=progress)
    return folder, summary


def curve(run: Path, folder: Path, rungs: list[int]) -> tuple[pd.DataFrame, object, list[int]]:
    """Every rung's checkpoint and the references, greedy on the run's evaluation seeds:
    their vehicle-episodes (column ``policy``: ``oracle@K`` or the reference's name)."""
    cfg = OmegaConf.create(json.loads(RunLayout(run).run_json.read_text())["config"])
    seeds = eval_seeds(cfg)
    with EnvPool(env_spec(cfg, eval_duration(cfg)), training.n_processes(cfg.ippo.n_envs)
                 ) as pool:
        teams = {f"oracle@{k}": training.checkpoint_policies(folder, k) for k in rungs}
        teams |= {name: builtin_team(name, pool.scenario) for name in REFERENCES}
        _, episodes = evaluate_teams(pool, teams, seeds, deterministic=True)
        return episodes, pool.scenario, seeds


def table(episodes: pd.DataFrame, scenario, rungs: list[int], steps_per_update: int
          ) -> pd.DataFrame:
    """One row per rung: return with interval, its share of the overtaker's (bounds from
    both intervals), length, crash rate, speed, entropy, and whether it reaches
    ``ORACLE_AT_LEAST``."""
    def est(name: str, fig: str) -> statistics.Estimate:
        return statistics.within_run(episodes[episodes["policy"] == name], fig, scenario)

    top = est("overtaking", "return")
    rows = []
    for k in rungs:
        name = f"oracle@{k}"
        ret = est(name, "return")
        share = statistics.ratio(ret, top)
        rows.append({"updates": k, "env_steps": k * steps_per_update, "return": ret.mean,
                     "return_low": ret.low, "return_high": ret.high,
                     "share_of_overtaker": share.mean, "share_low": share.low,
                     "share_high": share.high, "length": est(name, "length").mean,
                     "crash_rate": est(name, "crash_rate").mean,
                     "mean_speed": est(name, "mean_speed").mean,
                     "entropy_bits": est(name, "entropy_bits").mean,
                     "reaches": bool(share.mean is not None
                                     and share.mean >= sensitivity.ORACLE_AT_LEAST)})
    return pd.DataFrame(rows)


def plot(rows: pd.DataFrame, refs: dict[str, statistics.Estimate], path: Path, title: str
         ) -> None:
    """Return against updates with its interval, the references as horizontal lines."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    err = [rows["return"] - rows["return_low"], rows["return_high"] - rows["return"]]
    ax.errorbar(rows["updates"], rows["return"], yerr=err, marker="o", capsize=3,
                label="oracle (greedy, 95% interval)")
    styles = {"overtaking": "-", "crawler": ":", "idle": "--"}
    for name, e in refs.items():
        ax.axhline(e.mean, color="grey", linestyle=styles.get(name, "-"),
                   label=f"{name} {e.mean:.1f}")
    top = refs["overtaking"].mean
    ax.axhline(sensitivity.ORACLE_AT_LEAST * top, color="tab:red", linewidth=0.8,
               label=f"{sensitivity.ORACLE_AT_LEAST} x overtaker")
    ax.set_xscale("log", base=2)
    ax.set_xticks(list(rows["updates"]), [str(u) for u in rows["updates"]])
    ax.set_xlabel("generalist PPO updates")
    ax.set_ylabel("return per vehicle-episode")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """The command line: one ``error:`` line and exit 2 on bad input."""
    parser = argparse.ArgumentParser(prog="python -m sumo_grid.analysis.oracle_curve",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, required=True,
                        help="a run folder with its record and grid stages")
    parser.add_argument("--rungs", default="20,40,80,160", help="updates, comma-separated")
    parser.add_argument("--out", type=Path, required=True, help="markdown page (CSV, PNG beside)")
    parser.add_argument("--progress", action="store_true")
    args = parser.parse_args(argv)
    try:
        rungs = sorted({int(r) for r in args.rungs.split(",") if r})
    except ValueError:
        rungs = []
    if not rungs or rungs[0] < 1:
        print(f"error: --rungs {args.rungs}: need positive update counts, e.g. 20,40,80,160",
              file=sys.stderr)
        return 2
    layout = RunLayout(args.run)
    if not layout.oracle_reward.is_file():
        print(f"error: {args.run} has no {layout.relative(layout.oracle_reward)}; run its "
              "record and grid stages first: python -m sumo_grid.run out=RUN "
              "stages=[record,grid] (with the run's other settings)", file=sys.stderr)
        return 2
    folder, summary = train_oracle(args.run, rungs, args.progress)
    episodes, scenario, seeds = curve(args.run, folder, rungs)
    steps = int(summary["env_steps"]) // max(1, int(summary["updates"]))
    rows = table(episodes, scenario, rungs, steps)
    refs = {n: statistics.within_run(episodes[episodes["policy"] == n], "return", scenario)
            for n in REFERENCES}
    cfg = json.loads(layout.run_json.read_text())["config"]
    where = (f"`{cfg['scenario']}`, {cfg['simulator']}, demonstrators "
             f"{cfg['record']['demonstrators']}, seed {cfg['seed']}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    png = args.out.with_suffix(".png")
    plot(rows, refs, png, f"Oracle learning curve, {where}")
    write_with_atomic(args.out.with_suffix(".csv"), lambda tmp: rows.to_csv(tmp, index=False))
    reached = rows.loc[rows["reaches"], "updates"]
    shown = rows.assign(**{
        "return": [f"{r:.1f} [{lo:.1f}, {hi:.1f}]" for r, lo, hi in
                   zip(rows["return"], rows["return_low"], rows["return_high"], strict=True)],
        "share_of_overtaker": [f"{s:.2f} [{lo:.2f}, {hi:.2f}]" for s, lo, hi in
                               zip(rows["share_of_overtaker"], rows["share_low"],
                                   rows["share_high"], strict=True)]}).drop(
        columns=["return_low", "return_high", "share_low", "share_high"])
    log = pd.read_csv(folder / "updates.csv")  # every update's wall seconds, resumes too
    lines = [f"# Oracle learning curve: {where}", "",
             f"Regenerate with `python -m sumo_grid.analysis.oracle_curve --run RUN --rungs "
             f"{','.join(map(str, rungs))} --out {args.out}` on a run folder of "
             f"`python -m sumo_grid.run scenario={cfg['scenario']} "
             f"record.demonstrators={cfg['record']['demonstrators']} stages=[record,grid]`.",
             "",
             "PPO on the true general reward (the generalist stage's oracle control: its PPO "
             f"settings, {steps} env steps per update, one policy shared by every vehicle), "
             f"checkpoints of one training of {max(rungs)} updates, each evaluated greedy on "
             f"the run's {len(seeds)} evaluation seeds (all "
             f"{len(scenario.population.agents)} controlled vehicles driven by it) beside "
             "the references; return per vehicle-episode with its 95% bootstrap interval "
             "over vehicle-episodes; share of the overtaker's: the ratio of means between "
             "the bounds of both intervals.", "",
             shown.to_markdown(index=False, floatfmt=".2f"), "",
             "References (same seeds): " + ", ".join(
                 f"{n} {sensitivity.figure(e)}" for n, e in refs.items()), "",
             (f"The oracle first reaches {sensitivity.ORACLE_AT_LEAST} of the overtaker's "
              f"return at {int(reached.iloc[0])} updates "
              f"({int(reached.iloc[0]) * steps} env steps)." if len(reached) else
              f"No rung reaches {sensitivity.ORACLE_AT_LEAST} of the overtaker's return."),
             "",
             f"Training: {summary['updates']} updates, {summary['env_steps']} env steps, "
             f"{log['seconds'].sum():.0f} s wall ({log['seconds'].mean():.1f} s per update "
             f"on {training.n_processes(cfg['ippo']['n_envs'])} environment processes).", "",
             f"![oracle learning curve]({png.name})", ""]
    write_text_atomic(args.out, "\n".join(lines) + "\n")
    print(f"oracle curve: {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
