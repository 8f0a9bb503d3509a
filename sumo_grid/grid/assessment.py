"""Judging GRID fits on held-out recorded episodes: several seeds, mean and worst, the
ceiling and pooled references, the targets, and a markdown table. The ``grid`` stage and
``sumo_grid.analysis.grid_sensitivity`` both report through here, so each figure has one definition
(the figures themselves: ``sumo_grid.grid.diagnostics``)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sumo_grid.grid.config import GridConfig
from sumo_grid.grid.dataset import GridDataset
from sumo_grid.grid.diagnostics import collision_gap, decompose, diagnose, lane_bias, pearson
from sumo_grid.grid.fitted import FittedGrid
from sumo_grid.grid.model import GridModel
from sumo_grid.grid.train import fit, fit_general_only, fit_in_processes

# Figures reported per seed, and which way is worse (for the "worst" over seeds).
_LOWER_IS_WORSE = ("pearson_general", "pearson_reconstruction", "pearson_specific", "pearson_speed")
_HIGHER_IS_WORSE = ("lane_bias", "collision_gap", "collision_gap_matched", "headway_gap")


def assess(train: GridDataset, held: GridDataset, configs: list[GridConfig],
           references: bool = True
           ) -> tuple[dict[str, Any], FittedGrid, dict[str, GridModel]]:
    """Fit GRID once per config (one per GRID seed) on ``train`` and judge each on
    ``held``; returns (figures: mean over seeds at each name, the worst seed's at
    ``<name>_worst``, ``per_seed``, the targets; the fit with the best held-out
    reconstruction; the reference models by name, empty without ``references``).

    With ``references`` the R_g network of the first config is also fitted alone to the
    true general reward (``ceiling``) and to R_p (``pooled``)."""
    reference = replace(configs[0], log_dir=None)
    jobs = [(fit, (gc,)) for gc in configs]
    if references:  # fitted beside the seeds, in the same processes
        jobs += [(fit_general_only, (train.rows["general_reward"].to_numpy(),
                                     _resumed_as(reference, "ceiling"))),
                 (fit_general_only, (train.r, _resumed_as(reference, "pooled")))]
    done = fit_in_processes(train, jobs)
    fits = done[:len(configs)]
    per_seed = []
    for gc, fitted in zip(configs, fits, strict=True):
        parts = decompose(fitted, held)
        mse = float(np.mean((parts["general"] + parts["specific"] - held.r) ** 2))
        figures = diagnose(fitted, held)
        per_seed.append({"seed": gc.seed, "epochs_run": len(fitted.history),
                         "best_epoch": fitted.best_epoch, "held_out_mse": mse, **figures})
    best = int(np.argmin([r["held_out_mse"] for r in per_seed]))
    block = summarise(per_seed)
    block["kept_seed"] = configs[best].seed
    models: dict[str, GridModel] = {}
    if references:
        figures, models = reference_figures(train, held, reference, fitted=done[len(configs):])
        block.update(figures)
        block["targets"] = targets(block)
    block["per_seed"] = per_seed
    return block, fits[best], models


def _resumed_as(config: GridConfig, name: str) -> GridConfig:
    """``config`` for the reference fit ``name``: its loop state beside the seed's."""
    if config.resume_path is None:
        return config
    path = Path(config.resume_path)
    return replace(config, resume_path=str(path.with_name(f"{path.stem}-{name}.pt")))


def reference_figures(train: GridDataset, held: GridDataset, config: GridConfig,
                      fitted: list[GridModel] | None = None
                      ) -> tuple[dict[str, Any], dict[str, GridModel]]:
    """The R_g network of ``config`` fitted alone to the true general reward (the
    ceiling: what any function of (s, a) of that size reaches) and to R_p without agent
    identity (pooled: the reward without disentangling), judged on ``held``; returns the
    figures and the two models (``ceiling``, ``pooled``). ``fitted``: those two fits,
    already made (``assess`` makes them beside the seeds)."""
    truth = held.rows["general_reward"].to_numpy(np.float64)
    crashed = held.rows["crashed"].to_numpy(bool)
    lane = held.rows["lane"].to_numpy()
    if fitted is None:
        fitted = [fit_general_only(train, train.rows["general_reward"].to_numpy(), config),
                  fit_general_only(train, train.r, config)]
    ceiling, pooled_model = fitted
    c = decompose(ceiling, held)["general"]
    pooled = decompose(pooled_model, held)["general"]
    return {
        "ceiling_pearson_general": pearson(c, truth),
        "collision_gap_ceiling": collision_gap(c, crashed),
        "ceiling_lane_bias": lane_bias(c, truth, lane)["lane_bias"],
        "pooled_lane_bias": lane_bias(pooled, truth, lane)["lane_bias"],
        "pooled_pearson_general": pearson(pooled, truth),
    }, {"ceiling": ceiling, "pooled": pooled_model}


def summarise(per_seed: list[dict[str, Any]]) -> dict[str, Any]:
    """Mean over seeds at each figure's name, the worst seed's value at ``<name>_worst``."""
    out: dict[str, Any] = {"seeds": [r["seed"] for r in per_seed]}
    for key in (*_LOWER_IS_WORSE, *_HIGHER_IS_WORSE, "collision_gap_truth", "headway_gap_truth",
                "collision_gap_matched_truth", "pearson_speed_truth",
                "general_offset"):
        values = [r[key] for r in per_seed]
        if any(v is None for v in values):
            out[key], out[f"{key}_worst"] = None, None
            continue
        out[key] = float(np.mean(values))
        if key in _LOWER_IS_WORSE:
            out[f"{key}_worst"] = float(np.min(values))
        elif key in _HIGHER_IS_WORSE:
            out[f"{key}_worst"] = float(np.max(values))
    agents = per_seed[0]["per_agent"]
    out["per_agent"] = {}
    for a in agents:
        values = [r["per_agent"][a] for r in per_seed]
        ok = [v for v in values if v is not None]
        out["per_agent"][a] = {
            "pearson_specific": float(np.mean(ok)) if len(ok) == len(values) else None,
            "pearson_specific_worst": float(np.min(ok)) if len(ok) == len(values) else None}
    route = summarise_route([r.get("per_agent_route") or {} for r in per_seed])
    if route:
        out["per_agent_route"] = route
    return out


def summarise_route(per_seed: list[dict[str, dict[str, Any]]]) -> dict[str, Any]:
    """``diagnostics.route_figures`` of every seed: each figure's mean over the seeds
    (None where a seed has none); the truth's gaps and row counts do not depend on it."""
    out: dict[str, Any] = {}
    for agent, first in per_seed[0].items():
        out[agent] = {}
        for key, value in first.items():
            values = [r[agent][key] for r in per_seed]
            if isinstance(value, str) or key.endswith("_truth") or key.startswith("rows"):
                out[agent][key] = value
            else:
                out[agent][key] = (None if any(v is None for v in values)
                                   else float(np.mean(values)))
    return out


def targets(b: dict[str, Any]) -> dict[str, bool | None]:
    """The issue's targets, on the mean and on the worst seed."""

    def check(fn, *keys):
        vals = [b.get(k) for k in keys]
        return None if any(v is None for v in vals) else bool(fn(*vals))

    out = {}
    for tag, suffix in (("mean", ""), ("worst", "_worst")):
        out[f"pearson_general_0.95_ceiling_{tag}"] = check(
            lambda g, c: g >= 0.95 * c, f"pearson_general{suffix}", "ceiling_pearson_general")
        out[f"pearson_specific_0.8_{tag}"] = check(lambda s: s >= 0.8,
                                                    f"pearson_specific{suffix}")
        out[f"lane_bias_0.2_and_half_pooled_{tag}"] = check(
            lambda lb, pl: lb <= 0.2 and lb < 0.5 * pl, f"lane_bias{suffix}", "pooled_lane_bias")
        out[f"collision_gap_negative_{tag}"] = check(lambda g: g < 0, f"collision_gap{suffix}")
    return out


def diagnostics_markdown(m: dict[str, Any]) -> str:
    """The stage's figures as markdown: one table row per preset, then the per-seed rows."""
    def f(v) -> str:
        return "-" if v is None else f"{v:.3f}"

    head = ("| preset | pearson_general (mean / worst) | ceiling | pearson_reconstruction | "
            "pearson_specific | lane_bias | pooled_lane_bias | collision_gap | truth | "
            "ceiling gap |\n|---|---|---|---|---|---|---|---|---|---|\n")
    lines = []
    for name, b in m["presets"].items():
        lines.append(
            f"| {name} | {f(b['pearson_general'])} / {f(b['pearson_general_worst'])} | "
            f"{f(b.get('ceiling_pearson_general'))} | {f(b['pearson_reconstruction'])} / "
            f"{f(b['pearson_reconstruction_worst'])} | {f(b['pearson_specific'])} / "
            f"{f(b['pearson_specific_worst'])} | {f(b['lane_bias'])} / {f(b['lane_bias_worst'])}"
            f" | {f(b.get('pooled_lane_bias'))} | {f(b['collision_gap'])} / "
            f"{f(b['collision_gap_worst'])} | {f(b['collision_gap_truth'])} | "
            f"{f(b.get('collision_gap_ceiling'))} |")
    seeds = pd.DataFrame([{"preset": n, **{k: r[k] for k in (
        "seed", "epochs_run", "best_epoch", "held_out_mse", "pearson_general",
        "pearson_reconstruction", "pearson_specific", "lane_bias", "collision_gap",
        "general_offset")}} for n, b in m["presets"].items() for r in b["per_seed"]])
    s = m["split"]
    overlap = ", ".join(f"{k}: {v:.2f}" for k, v in m["state_overlap"].items())
    return (f"# GRID on the recordings: held-out diagnostics\n\n"
            f"Chosen preset: `{m['preset']}` (saved: seed {m['kept_seed']}, the best "
            f"held-out reconstruction). Held out: {s['held_out_episodes_n']} of "
            f"{s['episodes']} episodes ({s['held_out_rows']} of {s['rows']} rows), split "
            f"seed {s['seed']} (episodes listed in split.json). Mean / worst over GRID "
            f"seeds.\n\n" + head + "\n".join(lines) + "\n\n## Per seed\n\n"
            + seeds.to_markdown(index=False, floatfmt=".3f") + "\n\n"
            f"State overlap (share of rows in (lane, speed, leader gap, action) cells two or "
            f"more agents visit), per checkpoint: {overlap}\n" + route_markdown(m))


def route_markdown(m: dict[str, Any]) -> str:
    """The route figures (``diagnostics.route_figures``) of the chosen preset, per agent
    with a preferred route, as a markdown section; "" without any."""
    route = m["presets"][m["preset"]].get("per_agent_route")
    if not route:
        return ""
    per_agent = m["presets"][m["preset"]]["per_agent"]
    table = pd.DataFrame([{"agent": a, "pearson_specific": per_agent[a]["pearson_specific"],
                           **v} for a, v in route.items()])
    return ("\n## Route preference: R_s or R_g?\n\nPer agent with a preferred route, on "
            "held-out rows past the split (no crash rows): mean on the preferred branch minus "
            "mean on the other, for R_s and R_g beside their ground truth (mean over GRID "
            "seeds), and R_s against the unweighted route component.\n\n"
            + table.to_markdown(index=False, floatfmt=".3f") + "\n")
