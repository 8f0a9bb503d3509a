"""Stage ``grid``: fit GRID to the run's recordings, judge the split on held-out episodes
against the recorded ground truth, and save the best seed to ``DIR/grid/model``
(``GeneralReward.from_file(DIR/grid/model)``; figures: ``sumo_grid.grid.diagnostics``)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd
from omegaconf import OmegaConf

from sumo_grid.atomic import write_json_atomic, write_text_atomic
from sumo_grid.grid import GridDataset, fit, fit_general_only, load_preset, save
from sumo_grid.grid.diagnostics import (
    collision_gap,
    decompose,
    diagnose,
    lane_bias,
    pearson,
    plot_diagnostics,
    state_overlap,
)
from sumo_grid.pipeline import StageContext, stage

# Figures reported per seed, and which way is worse (for the "worst" over seeds).
_LOWER_IS_WORSE = ("pearson_general", "pearson_reconstruction", "pearson_specific")
_HIGHER_IS_WORSE = ("lane_bias", "collision_gap")


@stage("grid", inputs=("seed", "grid"), after=("record",))
def run(ctx: StageContext) -> dict[str, Any]:
    """Fit every preset on every GRID seed; save the chosen preset's best seed."""
    cfg, gcfg = ctx.cfg, ctx.cfg.grid
    data = GridDataset.from_recordings(ctx.upstream("record"), checkpoints=gcfg.checkpoints)
    split_seed = int(cfg.seed if gcfg.split_seed is None else gcfg.split_seed)
    fit_rows, held_rows = data.split(float(gcfg.held_out), split_seed)
    train, held = data.subset(fit_rows), data.subset(held_rows)
    split = _split_record(data, held_rows, split_seed, float(gcfg.held_out))
    write_json_atomic(ctx.dir / "split.json", split)

    overrides = OmegaConf.to_container(gcfg.overrides, resolve=True) if gcfg.overrides else {}
    presets = list(dict.fromkeys([str(gcfg.preset), *[str(p) for p in gcfg.compare]]))
    blocks: dict[str, dict[str, Any]] = {}
    kept = None
    for name in presets:
        block, best = _fit_preset(name, train, held, list(gcfg.seeds), dict(overrides), cfg,
                                  ctx, bool(gcfg.references))
        blocks[name] = block
        if name == gcfg.preset:
            kept = best
    assert kept is not None
    fitted, ceiling = kept
    fitted.extra = {"preset": str(gcfg.preset), "seed": blocks[gcfg.preset]["kept_seed"],
                    "split": {k: v for k, v in split.items() if k != "held_out_episodes"},
                    "recordings": str(ctx.upstream("record"))}
    save(fitted, ctx.dir / "model")
    plots = []
    if gcfg.plots:
        title = f"{gcfg.preset}, seed {fitted.extra['seed']}, held-out episodes"
        plots = [p.name for p in plot_diagnostics(fitted, held, ctx.dir, title, ceiling)]
    overlap = state_overlap(data)
    top = {k: v for k, v in blocks[gcfg.preset].items() if k != "per_seed"}
    metrics = {
        "preset": str(gcfg.preset),
        **top,
        "state_overlap": {str(k): v for k, v in overlap.items()},
        "presets": blocks,
        "split": {k: v for k, v in split.items() if k != "held_out_episodes"},
        "model": "grid/model",
        "plots": plots,
    }
    write_text_atomic(ctx.dir / "diagnostics.md", diagnostics_markdown(metrics))
    return metrics


def _split_record(data: GridDataset, held_rows: np.ndarray, seed: int, fraction: float
                  ) -> dict[str, Any]:
    rows = data.rows
    episodes = rows[["simulator", "checkpoint", "episode"]].drop_duplicates()
    held = rows.iloc[held_rows][["simulator", "checkpoint", "episode"]].drop_duplicates()
    return {"seed": seed, "held_out_fraction": fraction, "episodes": len(episodes),
            "held_out_episodes_n": len(held), "rows": len(data),
            "held_out_rows": len(held_rows),
            "held_out_episodes": held.sort_values(list(held.columns)).to_dict("records")}


def _fit_preset(name: str, train: GridDataset, held: GridDataset, seeds: list[int],
                overrides: dict[str, Any], cfg, ctx: StageContext, references: bool):
    """Every seed of one preset: per-seed figures, mean / worst, the references."""
    per_seed, fits = [], []
    for seed in seeds:
        gc = _config(name, seed, overrides, cfg, ctx)
        fitted = fit(train, gc)
        parts = decompose(fitted, held)
        mse = float(np.mean((parts["general"] + parts["specific"] - held.r) ** 2))
        figures = diagnose(fitted, held)
        per_seed.append({"seed": seed, "epochs_run": len(fitted.history),
                         "best_epoch": fitted.best_epoch, "held_out_mse": mse, **figures})
        fits.append(fitted)
    best = int(np.argmin([r["held_out_mse"] for r in per_seed]))
    block = _summary(per_seed)
    block["kept_seed"] = seeds[best]
    ceiling = None
    if references:
        gc = _config(name, seeds[0], overrides, cfg, ctx, log=False)
        truth = held.rows["general_reward"].to_numpy(np.float64)
        crashed = held.rows["crashed"].to_numpy(bool)
        lane = held.rows["lane"].to_numpy()
        ceiling = fit_general_only(train, train.rows["general_reward"].to_numpy(), gc)
        c = decompose(ceiling, held)["general"]
        pooled = decompose(fit_general_only(train, train.r, gc), held)["general"]
        block.update({
            "ceiling_pearson_general": pearson(c, truth),
            "collision_gap_ceiling": collision_gap(c, crashed),
            "ceiling_lane_bias": lane_bias(c, truth, lane)["lane_bias"],
            "pooled_lane_bias": lane_bias(pooled, truth, lane)["lane_bias"],
            "pooled_pearson_general": pearson(pooled, truth),
        })
        block["targets"] = _targets(block)
    block["per_seed"] = per_seed
    return block, (fits[best], ceiling)


def _config(name: str, seed: int, overrides: dict[str, Any], cfg, ctx: StageContext,
            log: bool = True):
    extra = {**overrides, "seed": int(seed), "progress": bool(cfg.progress)}
    if log:
        extra["log_dir"] = str(ctx.dir / "tb" / f"{name}-seed{seed}")
    return load_preset(name, extra)


def _summary(per_seed: list[dict[str, Any]]) -> dict[str, Any]:
    """Mean over seeds at each figure's name, the worst seed's value at ``<name>_worst``."""
    out: dict[str, Any] = {"seeds": [r["seed"] for r in per_seed]}
    for key in (*_LOWER_IS_WORSE, *_HIGHER_IS_WORSE, "collision_gap_truth", "general_offset"):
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
    return out


def _targets(b: dict[str, Any]) -> dict[str, bool | None]:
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
            f"more agents visit), per checkpoint: {overlap}\n")
