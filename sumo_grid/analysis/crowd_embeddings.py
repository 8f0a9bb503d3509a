"""GRID's agent embeddings w_p by preference group, from runs that differ in d only.

    python -m sumo_grid.analysis.crowd_embeddings RUN [RUN ...] [--out docs/results/crowd12]

Each RUN is a run folder with the stages ``record`` and ``grid`` done (for instance
``sumo-grid scenario=crowd12 stages=[rollout,ippo,record,grid] ...`` and the same with
``+grid.overrides.embedding_dim=2``). For every GRID seed of every run it reports the
embedding spread of the fit (``grid.spread.embedding_spread``, in the run's
``grid/metrics.json``) beside the spread of the same seed's embeddings at
initialisation (w_p ~ N(0, I), rebuilt from the run's GRID config and seed as
``grid.train.fit`` builds them), with the fit's held-out ``pearson_specific``; and, as
context, how often each preference group's agents held their own lane in the recordings.
Writes ``embeddings.md`` and ``embeddings.json`` to ``--out``, with the runs'
``population.csv`` and each run's ``grid/diagnostics.md`` as ``grid_<preset>_d<d>.md``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import torch

from sumo_grid.atomic import write_json_atomic, write_text_atomic
from sumo_grid.grid import GridDataset, GridModel, load_preset
from sumo_grid.grid.spread import embedding_spread, preference_groups
from sumo_grid.provenance import provenance, provenance_line

KEYS = ("within", "between", "ratio", "null_ratio", "p_value", "nearest_own")


def initial_spread(run: dict[str, Any], data: GridDataset, seed: int) -> dict[str, Any]:
    """The spread of seed ``seed``'s embeddings before training (as ``fit`` seeds them)."""
    grid = run["config"]["grid"]
    config = load_preset(grid["preset"], {**(grid.get("overrides") or {}), "seed": int(seed)})
    torch.manual_seed(config.seed)
    model = GridModel(config, data.state_dim, data.n_agents, data.n_actions)
    return embedding_spread(model, data)


def one_run(folder: Path) -> dict[str, Any]:
    """Per-seed spreads (fitted and initial) and the groups' own-lane shares of one run."""
    run = json.loads((folder / "run.json").read_text())
    metrics = json.loads((folder / "grid" / "metrics.json").read_text())
    grid = run["config"]["grid"]
    data = GridDataset.from_recordings(folder / "record", checkpoints=grid.get("checkpoints"))
    d = int(load_preset(grid["preset"], grid.get("overrides") or {}).embedding_dim)
    seeds = []
    for row in metrics["presets"][grid["preset"]]["per_seed"]:
        init = initial_spread(run, data, int(row["seed"]))
        seeds.append({"seed": int(row["seed"]), "pearson_specific": row["pearson_specific"],
                      "fitted": row["embedding_spread"],
                      "initial": {k: init[k] for k in KEYS}})
    rows = data.rows
    own = rows["lane"].to_numpy() == rows["preferred_lane"].to_numpy()
    lanes = {}
    for key, agents in preference_groups(data).items():
        mine = rows["agent"].isin(agents).to_numpy()
        lanes[key] = {str(c): float(own[mine & (rows["checkpoint"] == c).to_numpy()].mean())
                      for c in sorted(rows["checkpoint"].unique())}
    return {"run": folder.name, "d": d, "preset": grid["preset"], "seeds": seeds,
            "kept": metrics["embedding_spread"], "own_lane_share": lanes,
            "rows": len(data), "agents": data.n_agents}


def markdown(results: list[dict[str, Any]], stamp: dict[str, Any]) -> str:
    """The tables of ``embeddings.md``."""
    def f(v: float | None) -> str:
        return "-" if v is None else f"{v:.3f}"

    out = ["# GRID agent embeddings by preference group\n", provenance_line(stamp) + "\n",
           "Spread of w_p (see `sumo_grid.grid.spread.embedding_spread`): within = mean "
           "pairwise distance inside a preference group, between = mean pairwise distance of "
           "the group centroids, ratio = between / within; null = median ratio of random "
           "regroupings of the same agents, p = share of regroupings at or above the ratio. "
           "`init` is the same seed's w_p before training.\n",
           "| preset | d | GRID seed | pearson_specific | within | between | ratio | null | p |"
           " nearest own | init ratio | init p |",
           "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for res in results:
        for s in res["seeds"]:
            fit, init = s["fitted"], s["initial"]
            out.append(f"| {res['preset']} | {res['d']} | {s['seed']} | "
                       f"{f(s['pearson_specific'])} | "
                       f"{f(fit['within'])} | {f(fit['between'])} | {f(fit['ratio'])} | "
                       f"{f(fit['null_ratio'])} | {f(fit['p_value'])} | {f(fit['nearest_own'])} | "
                       f"{f(init['ratio'])} | {f(init['p_value'])} |")
    out += ["", "Share of recorded steps in the own preferred lane, per group and checkpoint "
            "(the demonstrators' differentiation):", ""]
    first = results[0]["own_lane_share"]
    checkpoints = list(next(iter(first.values())))
    out += ["| group | " + " | ".join(f"checkpoint {c}" for c in checkpoints) + " |",
            "|---|" + "---:|" * len(checkpoints)]
    for key, shares in first.items():
        out.append(f"| {key} | " + " | ".join(f(shares[c]) for c in checkpoints) + " |")
    for res in results:
        out += ["", f"Saved seed's embeddings, {res['preset']}, d = {res['d']}:", "",
                "| group | w_p |", "|---|---|"]
        for key, agents in res["kept"]["groups"].items():
            values = "; ".join("(" + ", ".join(f"{v:+.2f}" for v in res["kept"]["embeddings"][a])
                               + ")" for a in agents)
            out.append(f"| {key} | {values} |")
    return "\n".join(out) + "\n"


def main() -> None:
    """Read the runs, write the tables."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--out", type=Path, default=Path("docs/results/crowd12"))
    args = parser.parse_args()
    results = [one_run(r) for r in args.runs]
    stamp = provenance()
    args.out.mkdir(parents=True, exist_ok=True)
    text = markdown(results, stamp)
    write_text_atomic(args.out / "embeddings.md", text)
    write_json_atomic(args.out / "embeddings.json", {"provenance": stamp, "runs": results})
    for folder, res in zip(args.runs, results, strict=True):
        write_text_atomic(args.out / f"grid_{res['preset']}_d{res['d']}.md",
                          (folder / "grid" / "diagnostics.md").read_text())
    write_text_atomic(args.out / "population.csv", (args.runs[0] / "population.csv").read_text())
    print(text)


if __name__ == "__main__":
    main()
