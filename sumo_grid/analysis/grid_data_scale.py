"""GRID against the amount of recorded data: the same demonstrators recorded at several
multiples of a run's ``record.episodes``, GRID fitted to each at the run's width and GRID
seeds, and a generalist trained on each fit.

    python -m sumo_grid.analysis.grid_data_scale runs/4lane-sumo-seed0 --scales 1 4 16 \\
        --work runs/data-scale --out docs/results/grid_data_scale.md

For each scale ``s`` a run folder ``WORK/x<s>`` gets a copy of the base run's finished
``ippo`` stage (the same checkpoints) and runs the stages record, grid and generalist with
``record.episodes`` times ``s`` (no expert demonstrations: nothing here imitates) and no
generalist controls; every other setting is the base run's (scenario, simulator, seed,
budget). The stages resume as in any run, so an interrupted scale continues where it
stopped. The page shows, per scale:

- GRID's figures on its held-out episodes, as the mean and [min-max] over the GRID seeds:
  ``pearson_general`` beside the ceiling's (the (s, a) regression on the true general
  reward), the speed-matched collision response beside the true reward's,
  ``pearson_specific``, and ``lane_bias`` beside the pooled fit's;
- the generalist (PPO on the kept GRID seed's R_g) on the run's evaluation seeds in its
  training simulator, greedy and sampled: general return and crash rate, mean ± s.e. over
  vehicle-episodes.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sumo_grid.atomic import write_json_atomic, write_text_atomic
from sumo_grid.study.layout import RunLayout

GRID_FIGURES: tuple[tuple[str, str], ...] = (
    ("pearson_general", "pearson_general"),
    ("collision_gap_matched", "matched collision response"),
    ("pearson_specific", "pearson_specific"),
    ("lane_bias", "lane_bias"),
)
"""GRID's per-seed figures on the page: (key in the grid stage's ``per_seed``, label)."""


def scale_overrides(base: Path, scale: int, out: Path) -> list[str]:
    """The ``sumo_grid.run`` overrides of scale ``scale`` of run ``base``, into ``out``."""
    config = RunLayout(base).config()
    episodes = int(config["record"]["episodes"]) * int(scale)
    seeds = ",".join(str(int(s)) for s in config["grid"]["seeds"])
    return [f"scenario={config['scenario']}", f"simulator={config['simulator']}",
            f"seed={config['seed']}", f"budget={config.get('budget', 'default')}",
            f"backend={config['backend']}", f"record.episodes={episodes}",
            "record.expert_episodes=0", f"grid.seeds=[{seeds}]", "generalist.controls=[]",
            "stages=[record,grid,generalist]", f"out={out}",
            f"progress={str(bool(config.get('progress'))).lower()}"]


def run_scale(base: Path, scale: int, work: Path, extra: list[str]) -> dict[str, Any]:
    """Record, fit and train scale ``scale`` (resumable); its figures."""
    from sumo_grid.launch import compose, run

    out = work / f"x{scale}"
    ippo = RunLayout(out).stage("ippo")
    if not ippo.is_dir():
        source = RunLayout(base).stage("ippo")
        if not RunLayout(base).metrics("ippo").is_file():
            raise FileNotFoundError(f"{source}: no finished ippo stage. Fix: give a run "
                                    "whose ippo stage finished")
        shutil.copytree(source, out / ".ippo.partial", dirs_exist_ok=True)
        (out / ".ippo.partial").rename(ippo)
    cfg = compose(scale_overrides(base, scale, out) + extra)
    run(cfg)
    return {"scale": scale, **figures(out, cfg)}


def figures(run_dir: Path, cfg: Any) -> dict[str, Any]:
    """GRID's per-seed figures and the generalist's, greedy and sampled (cached in
    ``data_scale.json`` beside the stages, keyed by the generalist's fingerprint)."""
    layout = RunLayout(run_dir)
    cache = run_dir / "data_scale.json"
    key = layout.fingerprint("generalist").read_text().strip()
    if cache.is_file():
        held = json.loads(cache.read_text())
        if held.get("generalist_print") == key:
            return held["figures"]
    grid = json.loads(layout.metrics("grid").read_text())
    record = json.loads(layout.metrics("record").read_text())
    preset = grid["presets"][grid["preset"]]
    out: dict[str, Any] = {
        "episodes": int(record["episodes_per_checkpoint"]) * len(record["checkpoints"]),
        "rows": int(record["rows"]), "kept_seed": preset["kept_seed"],
        "per_seed": {k: [float(s[k]) for s in preset["per_seed"]] for k, _ in GRID_FIGURES},
        "ceiling_pearson_general": preset["ceiling_pearson_general"],
        "pooled_lane_bias": preset["pooled_lane_bias"],
        "truth_collision_gap_matched": float(np.mean(
            [s["collision_gap_matched_truth"] for s in preset["per_seed"]])),
        "generalist": generalist_figures(cfg, layout)}
    write_json_atomic(cache, {"generalist_print": key, "figures": out})
    return out


def generalist_figures(cfg: Any, layout: RunLayout) -> dict[str, dict[str, float]]:
    """The generalist in its training simulator on the run's evaluation seeds, per mode:
    general return and crash rate, mean and s.e. over vehicle-episodes."""
    from sumo_grid.envs.pool import EnvPool
    from sumo_grid.policies.folder import load_policy
    from sumo_grid.rl import training
    from sumo_grid.rollout.evaluation import (
        env_spec,
        eval_duration,
        eval_seeds,
        evaluate_teams,
        team_of,
    )
    from sumo_grid.rollout.modes import MODES

    policy = load_policy(layout.policy("generalist"))
    out = {}
    with EnvPool(env_spec(cfg, eval_duration(cfg)),
                 training.n_processes(cfg.evaluate.n_envs)) as pool:
        team = {"generalist": team_of(policy, pool.possible_agents)}
        for mode in MODES:
            summary = evaluate_teams(pool, team, eval_seeds(cfg),
                                     deterministic=mode == "greedy")[0]["generalist"]
            out[mode] = {k: float(summary[m][s]) for k, (m, s) in {
                "return": ("return", "mean"), "return_se": ("return", "se"),
                "crash_rate": ("crash_rate", "mean"), "crash_rate_se": ("crash_rate", "se")
            }.items()}
    return out


def table(rows: list[dict[str, Any]]) -> pd.DataFrame:
    """One row per scale, the cells formatted for the page."""

    def spread(values: list[float]) -> str:
        return f"{np.mean(values):.2f} [{min(values):.2f}, {max(values):.2f}]"

    out = []
    for r in rows:
        cells: dict[str, Any] = {"scale": f"{r['scale']}x", "episodes": r["episodes"],
                                 "rows": r["rows"]}
        seeds = r["per_seed"]
        cells["pearson_general"] = spread(seeds["pearson_general"])
        cells["ceiling"] = f"{r['ceiling_pearson_general']:.2f}"
        cells["matched collision response"] = spread(seeds["collision_gap_matched"])
        cells["truth's"] = f"{r['truth_collision_gap_matched']:.2f}"
        cells["pearson_specific"] = spread(seeds["pearson_specific"])
        cells["lane_bias"] = spread(seeds["lane_bias"])
        cells["pooled lane_bias"] = f"{r['pooled_lane_bias']:.2f}"
        for mode, g in r["generalist"].items():
            cells[f"return ({mode})"] = f"{g['return']:.2f} ± {g['return_se']:.2f}"
            cells[f"crash rate ({mode})"] = f"{g['crash_rate']:.2f} ± {g['crash_rate_se']:.2f}"
        out.append(cells)
    return pd.DataFrame(out)


def plot(rows: list[dict[str, Any]], path: Path, title: str) -> None:
    """Four panels against the number of recorded episodes (log scale): GRID's figures
    per seed (dots) and their mean (line), the references dashed, the generalist's
    return with its s.e."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = np.array([r["episodes"] for r in rows], dtype=float)
    fig, axes = plt.subplots(1, 4, figsize=(16, 3.8))
    panels = [("pearson_general", "ceiling_pearson_general", "ceiling"),
              ("collision_gap_matched", "truth_collision_gap_matched", "true reward"),
              ("lane_bias", "pooled_lane_bias", "pooled")]
    for ax, (key, ref, ref_label) in zip(axes, panels, strict=False):
        values = np.array([r["per_seed"][key] for r in rows])
        for column in values.T:
            ax.scatter(x, column, s=14, color="tab:blue", alpha=0.5)
        ax.plot(x, values.mean(axis=1), color="tab:blue", marker="o", label="GRID (mean)")
        ax.plot(x, [r[ref] for r in rows], color="grey", ls="--", label=ref_label)
        if key == "lane_bias":
            specific = np.array([r["per_seed"]["pearson_specific"] for r in rows])
            ax.plot(x, specific.mean(axis=1), color="tab:green", marker="s",
                    label="pearson_specific (mean)")
        ax.set_title(dict(GRID_FIGURES)[key] if key != "lane_bias" else
                     "lane_bias and pearson_specific")
    ax = axes[3]
    for mode, colour in (("greedy", "tab:red"), ("sampled", "tab:orange")):
        ret = np.array([r["generalist"][mode]["return"] for r in rows])
        se = np.array([r["generalist"][mode]["return_se"] for r in rows])
        ax.errorbar(x, ret, yerr=se, color=colour, marker="o", capsize=3, label=mode)
    ax.set_title("generalist general return")
    for ax in axes:
        ax.set_xscale("log")
        ax.set_xticks(x, [f"{int(v)}" for v in x])
        ax.set_xlabel("recorded episodes")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def markdown(rows: list[dict[str, Any]], base: Path, command: str, png: str) -> str:
    """The results page."""
    config = RunLayout(base).config()
    seeds = len(config["grid"]["seeds"])
    return "\n".join([
        "# GRID against the amount of recorded data", "",
        f"Command: `{command}`", "",
        f"Base run: {config['scenario']} in {config['simulator']}, seed {config['seed']}, "
        f"budget {config.get('budget', 'default')}: its IPPO checkpoints, recorded at each "
        f"multiple of record.episodes={config['record']['episodes']} per checkpoint; GRID "
        f"fitted at the run's width with {seeds} GRID seeds (mean [min, max] over them, on "
        "each scale's own held-out episodes); the generalist trained on the kept seed's "
        f"R_g with the run's PPO budget, evaluated on {config['evaluate']['episodes']} "
        "evaluation seeds in its training simulator (mean ± s.e. over vehicle-episodes).",
        "", table(rows).to_markdown(index=False), "", f"![data scale]({png})", ""])


def main(argv: list[str] | None = None) -> int:
    """The command line: one ``error:`` line and exit 2 on bad input."""
    parser = argparse.ArgumentParser(prog="python -m sumo_grid.analysis.grid_data_scale",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="a run whose ippo stage finished")
    parser.add_argument("--scales", type=int, nargs="+", default=[1, 4, 16])
    parser.add_argument("--work", type=Path, default=Path("runs/data-scale"),
                        help="where the scales' run folders go")
    parser.add_argument("--out", type=Path, default=None, help="write the page here (.md)")
    parser.add_argument("--override", action="append", default=[], metavar="KEY=VALUE",
                        help="an extra sumo_grid.run override for every scale (repeatable)")
    args = parser.parse_args(argv)
    if not RunLayout(args.run).run_json.is_file():
        print(f"error: {args.run}: no run.json. Fix: give a run directory (out=...) whose "
              "ippo stage finished", file=sys.stderr)
        return 2
    if not args.scales or any(not 1 <= s <= 64 for s in args.scales):
        print(f"error: --scales {args.scales}: each must be in 1..64", file=sys.stderr)
        return 2
    from sumo_grid.launch import UsageError

    scales = sorted(set(args.scales))
    command = (f"python -m sumo_grid.analysis.grid_data_scale runs/{args.run.name} --scales "
               f"{' '.join(map(str, scales))} --work runs/{args.work.name}"
               + (f" --out {args.out}" if args.out else ""))
    rows: list[dict[str, Any]] = []
    for scale in scales:  # the page is rewritten after each scale: a partial one shows
        try:
            rows.append(run_scale(args.run, scale, args.work, list(args.override)))
        except (UsageError, FileNotFoundError) as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        if args.out is not None:
            png = args.out.with_suffix(".png")
            plot(rows, png, f"GRID against recorded data ({args.run.name})")
            write_text_atomic(args.out, markdown(rows, args.run, command, png.name) + "\n")
            print(f"wrote {args.out} and {png} ({len(rows)} of {len(scales)} scales)")
    if args.out is None:
        print(table(rows).to_markdown(index=False))
    return 0


if __name__ == "__main__":
    sys.exit(main())
